#!/usr/bin/env bash
# Start the openvo node on a robot that already publishes its TF tree (robot_state_publisher or a
# static_transform_publisher): the camera mount (height, pitch, roll, offsets) is read from the
# transform BASE_FRAME -> the images' frame_id instead of camera.* parameters, and the node does
# not publish its own base -> camera transform. BASE_FRAME's origin must be on the ground.
# Usage: launch_scripts/node_on_robot.sh IMAGE_TOPIC [BASE_FRAME (default base_footprint)] [more --ros-args ...]
set -euo pipefail
cd "$(dirname "$0")/.."
OPENVO=${OPENVO:-target/release/openvo}
[ -x "$OPENVO" ] || cargo build --release
TOPIC=${1:?usage: $0 IMAGE_TOPIC [BASE_FRAME]}
BASE=${2:-base_footprint}
shift; shift || true
exec "$OPENVO" node --ros-args -r "image:=$TOPIC" -p camera.mount_source:=tf -p "base_frame:=$BASE" "$@"
