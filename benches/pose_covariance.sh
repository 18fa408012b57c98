#!/usr/bin/env bash
# Does the published pose covariance tell the truth? For each input and estimator, every frame's
# position error (first-frame alignment) against the position covariance published with it:
# the share of frames inside the 3-sigma ellipsoid (NEES <= 9; a calibrated Gaussian: 97.1 %)
# and the median NEES (calibrated: 2.37; larger is over-confident, smaller under-confident),
# with the ATE (first-frame alignment, and after a Sim(3) fit) beside them. Inputs: the real
# KITTI 06 clip (no intrinsics, and calibrated), the real 7-Scenes stretch (calibrated; no road,
# so no metric scale; as a car's camera and declared hand-held, whose steps faster than 5 m/s
# are limited and widened, and hand-held with its depth images), held-out robot halls with
# their depth images, held-out synthetic drives (seeds no test or tuning uses; FoV given). Run
# as a user would: the default camera-height standard deviation (5 cm) and the intrinsics' own
# (calibrated 0.5 %, a configured FoV 2 %, the default FoV 45 %).
# Usage: benches/pose_covariance.sh [OPENVO_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh
ESTIMATORS=(window geometric)

cell() {
  python3 -c "import json,sys; d=json.load(sys.stdin); f=lambda v, s, p: 'n/a' if v is None else f'{s*v:.{p}f}'; print(f\"{f(d['within_3_sigma'], 100, 0)} % / {f(d['median_nees'], 1, 2)} / {f(d['ate_m'], 1, 2)} / {f(d['sim3_ate_m'], 1, 2)}\")"
}
row() {
  local input=$1 label=$2 cells="" est out
  shift 2
  for est in "${ESTIMATORS[@]}"; do
    # n/a: the estimator does not take these inputs.
    if out=$("$BIN" run "$input" --estimator "$est" "$@" 2>/dev/null); then
      cells="$cells $(echo "$out" | cell) |"
    else
      cells="$cells n/a |"
    fi
  done
  echo "| $label |$cells"
}
echo "share inside 3 sigma / median NEES / ATE m / Sim(3) ATE m"
header="| input | rate | intrinsics |"
rule="|---|---|---|"
for est in "${ESTIMATORS[@]}"; do header="$header $est |"; rule="$rule---|"; done
echo "$header"
echo "$rule"
if [ -d "$KITTI" ]; then
  row "$KITTI" "KITTI 06 clip (real) | 10 Hz | none" --gt "$KITTI/poses.txt"
  row "$KITTI" "KITTI 06 clip (real) | 10 Hz | calibration" --calib "$KITTI/calib_P0P1_rows.txt" --gt "$KITTI/poses.txt"
  row "$KITTI" "KITTI 06 clip (real) | 3.3 Hz | calibration" --stride 3 --calib "$KITTI/calib_P0P1_rows.txt" \
    --gt "$KITTI/poses.txt"
fi
if [ -d "$SCENES" ]; then
  row "$SCENES" "7-Scenes stretch (real, indoor) | 15 Hz | calibration" --calib "$SCENES/calib.txt" --gt "$SCENES/poses.txt"
  row "$SCENES" "7-Scenes stretch, --platform handheld | 15 Hz | calibration" --platform handheld \
    --calib "$SCENES/calib.txt" --gt "$SCENES/poses.txt"
  row "$SCENES" "7-Scenes stretch, --platform handheld --use-depth | 15 Hz | calibration" --platform handheld \
    --use-depth --calib "$SCENES/calib.txt" --gt "$SCENES/poses.txt"
fi
# Held-out robot halls (the robot_floor bench's seeds), with their exact depth images: the
# covariance is the depth camera's scale error's, not the camera height's.
for seed in 111 113; do
  "$BIN" synth --platform robot --out "$TMP/s" --seed "$seed" --frames 200 --fps 10 --hfov 80 2>/dev/null
  row "$TMP/s" "robot hall seed $seed, 80 deg, --platform robot --use-depth | 10 Hz | hfov given" --platform robot \
    --use-depth --hfov 80 --gt "$TMP/s/poses.txt"
  rm -rf "$TMP/s"
done
held_out_rows 5 10
