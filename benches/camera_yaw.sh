#!/usr/bin/env bash
# A camera yawed on its mount (`--camera-yaw-deg`), from straight ahead to looking sideways: a
# held-out synthetic drive (world 131, 300 frames at 10 Hz, 80 deg FoV) seen by the same camera
# turned by each yaw, with the window (the default; no network factors beyond 50 deg, where the
# camera looks more to the side than along the axis) and the geometric estimator (the window
# without network factors), as markdown table rows for BENCHMARKS.md. Then the same drive seen
# by cameras yawed without saying so (declared along the axis), which both solve as the mount's
# forward direction.
# Usage: benches/camera_yaw.sh [OPENVO_BINARY] [YAW ...]
# (OPENVO_UNDECLARED_YAWS: the undeclared yaws, default "2 5 10 -10 20"; "" for none)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh
shift || true
YAWS=("$@")
[ ${#YAWS[@]} -gt 0 ] || YAWS=(0 5 10 20 30 45 60 90 -90 170)
read -r -a UNDECLARED <<<"${OPENVO_UNDECLARED_YAWS-2 5 10 -10 20}"

echo "| camera yaw deg | window: t_err % / r_err deg/100m / ATE m / s_err | geometric |"
echo "|---|---|---|"
for yaw in "${YAWS[@]}"; do
  "$BIN" synth --out "$TMP/s" --seed 131 --frames 300 --fps 10 --hfov 80 --camera-yaw-deg "$yaw" 2>/dev/null
  cells=""
  for est in window geometric; do
    out=$("$BIN" run "$TMP/s" --estimator "$est" --hfov 80 --camera-yaw-deg "$yaw" --gt "$TMP/s/poses.txt" 2>/dev/null)
    cells="$cells $(echo "$out" | summary) |"
  done
  echo "| $yaw |$cells"
  rm -rf "$TMP/s"
done
[ ${#UNDECLARED[@]} -gt 0 ] || exit 0
echo
echo "Yawed without saying so (declared 0):"
echo
echo "| camera yaw deg | window | geometric |"
echo "|---|---|---|"
for yaw in "${UNDECLARED[@]}"; do
  "$BIN" synth --out "$TMP/s" --seed 131 --frames 300 --fps 10 --hfov 80 --camera-yaw-deg "$yaw" 2>/dev/null
  cells=""
  for est in window geometric; do
    out=$("$BIN" run "$TMP/s" --hfov 80 --estimator "$est" --gt "$TMP/s/poses.txt" 2>/dev/null)
    cells="$cells $(echo "$out" | summary) |"
  done
  echo "| $yaw |$cells"
  rm -rf "$TMP/s"
done
