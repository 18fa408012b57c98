#!/usr/bin/env bash
# Start the openvo node with the parameter file (default config/openvo.yaml).
# Usage: launch_scripts/node_with_params.sh [PARAMS.yaml] [more --ros-args ...]
# Env: OPENVO (binary, default target/release/openvo), ROS_DOMAIN_ID.
set -euo pipefail
cd "$(dirname "$0")/.."
OPENVO=${OPENVO:-target/release/openvo}
[ -x "$OPENVO" ] || cargo build --release
PARAMS=${1:-config/openvo.yaml}
shift || true
exec "$OPENVO" node --ros-args --params-file "$PARAMS" "$@"
