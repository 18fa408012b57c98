#!/usr/bin/env bash
# The estimators under conditions the training drives never showed: one held-out synthetic
# world and route (seed 121, 30 s at 10 Hz, 80 deg FoV given, the camera height the only mount
# prior) rendered clear and then with one thing changed at a time: moving traffic, motion blur,
# JPEG artefacts, heavy sensor noise, jittered stamps, dropped frames, the camera pitched, rolled,
# lower or higher than any training mount, highway speed, crossing roads. The window (the
# default: the keyframe window with the OpenVO network's steps as factors) and the geometric
# estimator (the window without them) side by side on the same frames, as markdown table rows
# for BENCHMARKS.md.
# Usage: benches/conditions.sh [OPENVO_BINARY]   (env OPENVO_CONDITIONS_SEED, default 121)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh
SEED=${OPENVO_CONDITIONS_SEED:-121}

# label | synth arguments | run arguments
CONDITIONS=(
  "clear||"
  "moving vehicles (8)|--moving-vehicles 8|"
  "motion blur 15 ms|--motion-blur-ms 15|"
  "JPEG quality 40|--jpeg-quality 40|"
  "sensor noise 6 grey levels (clear: 1.5)|--noise 6|"
  "stamp jitter 5 ms (std)|--stamp-jitter 0.005|"
  "10 % of frames dropped|--drop-probability 0.1|"
  "camera pitched 5 deg down (not given)|--camera-pitch-deg 5|"
  "camera rolled 3 deg (not given)|--camera-roll-deg 3|"
  "camera 1.0 m up (given)|--camera-height 1.0|--camera-height 1.0"
  "camera 2.5 m up (given)|--camera-height 2.5|--camera-height 2.5"
  "highway, up to 33 m/s|--max-speed 33|"
  "crossing roads|--intersections|"
)
echo "| condition | window: t_err % / r_err deg/100m / ATE m / s_err | geometric | frames/s (window) |"
echo "|---|---|---|---|"
for c in "${CONDITIONS[@]}"; do
  IFS='|' read -r label synth_args run_args <<<"$c"
  # shellcheck disable=SC2086
  "$BIN" synth --out "$TMP/s" --seed "$SEED" --fps 10 --frames 300 --hfov 80 $synth_args 2>/dev/null
  cells="" fps=""
  for est in window geometric; do
    # shellcheck disable=SC2086
    if out=$("$BIN" run "$TMP/s" --estimator "$est" --hfov 80 $run_args --gt "$TMP/s/poses.txt" 2>"$TMP/err"); then
      [ -n "$fps" ] || fps=$(grep -oE '\(([0-9.]+) frames/s\)' "$TMP/err" | grep -oE '[0-9.]+' || echo "n/a")
      cells="$cells $(echo "$out" | summary) |"
    else
      cells="$cells failed: $(tail -1 "$TMP/err") |"
    fi
  done
  echo "| $label |$cells $fps |"
  rm -rf "$TMP/s"
done
