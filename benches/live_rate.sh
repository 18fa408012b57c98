#!/usr/bin/env bash
# Live rate: real frames (the 7-Scenes stretch, 640x480, as mono8; the KITTI 06 clip, 1226x370)
# published by an rclpy peer as a camera driver does (best effort, keep last 5) at RATES, through
# the binary node (default estimator) over DDS. One markdown row per input and rate: frames that
# got odometry, the node's skipped and processed counts, and the publish-to-odometry latency p50
# / p99 the peer measured.
# Needs the test peers (tests/run_all.sh makes .venv/ros and .venv/tools). Run inside a private
# network namespace so that nothing else on the machine joins the DDS domain:
#   unshare -n bash -c 'ip link set lo up && benches/live_rate.sh'
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release/openvo}
PY=${OPENVO_ROS_PYTHON:-.venv/ros/bin/python}
TOOLS=${OPENVO_TOOLS_PYTHON:-.venv/tools/bin/python}
. benches/common.sh
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-72}

# frames DIR IMAGES OUT N: the first N images of DIR/IMAGES as raw mono8 with a manifest.
frames() {
  "$TOOLS" - "$1/$2" "$3" "$4" <<'PY'
import cv2, json, os, sys
src, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
os.makedirs(out, exist_ok=True)
files = []
for i, name in enumerate(sorted(os.listdir(src))[:n]):
    grey = cv2.imread(os.path.join(src, name), cv2.IMREAD_GRAYSCALE)
    files.append(f"frame_{i:06d}.raw")
    open(os.path.join(out, files[-1]), "wb").write(grey.tobytes())
h, w = grey.shape
json.dump({"width": w, "height": h, "stamps_ns": [], "files": files}, open(os.path.join(out, "manifest.json"), "w"))
PY
}

# row LABEL DIR RATE NODE_ARGS...: stamps at RATE, the node started fresh, the peer's report.
row() {
  local label=$1 dir=$2 rate=$3
  shift 3
  "$TOOLS" - "$dir/manifest.json" "$rate" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
m["stamps_ns"] = [1_000_000_000_000 + round(i * 1e9 / float(sys.argv[2])) for i in range(len(m["files"]))]
json.dump(m, open(sys.argv[1], "w"))
PY
  "$BIN" node --ros-args -p diagnostics_period_s:=0.5 "$@" >"$TMP/node.log" 2>&1 &
  local node=$!
  "$PY" tests/peers/replay_frames.py --dir "$dir" --rate "$rate" --best-effort --timeout 5 >"$TMP/report.json"
  kill -INT "$node"
  wait "$node" || true
  "$TOOLS" - "$TMP/report.json" "$label" "$rate" <<'PY'
import json, sys
r = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
print(f"| {sys.argv[2]} | {sys.argv[3]} Hz | {r['sent']} | {len(r['odom'])} ({100 * len(r['odom']) / r['sent']:.0f} %) | {r['latency_p50_ms']} | {r['latency_p99_ms']} |")
PY
}

echo "| input | rate | frames sent | with odometry | latency p50 ms | latency p99 ms |"
echo "|---|---|---|---|---|---|"
if [ -d "$SCENES" ]; then
  frames "$SCENES" image_2 "$TMP/scenes" 150
  for rate in 10 30; do
    row "7-Scenes stretch (640x480), platform handheld, calibrated" "$TMP/scenes" "$rate" \
      -p camera.fx:=585.0 -p platform:=handheld
  done
fi
if [ -d "$KITTI" ]; then
  frames "$KITTI" image_0 "$TMP/kitti" 51
  for rate in 10 30; do
    row "KITTI 06 clip (1226x370), no intrinsics" "$TMP/kitti" "$rate"
  done
fi
