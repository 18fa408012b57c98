#!/usr/bin/env bash
# Replay a rosbag2 MCAP bag into the openvo node and record its odometry.
# Usage: launch_scripts/replay_bag_into_node.sh BAG.mcap [OUT_ODOM.mcap] [CAMERA_HEIGHT_M]
# Starts the node (reliable input: every frame is processed), records /openvo/odom and
# /openvo/path, plays the bag's images and camera info with their timing, then stops both and
# prints the recorded bag's contents. Evaluate with:
#   openvo run OUT_ODOM.mcap ... or compare against the bag's /ground_truth/odom.
set -euo pipefail
cd "$(dirname "$0")/.."
OPENVO=${OPENVO:-target/release/openvo}
[ -x "$OPENVO" ] || cargo build --release
BAG=${1:?usage: $0 BAG.mcap [OUT_ODOM.mcap] [CAMERA_HEIGHT_M]}
OUT=${2:-odometry.mcap}
HEIGHT=${3:-1.65}
"$OPENVO" node --ros-args -p input_qos:=reliable -p "camera.height:=$HEIGHT" & NODE=$!
"$OPENVO" bag record -o "$OUT" /openvo/odom:nav_msgs/msg/Odometry /openvo/path:nav_msgs/msg/Path & REC=$!
trap 'kill -TERM $NODE $REC 2>/dev/null || true' EXIT
sleep 2
"$OPENVO" bag play "$BAG" --settle 3
sleep 4
kill -TERM "$REC"; wait "$REC" || true
kill -TERM "$NODE"; wait "$NODE" || true
trap - EXIT
"$OPENVO" bag info "$OUT"
