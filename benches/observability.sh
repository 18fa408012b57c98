#!/usr/bin/env bash
# What the real clips can and cannot tell, as markdown for BENCHMARKS.md.
# 1. The KITTI 06 clip drives straight: on a flat road seen by a camera at a known height, a
#    step's length comes out proportional to the focal length assumed (a road point's depth is
#    fy·h/(v − cy)), and only a turn shows the focal length. The window's path length over the
#    true one, with the clip's calibration, with its focal length replaced by the 80 deg default
#    field of view's (its principal point kept), with the principal point at the image centre
#    (its focal length kept), and with no intrinsics at all; beside it, how far the clip turns.
# 2. The 7-Scenes stretch: the rotation gain per camera axis (benches/rotation_gain.py: the
#    slope of the estimated rotation over 1/3 s spans on the ground truth's; 1.00 exact) of the
#    window (hand-held, without and with depth, at the dataset's recommended 585 px and at
#    525 px), of OpenCV's five-point essential matrix on the same images (independent of
#    openvo), and of the window on a held-out synthetic hall (seed 111, a robot turning on the
#    spot) where the truth is exact.
# Usage: benches/observability.sh [OPENVO_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh
PY=.venv/tools/bin/python

# path_ratio EST GT STRIDE: the estimated path's length over the true one's (GT at full rate).
path_ratio() {
  "$PY" -c "
import numpy as np, sys
e = np.loadtxt(sys.argv[1]).reshape(-1, 3, 4)[:, :, 3]
g = np.loadtxt(sys.argv[2]).reshape(-1, 3, 4)[::int(sys.argv[3]), :, 3][:len(e)]
length = lambda p: np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
print(f'{length(e) / length(g):.3f}')" "$@"
}

echo "KITTI 06 clip: the window's path length over the true one, ATE m, Sim(3) ATE m"
echo
read -r fx cx cy < <(awk '{print $1, $3, $7; exit}' "$KITTI/calib_P0P1_rows.txt")
"$PY" -c "
import numpy as np, sys
r = np.loadtxt(sys.argv[1]).reshape(-1, 3, 4)[:, :, :3]
yaw = [np.degrees(np.arctan2((r[0].T @ m)[0, 2], (r[0].T @ m)[2, 2])) for m in r]
print(f'The clip turns by at most {max(abs(y) for y in yaw):.1f} deg from its first frame.')" "$KITTI/poses.txt"
echo
read -r width < <("$PY" -c "import cv2, glob; print(cv2.imread(sorted(glob.glob('$KITTI/image_0/*'))[0]).shape[1])")
default_fx=$("$PY" -c "import math; print($width / 2 / math.tan(math.radians(40)))")
centre=$("$PY" -c "import cv2, glob; h, w = cv2.imread(sorted(glob.glob('$KITTI/image_0/*'))[0]).shape[:2]; print((w - 1) / 2, (h - 1) / 2)")
echo "$fx 0 $cx 0 0 $fx $cy 0 0 0 1 0" >"$TMP/calibrated.txt"
echo "$default_fx 0 $cx 0 0 $default_fx $cy 0 0 0 1 0" >"$TMP/default_fx.txt"
echo "$fx 0 ${centre% *} 0 0 $fx ${centre#* } 0 0 0 1 0" >"$TMP/centred.txt"
echo "| intrinsics | fx px | stride 1 | stride 3 |"
echo "|---|---|---|---|"
for case in calibrated default_fx centred none; do
  cells=""
  for stride in 1 3; do
    args=(--stride "$stride" --gt "$KITTI/poses.txt" --kitti "$TMP/est.txt")
    [ "$case" = none ] || args+=(--calib "$TMP/$case.txt")
    out=$("$BIN" run "$KITTI" "${args[@]}" 2>/dev/null)
    used_fx=$(echo "$out" | metric fx_px)
    cells="$cells $(path_ratio "$TMP/est.txt" "$KITTI/poses.txt" "$stride") / $(echo "$out" | metric ate_m sim3_ate_m | sed 's/ | / \/ /') |"
  done
  label=$case
  case $case in
    calibrated) label="the clip's calibration" ;;
    default_fx) label="its focal length the 80 deg default's" ;;
    centred) label="its principal point at the image centre" ;;
    none) label="none (self-calibration: unreliable on this clip, so the 80 deg default)" ;;
  esac
  echo "| $label | $used_fx |$cells"
done
echo
echo "Rotation gain per camera axis, x (pitch) / y (yaw) / z (roll), over 1/3 s spans (1.00: exact)"
echo
echo "| input | estimator | intrinsics | gain x / y / z |"
echo "|---|---|---|---|"
echo "P0: 525 0 320 0 0 525 240 0 0 0 1 0" >"$TMP/scenes_525.txt"
gain_row() {
  local input=$1 label=$2 gt=$3
  shift 3
  "$BIN" run "$input" "$@" --tum "$TMP/est.tum" >/dev/null 2>&1
  echo "| $label | $("$PY" benches/rotation_gain.py trajectory "$gt" "$TMP/est.tum") |"
}
gain_row "$SCENES" "7-Scenes stretch (real) | openvo window, hand-held | 585 px (recommended)" "$SCENES/poses.txt" \
  --platform handheld --calib "$SCENES/calib.txt"
gain_row "$SCENES" "7-Scenes stretch (real) | openvo window, hand-held, --use-depth | 585 px (recommended)" \
  "$SCENES/poses.txt" --platform handheld --use-depth --calib "$SCENES/calib.txt"
gain_row "$SCENES" "7-Scenes stretch (real) | openvo window, hand-held, --use-depth | 525 px" "$SCENES/poses.txt" \
  --platform handheld --use-depth --calib "$TMP/scenes_525.txt"
for f in 585 525; do
  echo "| 7-Scenes stretch (real) | OpenCV five-point essential matrix (LK tracks, RANSAC) | $f px | $("$PY" benches/rotation_gain.py opencv "$SCENES/poses.txt" "$SCENES" "$f") |"
done
"$BIN" synth --platform robot --out "$TMP/hall" --seed 111 --frames 200 --fps 10 --hfov 80 2>/dev/null
gain_row "$TMP/hall" "synthetic hall, seed 111 (exact truth) | openvo window, robot | 80 deg given" "$TMP/hall/poses.txt" \
  --platform robot --camera-height 0.3 --hfov 80
