#!/usr/bin/env bash
# A camera looking backwards (mount yaw 180 deg, `--camera-yaw-deg 180`): held-out synthetic
# drives seen by a front and a rear camera on the same route, the OpenVO network (default; a
# rear camera's pairs shown to it backwards in time) and the geometric estimator, as markdown
# table rows for BENCHMARKS.md.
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
echo "| drive | camera | estimator | path m | t_err % | r_err deg/100 m | ATE m | s_err |"
echo "|---|---|---|---|---|---|---|---|"
for c in "${CASES[@]}"; do
  IFS='|' read -r label options hfov <<<"$c"
  for yaw in 0 180; do
    camera=$([ "$yaw" = 0 ] && echo front || echo rear)
    # shellcheck disable=SC2086
    "$BIN" synth --out "$TMP/s" $options --hfov "$hfov" --camera-yaw-deg "$yaw" 2>/dev/null
    for est in network geometric; do
      out=$("$BIN" run "$TMP/s" --estimator "$est" --hfov "$hfov" --camera-yaw-deg "$yaw" --gt "$TMP/s/poses.txt" 2>/dev/null)
      echo "| $label | $camera | $est | $(echo "$out" | metric path_length_m t_err_percent r_err_deg_per_100m ate_m s_err) |"
    done
    rm -rf "$TMP/s"
  done
done
