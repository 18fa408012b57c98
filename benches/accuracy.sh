#!/usr/bin/env bash
# Accuracy of the estimators side by side, same frames, one row per input, as a markdown table:
#  - the real KITTI 06 clip (../shared/data/kitti/06_f0000-0050) at strides 1/2/3, no intrinsics
#    given (self-calibration; the clip does not turn, so the 80 deg default) and with its
#    calibration;
#  - held-out synthetic drives (seeds no test or tuning uses) at 2.5-20 Hz, 60 and 90 deg FoV.
# Estimators (OPENVO_ESTIMATORS; default window geometric network-only): window (the default:
# the keyframe window with the network's step of every pair as a factor), geometric (the window
# without network factors), network-only (the network's own steps: an ablation).
# Usage: benches/accuracy.sh [OPENVO_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh

read -r -a ESTIMATORS <<<"${OPENVO_ESTIMATORS:-window geometric network-only}"
# One row: the label cells, then each estimator's summary on folder $1 with run arguments $2...
row() {
  local input=$1 label=$2 cells="" fps="" est out
  shift 2
  for est in "${ESTIMATORS[@]}"; do
    out=$("$BIN" run "$input" --estimator "$est" "$@" 2>"$TMP/err")
    [ -n "$fps" ] || fps=$(grep -oE '\(([0-9.]+) frames/s\)' "$TMP/err" | grep -oE '[0-9.]+')
    [ -n "$cells" ] || cells="$(echo "$out" | metric frames path_length_m) |"
    cells="$cells $(echo "$out" | summary) |"
  done
  echo "| $label | $cells $fps |"
}
header="| input | rate | intrinsics | frames | path m |"
rule="|---|---|---|---|---|"
for est in "${ESTIMATORS[@]}"; do header="$header $est |"; rule="$rule---|"; done
echo "$header frames/s (${ESTIMATORS[0]}) |"
echo "$rule---|"
if [ -d "$KITTI" ]; then
  for stride in 1 2 3; do
    rate=$(python3 -c "print(f'{10/$stride:.1f} Hz')")
    row "$KITTI" "KITTI 06 clip (real) | $rate | none" --stride "$stride" --gt "$KITTI/poses.txt"
    row "$KITTI" "KITTI 06 clip (real) | $rate | calibration" --stride "$stride" \
      --calib "$KITTI/calib_P0P1_rows.txt" --gt "$KITTI/poses.txt"
  done
fi
held_out_rows 2.5 5 10 20
