#!/usr/bin/env bash
# The network estimator with and without keyframes and the measured road plane, side by side in
# one run on held-out synthetic drives (30 s, 640x384, hfov given; some with the camera pitched
# more than openvo is told). Columns: t_err % / r_err deg/100m / ATE m / s_err.
#  - consecutive frames, mount's plane: --keyframe-interval 0 --fixed-road-plane (before keyframes)
#  - keyframes, mount's plane:          --fixed-road-plane
#  - keyframes, measured plane:         the defaults
# Usage: benches/keyframes_road.sh [OPENVO_BINARY]   (cases: env OPENVO_CASES, "seed fps hfov pitch;...")
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/openvo}
. benches/common.sh
CASES=${OPENVO_CASES:-"101 20 60 0;102 20 90 0;103 20 60 0;107 20 60 1.5;104 10 60 0;104 10 60 2;105 10 90 -2;106 5 60 2;101 2.5 60 2;105 2.5 90 -2"}
run() {
  "$BIN" run "$TMP/s" --estimator network --hfov "$hfov" "$@" --gt "$TMP/s/poses.txt" 2>"$TMP/err" |
    python3 -c "import json,sys; d=json.load(sys.stdin); print('%.2f / %.2f / %.2f / %.3f' % (d['t_err_percent'], d['r_err_deg_per_100m'], d['ate_m'], d['s_err']))"
}
echo "| drive | rate | pitch not told | consecutive frames, mount's plane | keyframes 0.2 s, mount's plane | keyframes, measured plane | plane found |"
echo "|---|---|---|---|---|---|---|"
IFS=';' read -ra list <<<"$CASES"
for c in "${list[@]}"; do
  read -r seed fps hfov pitch <<<"$c"
  rm -rf "$TMP/s"
  "$BIN" synth --out "$TMP/s" --seed "$seed" --fps "$fps" --frames "$(python3 -c "print(int(30*$fps))")" \
    --hfov "$hfov" --camera-pitch-deg="$pitch" 2>/dev/null
  a=$(run --keyframe-interval 0 --fixed-road-plane)
  b=$(run --fixed-road-plane)
  m=$(run)
  found=$(grep -oE 'pitch [-+0-9.]+ deg' "$TMP/err" || echo "not measured")
  echo "| seed $seed, $hfov deg | $fps Hz | $pitch deg | $a | $b | $m | $found |"
done
