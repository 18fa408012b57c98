#!/usr/bin/env bash
# Start the openvo node against a camera's image topic (CameraInfo is read from the sibling
# 'camera_info' topic, as image_transport lays them out).
# Usage: launch_scripts/node_on_camera.sh /front_camera/image_raw [CAMERA_HEIGHT_M] [more --ros-args ...]
set -euo pipefail
cd "$(dirname "$0")/.."
OPENVO=${OPENVO:-target/release/openvo}
[ -x "$OPENVO" ] || cargo build --release
TOPIC=${1:?usage: $0 IMAGE_TOPIC [CAMERA_HEIGHT_M]}
HEIGHT=${2:-1.65}
shift; shift || true
exec "$OPENVO" node --ros-args -r "image:=$TOPIC" -p "camera.height:=$HEIGHT" "$@"
