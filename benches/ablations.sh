#!/usr/bin/env bash
# The paper's ablations (Tables 3-4) on our data, at an equal training budget: every variant is
# trained from the same seeded initialisation on the same cached pairs (120 sequences) for STEPS steps, then all
# are run side by side on held-out synthetic drives at 2.5, 5, 10 and 20 Hz by the network's own
# steps (--estimator network-only: the ablations measure the network, not the window).
#   full        the shipped architecture, pairs at every stride (dt 0.05-0.4 s)
#   no-time     without the time condition layers (no PE(dt), no FiLM)
#   no-flow3d   without the 2D-guided 3D flow branch
#   no-context  without the geometry-aware context encoder
#   single-dt   trained only on pairs dt <= 0.1 s (10-20 Hz), the paper's "{12} only"
# Training resumes where a run folder stopped (rerun the script after an interruption).
# OPENVO_ABLATION_SEED (default 7, the seed of the first table) sets the initialisation and sampler
# seed; other seeds train into runs/ablation-STEPS-sSEED-*/.
# Usage: benches/ablations.sh [STEPS] [OPENVO_BINARY]     (runs in runs/ablation-*/)
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-1500}
BIN=${2:-target/release/openvo}
[ -x "$BIN" ] || cargo build --release
VARIANTS=${OPENVO_ABLATIONS:-full no-time no-flow3d no-context single-dt}
SEED=${OPENVO_ABLATION_SEED:-7}
run_dir() { if [ "$SEED" = 7 ]; then echo "runs/ablation-$STEPS-$1"; else echo "runs/ablation-$STEPS-s$SEED-$1"; fi; }
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

flags() {
  case "$1" in
    full) echo "" ;;
    no-time) echo "--without time" ;;
    no-flow3d) echo "--without flow3d" ;;
    no-context) echo "--without context" ;;
    single-dt) echo "--max-dt 0.1" ;;
    *) echo "unknown variant $1" >&2; exit 2 ;;
  esac
}

for v in $VARIANTS; do
  dir=$(run_dir "$v")
  if [ ! -f "$dir/model.bpk" ]; then
    # shellcheck disable=SC2046
    "$BIN" train --out "$dir" --steps "$STEPS" --sequences 120 --checkpoint-every 250 --average-last 2 --seed "$SEED" $(flags "$v") \
      >"$TMP/train.log" 2>&1 || { cat "$TMP/train.log" >&2; exit 1; }
    # "steps N (S s): validation on P pairs: translation X m (Y % of the step), ..."
    tail -n 1 "$TMP/train.log" >"$dir/summary.txt"
  fi
done

metric() { python3 -c "import json,sys; d=json.load(sys.stdin); print(' '.join('nan' if d[k] is None else str(d[k]) for k in sys.argv[1:]))" "$@"; }

RATES="2.5 5 10 20"
echo "| variant | validation translation m (% of step) | t_err % 2.5 Hz | 5 Hz | 10 Hz | 20 Hz | r_err deg/100m (mean) | s_err (mean) |"
echo "|---|---|---|---|---|---|---|---|"
for v in $VARIANTS; do
  dir=$(run_dir "$v")
  val=$(grep -oE 'translation [0-9.]+ m \([0-9.]+ %' "$dir/summary.txt" | sed -E 's/translation ([0-9.]+) m \(([0-9.]+) %/\1 (\2 %)/')
  : >"$TMP/rows"
  for fps in $RATES; do
    for seed in 101 102; do
      frames=$(python3 -c "print(int(30*$fps))")
      [ -d "$TMP/s-$seed-$fps" ] || "$BIN" synth --out "$TMP/s-$seed-$fps" --seed "$seed" --fps "$fps" --frames "$frames" --hfov 60 2>/dev/null
      out=$("$BIN" run "$TMP/s-$seed-$fps" --estimator network-only --weights "$dir/model.bpk" --hfov 60 --gt "$TMP/s-$seed-$fps/poses.txt" 2>/dev/null)
      echo "$fps $(echo "$out" | metric t_err_percent r_err_deg_per_100m s_err)" >>"$TMP/rows"
    done
  done
  python3 - "$v" "$val" "$RATES" "$TMP/rows" <<'EOF'
import sys, math
v, val, rates = sys.argv[1], sys.argv[2], sys.argv[3].split()
rows = [l.split() for l in open(sys.argv[4]) if l.strip()]
def mean(xs):
    xs = [x for x in xs if not math.isnan(x)]
    return sum(xs) / len(xs) if xs else float("nan")
t = [mean([float(r[1]) for r in rows if r[0] == f]) for f in rates]
r = mean([float(x[2]) for x in rows])
s = mean([float(x[3]) for x in rows])
print(f"| {v} | {val} | " + " | ".join(f"{x:.1f}" for x in t) + f" | {r:.2f} | {s:.3f} |")
EOF
done
