#!/usr/bin/env bash
# Accuracy of the OpenVO network (shipped weights; "network": each step's length measured on
# the road, the default; "network-own": the network's own lengths, --no-road-scale;
# "network-rot-kept": the network's rotation never refined on the flow, --no-rotation-refinement)
# and the geometric baseline, side by side in one run, as markdown table rows for BENCHMARKS.md:
#  - the real KITTI 06 clip (../shared/data/kitti/06_f0000-0050) at strides 1/2/3, no intrinsics
#    given (default 80 deg FoV) and with its calibration;
#  - held-out synthetic drives (seeds the tests do not use) at several frame rates and FoVs.
# Usage: benches/accuracy.sh [OPENVO_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh
KITTI=../shared/data/kitti/06_f0000-0050

ESTIMATORS=${OPENVO_ESTIMATORS:-network network-own geometric}
# The openvo arguments of an estimator name.
estimator_args() {
  case "$1" in
    network-own) echo "--estimator network --no-road-scale" ;;
    network-rot-kept) echo "--estimator network --no-rotation-refinement" ;;
    *) echo "--estimator $1" ;;
  esac
}
echo "| input | rate | intrinsics | estimator | frames | path m | t_err % | r_err deg/100m | ATE m | s_err | frames/s |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
if [ -d "$KITTI" ]; then
  for stride in 1 2 3; do
    for calib in "" "--calib $KITTI/calib_P0P1_rows.txt"; do
     for est in $ESTIMATORS; do
      # shellcheck disable=SC2046
      out=$("$BIN" run "$KITTI" $(estimator_args "$est") --stride "$stride" $calib --gt "$KITTI/poses.txt" 2>"$TMP/err")
      fps=$(grep -oE '\(([0-9.]+) frames/s\)' "$TMP/err" | grep -oE '[0-9.]+')
      rate=$(python3 -c "print(f'{10/$stride:.1f} Hz')")
      label=$([ -n "$calib" ] && echo "calibration" || echo "none (self-calibration; the clip does not turn: 80 deg default)")
      m=$(echo "$out" | metric frames path_length_m t_err_percent r_err_deg_per_100m ate_m s_err)
      echo "| KITTI 06 clip (real) | $rate | $label | $est | $m | $fps |"
     done
    done
  done
fi
for seed in 101 102; do
  for fps in 2.5 5 10 20; do
    for hfov in 60 90; do
      frames=$(python3 -c "print(int(30*$fps))")
      "$BIN" synth --out "$TMP/s" --seed "$seed" --fps "$fps" --frames "$frames" --hfov "$hfov" 2>/dev/null
      for est in $ESTIMATORS; do
        # shellcheck disable=SC2046
        out=$("$BIN" run "$TMP/s" $(estimator_args "$est") --hfov "$hfov" --gt "$TMP/s/poses.txt" 2>"$TMP/err")
        fpsr=$(grep -oE '\(([0-9.]+) frames/s\)' "$TMP/err" | grep -oE '[0-9.]+')
        m=$(echo "$out" | metric frames path_length_m t_err_percent r_err_deg_per_100m ate_m s_err)
        echo "| synthetic seed $seed, ${hfov} deg | $fps Hz | hfov given | $est | $m | $fpsr |"
      done
      rm -rf "$TMP/s"
    done
  done
done
