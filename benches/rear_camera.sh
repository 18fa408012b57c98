#!/usr/bin/env bash
# A camera looking backwards (mount yaw 180 deg, `--camera-yaw-deg 180`): held-out synthetic
# drives seen by a front and a rear camera on the same route, the window (the default: the
# keyframe window with the OpenVO network's steps as factors) and the geometric estimator (the
# window without them), as markdown table rows for BENCHMARKS.md.
#   cruise 10 Hz   world 131, 300 frames (30 s), 80 deg FoV
#   cruise 2.5 Hz  world 133, 120 frames (48 s), 80 deg FoV
#   park           world 131, 70 deg FoV: 6 s forward at 5 m/s, brake, stand, back up at 2 m/s for
#                  9 s through a curve (radius 25 m), stop (the route of benches/reversing.sh)
# Usage: benches/rear_camera.sh [OPENVO_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh

# The park route of benches/reversing.sh.
python3 benches/route.py "6,5,5,0.01;2,5,0,0;1,0,0,0;1.5,0,-2,0;6,-2,-2,-0.04;1.5,-2,0,0;2,0,0,0" "$TMP/park.txt"

# label | synth options | FoV
CASES=(
  "cruise 10 Hz|--seed 131 --frames 300 --fps 10|80"
  "cruise 2.5 Hz|--seed 133 --frames 120 --fps 2.5|80"
  "park|--seed 131 --route $TMP/park.txt --frames $(wc -l <"$TMP/park.txt")|70"
)
echo "| drive | camera | window: t_err % / r_err deg/100m / ATE m / s_err | geometric |"
echo "|---|---|---|---|"
for c in "${CASES[@]}"; do
  IFS='|' read -r label options hfov <<<"$c"
  for yaw in 0 180; do
    camera=$([ "$yaw" = 0 ] && echo front || echo rear)
    # shellcheck disable=SC2086
    "$BIN" synth --out "$TMP/s" $options --hfov "$hfov" --camera-yaw-deg "$yaw" 2>/dev/null
    cells=""
    for est in window geometric; do
      out=$("$BIN" run "$TMP/s" --estimator "$est" --hfov "$hfov" --camera-yaw-deg "$yaw" --gt "$TMP/s/poses.txt" 2>/dev/null)
      cells="$cells $(echo "$out" | summary) |"
    done
    echo "| $label | $camera |$cells"
    rm -rf "$TMP/s"
  done
done
