#!/usr/bin/env bash
# A ground robot's camera: held-out synthetic halls (`synth --platform robot`: a tiled floor,
# block walls, crates and shelves; the camera 0.3 m above the floor; drives up to 0.6 m/s and
# turns on the spot) through the window (the default) and the geometric estimator (the window
# without network factors), declared as a robot with its camera height and FoV, as markdown
# table rows for BENCHMARKS.md. Seeds 111-114 are used by no test or tuning.
# Each cell: ATE m / Sim(3) ATE m / s_err / share of frames inside 3 sigma / median NEES.
# Usage: benches/robot_floor.sh [OPENVO_BINARY] [SEED ...]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh
shift || true
SEEDS=("$@")
[ ${#SEEDS[@]} -gt 0 ] || SEEDS=(111 112 113 114)

cell() {
  python3 -c "import json,sys; d=json.load(sys.stdin); f=lambda v, s, p: 'n/a' if v is None else f'{s*v:.{p}f}'; print(f\"{f(d['ate_m'], 1, 3)} / {f(d['sim3_ate_m'], 1, 3)} / {f(d['s_err'], 1, 3)} / {f(d['within_3_sigma'], 100, 0)} % / {f(d['median_nees'], 1, 2)}\")"
}
echo "ATE m / Sim(3) ATE m / s_err / inside 3 sigma / median NEES"
echo
echo "| input | frames | path m | window | geometric |"
echo "|---|---|---|---|---|"
for seed in "${SEEDS[@]}"; do
  "$BIN" synth --platform robot --out "$TMP/s" --seed "$seed" --frames 200 --fps 10 --hfov 80 2>/dev/null
  cells=""
  for est in window geometric; do
    out=$("$BIN" run "$TMP/s" --estimator "$est" --platform robot --camera-height 0.3 --hfov 80 \
      --gt "$TMP/s/poses.txt" 2>/dev/null)
    [ -n "$cells" ] || cells="$(echo "$out" | metric frames path_length_m) |"
    cells="$cells $(echo "$out" | cell) |"
  done
  echo "| robot hall seed $seed, 80 deg, 10 Hz | $cells"
  rm -rf "$TMP/s"
done
