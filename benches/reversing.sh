#!/usr/bin/env bash
# A car reversing: recorded routes through held-out synthetic worlds, the window (the default:
# the keyframe window with the OpenVO network's steps as factors) and the geometric estimator
# (the window without them) side by side on the same frames, as markdown table rows for
# BENCHMARKS.md. The network's training drives all go forward.
#   park      drive 6 s forward at 5 m/s, brake, stand 1 s, back up at 2 m/s for 9 s through a
#             curve (radius 25 m), stop; 70 deg FoV, world 131 (20 s, 50 m)
#   reverse   stand 1 s, back up to 5 m/s and along a curve (radius 50 m) for 8 s, stop; 90 deg
#             FoV, world 132 (14 s, 50 m)
# Usage: benches/reversing.sh [OPENVO_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh

# label | phases | seed | FoV
CASES=(
  "park|6,5,5,0.01;2,5,0,0;1,0,0,0;1.5,0,-2,0;6,-2,-2,-0.04;1.5,-2,0,0;2,0,0,0|131|70"
  "reverse|1,0,0,0;2,0,-5,0;8,-5,-5,-0.02;2,-5,0,0;1,0,0,0|132|90"
)
echo "| drive | estimator | path m | ATE m | s_err | RPE rotation deg/frame |"
echo "|---|---|---|---|---|---|"
for c in "${CASES[@]}"; do
  IFS='|' read -r label phases seed hfov <<<"$c"
  python3 benches/route.py "$phases" "$TMP/route.txt"
  frames=$(wc -l <"$TMP/route.txt")
  "$BIN" synth --out "$TMP/s" --seed "$seed" --route "$TMP/route.txt" --frames "$frames" --hfov "$hfov" 2>/dev/null
  for est in window geometric; do
    out=$("$BIN" run "$TMP/s" --estimator "$est" --hfov "$hfov" --gt "$TMP/s/poses.txt" 2>/dev/null)
    echo "| $label | $est | $(echo "$out" | metric path_length_m ate_m s_err rpe_rot_mean_deg) |"
  done
  rm -rf "$TMP/s"
done
