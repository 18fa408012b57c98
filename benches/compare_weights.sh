#!/usr/bin/env bash
# Network weights side by side, same frames, as they run by default (the window's factors) or by
# their own steps (network-only): the real KITTI 06 clip at strides 1/2/3 with no intrinsics given and
# held-out synthetic drives (seeds no training or test uses, 30 s each, 640x384, FoV given).
# Two slow drives follow: a car pulling away (a synthetic 55 deg camera on the KITTI 07 route's
# first 12 s, which starts at walking pace) and one creeping at up to 4 m/s with stops.
# Cells: t_err % / r_err deg/100m / ATE m / s_err; drives under 100 m (no t_err): ATE m / s_err /
# mean rotation error per frame, degrees.
# Usage: benches/compare_weights.sh WEIGHTS... (a burnpack with its .json; "shipped" for the
# built-in weights, "geometric" for the geometric estimator; "own:" before one for the network's
# own steps, e.g. "own:shipped"; ",ARGS" after one adds run arguments, e.g. "shipped,--platform,robot"). Env OPENVO_BINARY (default target/release/openvo), OPENVO_CASES
# ("seed fps hfov;...").
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${OPENVO_BINARY:-target/release/openvo}
[ $# -ge 1 ] || { echo "usage: $0 WEIGHTS..." >&2; exit 2; }
. benches/common.sh
CASES=${OPENVO_CASES:-"101 10 60;102 10 90;104 10 60;105 10 90;101 2.5 60;102 2.5 90;106 5 60;103 20 60"}
# The estimator arguments of a column: the built-in weights, a weights file, or "geometric".
# "own:" before the weights runs the network's own steps; a column may add run arguments after
# a comma: "shipped,--platform,robot".
weights_args() {
  local weights=${1%%,*} extra="" estimator=window
  [ "$weights" = "$1" ] || extra=${1#*,}
  case "$weights" in own:*) estimator=network-only; weights=${weights#own:} ;; esac
  case "$weights" in
    shipped) echo "--estimator $estimator ${extra//,/ }" ;;
    geometric) echo "--estimator geometric ${extra//,/ }" ;;
    *) echo "--estimator $estimator --weights $weights ${extra//,/ }" ;;
  esac
}
cells() {
  python3 -c "
import json,sys
d=json.load(sys.stdin)
if d['t_err_percent'] is None: print('%.2f / %.3f / %.3f' % (d['ate_m'], d['s_err'], d['rpe_rot_mean_deg']))
else: print('%.2f / %.2f / %.2f / %.3f' % (d['t_err_percent'], d['r_err_deg_per_100m'], d['ate_m'], d['s_err']))"
}
header="| drive | rate"
rule="|---|---"
for w in "$@"; do header="$header | $w"; rule="$rule|---"; done
echo "$header |"
echo "$rule|"
if [ -d "$KITTI" ]; then
  for stride in 1 2 3; do
    row="| KITTI 06 clip (real), no intrinsics | $(python3 -c "print(f'{10/$stride:.1f} Hz')")"
    for w in "$@"; do
      # shellcheck disable=SC2046
      row="$row | $("$BIN" run "$KITTI" $(weights_args "$w") --stride "$stride" --gt "$KITTI/poses.txt" 2>/dev/null | cells)"
    done
    echo "$row |"
  done
fi
IFS=';' read -ra list <<<"$CASES"
for c in "${list[@]}"; do
  read -r seed fps hfov <<<"$c"
  rm -rf "$TMP/s"
  "$BIN" synth --out "$TMP/s" --seed "$seed" --fps "$fps" --frames "$(python3 -c "print(int(30*$fps))")" --hfov "$hfov" 2>/dev/null
  row="| synthetic seed $seed, $hfov deg | $fps Hz"
  for w in "$@"; do
    # shellcheck disable=SC2046
    row="$row | $("$BIN" run "$TMP/s" $(weights_args "$w") --hfov "$hfov" --gt "$TMP/s/poses.txt" 2>/dev/null | cells)"
  done
  echo "$row |"
done
# The slow drives: "label|synth arguments|run arguments".
SLOW=("pulling away, seed 77, 55 deg, KITTI 07 route|--seed 77 --frames 120 --hfov 55 --route ../shared/data/kitti/gt_poses/07.txt|--hfov 55"
  "creeping (up to 4 m/s), seed 111, 60 deg|--seed 111 --frames 300 --hfov 60 --max-speed 4|--hfov 60")
for c in "${SLOW[@]}"; do
  IFS='|' read -r label synth_args run_args <<<"$c"
  [ -f ../shared/data/kitti/gt_poses/07.txt ] || [[ "$synth_args" != *gt_poses* ]] || continue
  rm -rf "$TMP/s"
  # shellcheck disable=SC2086
  "$BIN" synth --out "$TMP/s" $synth_args 2>/dev/null
  row="| $label | 10 Hz"
  for w in "$@"; do
    # shellcheck disable=SC2046,SC2086
    row="$row | $("$BIN" run "$TMP/s" $(weights_args "$w") $run_args --gt "$TMP/s/poses.txt" 2>/dev/null | cells)"
  done
  echo "$row |"
done
