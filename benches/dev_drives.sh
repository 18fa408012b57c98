#!/usr/bin/env bash
# The development drives, on which the estimator's measured choices are made (never reported as
# accuracy: benches/accuracy.sh reports the held-out seeds 101 and 102): synthetic seeds 201-203,
# 30 s, 60 deg FoV given, at 2.5, 5 and 20 Hz. Prints, per drive, the default estimator's t_err %
# / r_err deg/100m / ATE m, then their means; with two binaries, both side by side (A/B a change).
# Usage: benches/dev_drives.sh [OPENVO_BINARY [OTHER_BINARY]]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
OTHER=${2:-}
. benches/common.sh

cells() {
  "$1" run "$2" --hfov 60 --gt "$2/poses.txt" 2>/dev/null \
    | python3 -c "import json,sys; d=json.load(sys.stdin); print(f\"{d['t_err_percent']:.3f} {d['r_err_deg_per_100m']:.3f} {d['ate_m']:.3f}\")"
}
header="| drive | $BIN t_err / r_err / ATE |"
rule="|---|---|"
[ -z "$OTHER" ] || { header="$header $OTHER t_err / r_err / ATE |"; rule="$rule---|"; }
echo "$header"
echo "$rule"
for seed in 201 202 203; do
  for fps in 2.5 5 20; do
    "$BIN" synth --out "$TMP/s" --seed "$seed" --fps "$fps" --frames "$(python3 -c "print(int(30*$fps))")" \
      --hfov 60 2>/dev/null
    for bin in "$BIN" $OTHER; do cells "$bin" "$TMP/s"; done | tr '\n' ' ' >>"$TMP/rows"
    echo >>"$TMP/rows"
    rm -rf "$TMP/s"
    echo "$seed $fps $(tail -1 "$TMP/rows")"
  done
done | python3 -c "
import sys
rows = [l.split() for l in sys.stdin]
f = lambda v: ' / '.join(v)
for r in rows:
    print(f'| seed {r[0]}, {r[1]} Hz | ' + ' | '.join(f(r[2 + 3 * i:5 + 3 * i]) for i in range((len(r) - 2) // 3)) + ' |')
n = (len(rows[0]) - 2) // 3
means = [' / '.join(f'{sum(float(r[2 + 3 * i + j]) for r in rows) / len(rows):.3f}' for j in range(3)) for i in range(n)]
print('| mean | ' + ' | '.join(means) + ' |')
"
