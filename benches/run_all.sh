#!/usr/bin/env bash
# Regenerates BENCHMARKS.md: runs every benchmark on this machine and writes the file.
# Needs the test peers (tests/run_all.sh makes .venv/ros and .venv/tools) and installs
# opencv-python-headless into .venv/tools for the flow comparison. Takes about 65 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --all-targets
BIN=target/release/openvo
[ -x .venv/tools/bin/python ] || { echo "run tests/run_all.sh first (it makes .venv/)" >&2; exit 1; }
.venv/tools/bin/pip install -q numpy opencv-python-headless
OUT=$(mktemp)
{
  echo "# Benchmarks"
  echo
  echo "Regenerate with \`benches/run_all.sh\`. Machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(free -g | awk '/Mem:/ {print $2}') GiB, no GPU; $(date -u +%Y-%m-%d)."
  echo
  echo "## Accuracy (\`benches/accuracy.sh\`)"
  echo
  echo "The OpenVO network (weights in models/) and the geometric estimator side by side, same frames;"
  echo "KITTI/XVO protocol (first-frame alignment only, metric)."
  echo "The KITTI clip is shorter than 100 m, so t_err/r_err are undefined there. Synthetic drives use"
  echo "seeds no test uses, 30 s each, 640x384, camera at 1.65 m; frames/s includes PNG decoding."
  echo
  benches/accuracy.sh "$BIN"
  echo
  echo "## Keyframes and the measured road plane (\`benches/keyframes_road.sh\`)"
  echo
  echo "The network three ways on held-out drives (t_err % / r_err deg/100m / ATE m / s_err)."
  echo
  benches/keyframes_road.sh "$BIN"
  echo
  echo "## Conditions the training never showed (\`benches/conditions.sh\`)"
  echo
  echo "One held-out world and route (seed 121, 30 s at 10 Hz, 80 deg FoV given), one thing changed at a time."
  echo
  benches/conditions.sh "$BIN"
  echo
  echo "## A car reversing (\`benches/reversing.sh\`)"
  echo
  echo "Recorded routes backing up through held-out worlds (the training drives all go forward)."
  echo
  benches/reversing.sh "$BIN"
  echo
  echo "## A camera looking backwards (\`benches/rear_camera.sh\`)"
  echo
  echo "Held-out drives seen by a front and a rear camera on the same route."
  echo
  benches/rear_camera.sh "$BIN"
  echo
  echo "## A camera yawed on its mount (\`benches/camera_yaw.sh\`)"
  echo
  echo "One held-out drive seen by the camera turned by each yaw, from straight ahead to sideways."
  echo
  benches/camera_yaw.sh "$BIN"
  echo
  echo "## Where the network takes its scale from (\`cargo bench --bench scale_cues\`)"
  echo
  echo "Predicted over true path with the translational flow scaled above the horizon (ideal: flat) or everywhere (ideal: proportional)."
  echo
  cargo bench --bench scale_cues 2>/dev/null | grep -E '^\|'
  echo
  echo "## Per-stage latency (\`cargo bench --bench stages\`)"
  echo
  cargo bench --bench stages 2>/dev/null | grep -E '^\||^throughput|^per-stage'
  echo
  echo "## Network estimator latency (\`cargo bench --bench network\`)"
  echo
  cargo bench --bench network 2>/dev/null | grep -E '^\||^latency'
  echo
  echo "## Step covariance against the truth (\`cargo bench --bench step_covariance\`)"
  echo
  cargo bench --bench step_covariance 2>/dev/null | grep -E '^\||^step'
  echo
  echo "## CPU backend (\`cargo bench --bench backends --features bench-ndarray\`)"
  echo
  cargo bench --bench backends --features bench-ndarray 2>/dev/null | grep -E '^\||^OpenVO'
  echo
  echo "## Message path over DDS (\`cargo bench --bench message_path\`)"
  echo
  echo "An rclpy peer (ROS 2 Jazzy, Fast DDS with launch_scripts/fastdds_large_buffers.xml) publishes 300 raw"
  echo "640x480 rgb8 images at 20 Hz on loopback; the node runs with a trivial estimator."
  echo
  OPENVO_ROS_PYTHON=$PWD/.venv/ros/bin/python unshare -n bash -c 'ip link set lo up && cargo bench --bench message_path 2>/dev/null' | grep -E '^message path|^node counters'
  echo
  echo "## Soak (\`benches/soak.sh\`)"
  echo
  echo "20 000 synthetic 64x48 rgb8 images from an rclpy peer (as fast as it publishes) through the binary node"
  echo "(default estimator) over DDS on loopback; the node's RSS sampled every second."
  echo
  unshare -n bash -c 'ip link set lo up && benches/soak.sh 20000' | grep '^soak'
  echo
  echo "## Optical flow against OpenCV DIS (\`benches/flow_vs_opencv.py\`)"
  echo
  echo "End-point error against the exact flow of synthetic frame pairs (640x384, 10 Hz), time per pair;"
  echo "OpenCV with 2 threads, openvo with 2 threads (time measured inside \`openvo flow\`)."
  echo
  .venv/tools/bin/python benches/flow_vs_opencv.py "$BIN"
  echo
  echo "At 2.5 Hz (flows of 100-200+ px):"
  echo
  OPENVO_FLOW_FPS=2.5 .venv/tools/bin/python benches/flow_vs_opencv.py "$BIN"
  echo
  echo "## Metric depth prior (\`cargo bench --bench depth_prior\`)"
  echo
  echo "The road-plane depth prior (configured mount) against exact synthetic depth, on the pixels it covers."
  echo
  cargo bench --bench depth_prior 2>/dev/null | grep -E '^\|'
  echo
  echo "## Synthetic world rendering speed (\`cargo bench --bench synth_render\`)"
  echo
  cargo bench --bench synth_render 2>/dev/null | grep -E '^\|'
  echo
  echo "## Focal-length self-calibration (\`benches/intrinsics.sh 11\`)"
  echo
  echo "Synthetic 640x384 cameras, random FoV 40-120 deg and pitch -3..3 deg (not given), on the first 15 s"
  echo "of KITTI routes 00-10 at 10 Hz; errors of fx; reliable estimates are the ones openvo uses."
  echo
  benches/intrinsics.sh 11 "$BIN"
} > "$OUT"
mv "$OUT" BENCHMARKS.md
echo "BENCHMARKS.md written"
