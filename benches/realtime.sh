#!/usr/bin/env bash
# Real time as a user runs it: `openvo run INPUT` with the default estimator on this machine,
# wall time from start to exit (start-up, decoding and the self-calibration's frames included),
# on the KITTI 06 clip (no intrinsics), the 7-Scenes stretch (calibrated, hand-held) and a
# 960x540 H.264 video (a synthetic drive, seed 301, 10 s at 25 fps, 80 deg FoV given, encoded by
# the ffmpeg command-line tool with libx264 as a dashcam writes it): frames/s, the whole step's
# p50/p99 from the run summary, CPU use (of 100 % a core) and peak resident memory. Then the
# same video's H.264 decoding alone on one thread (`cargo bench --bench video_decode`). Each
# row is the fastest of RUNS runs (below).
# Usage: benches/realtime.sh [OPENVO_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh

# Each input runs RUNS times (default 3) and its fastest run is reported: this machine's speed
# varies from run to run by about 10 %, and the fastest run is the one least slowed by it.
RUNS=${RUNS:-3}

row() {
  local label=$1 frames best="" wall
  shift
  for _ in $(seq "$RUNS"); do
    /usr/bin/time -f "%e %P %M" -o "$TMP/time.try" "$BIN" run "$@" >/dev/null 2>"$TMP/err.try"
    wall=$(awk '{print $(NF-2)}' "$TMP/time.try")
    if [ -z "$best" ] || awk -v a="$wall" -v b="$best" 'BEGIN { exit !(a < b) }'; then
      best=$wall
      mv "$TMP/time.try" "$TMP/time"
      mv "$TMP/err.try" "$TMP/err"
    fi
  done
  frames=$(grep -oE '^[0-9]+ frames in' "$TMP/err" | grep -oE '^[0-9]+')
  python3 - "$label" "$frames" "$TMP/time" "$TMP/err" <<'PY'
import re, sys
label, frames, time_file, err_file = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
wall, cpu, rss_kb = open(time_file).read().split()[-3:]
step = re.search(r"whole step ([0-9.]+) / ([0-9.]+) ms", open(err_file).read())
p50, p99 = (step.group(1), step.group(2)) if step else ("n/a", "n/a")
print(f"| {label} | {frames} | {float(wall):.2f} | {frames / float(wall):.1f} | {p50} | {p99} | {cpu} | {int(rss_kb) // 1024} |")
PY
}

"$BIN" synth --out "$TMP/v" --seed 301 --frames 250 --fps 25 --width 960 --height 540 --hfov 80 >/dev/null 2>&1
ffmpeg -y -loglevel error -framerate 25 -i "$TMP/v/image_0/%06d.png" -c:v libx264 -preset medium -crf 20 \
  -pix_fmt yuv420p "$TMP/drive.mp4"
echo "| input | frames | wall s | frames/s | step p50 ms | step p99 ms | CPU | peak RSS MB |"
echo "|---|---|---|---|---|---|---|---|"
[ -d "$KITTI" ] && row "KITTI 06 clip (1226x370 PNG), no intrinsics" "$KITTI"
[ -d "$SCENES" ] && row "7-Scenes stretch (640x480 JPEG), calibrated, hand-held" "$SCENES" --platform handheld \
  --calib "$SCENES/calib.txt"
row "960x540 H.264 video, 25 fps, 80 deg FoV given" "$TMP/drive.mp4" --hfov 80
echo
cargo bench --bench video_decode -- "$TMP/drive.mp4" 2>/dev/null | grep -E 'frames/s'
