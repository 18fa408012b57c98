#!/usr/bin/env bash
# Regenerates BENCHMARKS.md: the current numbers, one section per benchmark, each headed by the
# command, commit, machine and date that gave it. With no argument every benchmark runs (about
# 70 minutes on 2 cores); with section names only those run and the other sections are kept as
# they are in BENCHMARKS.md (their own headings say when and where they were made).
# Needs the test peers (tests/run_all.sh makes .venv/ros and .venv/tools) and installs
# opencv-python-headless into .venv/tools for the flow comparison.
# Usage: benches/run_all.sh [SECTION ...]   (benches/run_all.sh --list names them)
set -euo pipefail
cd "$(dirname "$0")/.."

SECTIONS=(accuracy conditions reversing rear_camera camera_yaw robot_floor intrinsics observability scale_cues depth_prior flow flow_independent
  stages realtime network step_covariance pose_covariance rgbd_baseline backends message_path live_rate soak synth_render)
if [ "${1:-}" = "--list" ]; then
  printf '%s\n' "${SECTIONS[@]}"
  exit 0
fi
WANTED=("$@")
[ ${#WANTED[@]} -gt 0 ] || WANTED=("${SECTIONS[@]}")
for w in "${WANTED[@]}"; do
  printf '%s\n' "${SECTIONS[@]}" | grep -qxF "$w" || { echo "unknown section '$w' (--list names them)" >&2; exit 2; }
done

cargo build --release --all-targets
BIN=target/release/openvo
[ -x .venv/tools/bin/python ] || { echo "run tests/run_all.sh first (it makes .venv/)" >&2; exit 1; }
.venv/tools/bin/pip install -q numpy opencv-python-headless

COMMIT=$(git rev-parse --short HEAD)
# Uncommitted changes to what is measured are said, not hidden.
if [ -n "$(git status --porcelain -- src benches models Cargo.toml Cargo.lock)" ]; then COMMIT="$COMMIT with uncommitted changes"; fi
MACHINE="$(nproc) cores ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)), $(free -g | awk '/Mem:/ {print $2}') GiB, no GPU"
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

# section KEY TITLE COMMAND DESCRIPTION [RUN]: runs RUN (a shell line; default COMMAND, the one
# shown) into section KEY's file.
section() {
  local key=$1 title=$2 command=$3 description=$4 run=${5:-$3} start=$SECONDS
  printf '%s\n' "${WANTED[@]}" | grep -qxF "$key" || return 0
  echo "running $key: $command" >&2
  {
    echo "<!-- section: $key -->"
    echo "## $title"
    echo
    echo "\`$command\` · $COMMIT · $MACHINE · $(date -u +%Y-%m-%d)"
    echo
    echo "$description"
    echo
    bash -c "$run" || echo "(the command failed with exit status $?)"
    echo
  } >"$OUT/$key.md"
  echo "$key: $((SECONDS - start)) s" >&2
}
# cargo bench's table rows (its other output is progress).
bench_rows() { echo "cargo bench --bench $1 2>/dev/null | grep -E '$2'"; }
DDS="unshare -n bash -c 'ip link set lo up && "

section accuracy "Accuracy" "benches/accuracy.sh" \
  "KITTI/XVO protocol (first-frame alignment only, metric); each estimator's cell is t_err % / r_err deg/100m / ATE m / s_err. The KITTI clip is shorter than 100 m (no t_err, r_err). Synthetic drives: 30 s, 640x384, camera at 1.65 m. frames/s includes PNG decoding."
section conditions "Conditions the training never showed" "benches/conditions.sh" \
  "One held-out world and route (seed 121, 30 s at 10 Hz, 80 deg FoV given), one thing changed at a time."
section reversing "A car reversing" "benches/reversing.sh" \
  "Recorded routes backing up through held-out worlds (the training drives all go forward)."
section rear_camera "A camera looking backwards" "benches/rear_camera.sh" \
  "Held-out drives seen by a front and a rear camera on the same route."
section camera_yaw "A camera yawed on its mount" "benches/camera_yaw.sh" \
  "One held-out drive (world 131, 30 s at 10 Hz, 80 deg FoV) seen by the camera turned by each yaw; declared first, then not."
section robot_floor "A ground robot's camera" "benches/robot_floor.sh" \
  "Held-out synthetic halls (synth --platform robot, 20 s at 10 Hz, 640x384, 80 deg FoV given; the camera 0.3 m above a tiled floor among block walls and crates, drives up to 0.6 m/s, turns on the spot), run as a robot with its camera height."
section intrinsics "Focal-length self-calibration" "benches/intrinsics.sh 11" \
  "Synthetic 640x384 cameras, random FoV 40-120 deg and pitch -3..3 deg (not given), on the first 15 s of KITTI routes 00-10 at 10 Hz and the same drives at 20 Hz (held out: the uncertainty's calibration was measured on seeds 601-633); errors of fx; reliable estimates are the ones openvo uses."
section observability "What the real clips can and cannot tell" "benches/observability.sh" \
  "On a straight road the road plane gives a step's length in proportion to the focal length assumed, so the KITTI clip, which hardly turns, cannot show its focal length; on the 7-Scenes stretch the rotation read from the images about the camera's x and y axes is smaller than the ground truth's, for openvo and for OpenCV alike, and not on synthetic frames whose truth is exact."
section scale_cues "Where the network takes its scale from" "cargo bench --bench scale_cues" \
  "Predicted over true path with the translational flow scaled above the horizon (ideal: flat) or everywhere (ideal: proportional)." \
  "$(bench_rows scale_cues '^\|')"
section depth_prior "Metric depth prior" "cargo bench --bench depth_prior" \
  "The road-plane depth prior (configured mount) against exact synthetic depth, on the pixels it covers." \
  "$(bench_rows depth_prior '^\|')"
section flow "Optical flow against OpenCV DIS" \
  ".venv/tools/bin/python benches/flow_vs_opencv.py $BIN && echo && OPENVO_FLOW_FPS=2.5 .venv/tools/bin/python benches/flow_vs_opencv.py $BIN" \
  "End-point error against the exact flow of synthetic frame pairs (640x384), at 10 Hz and then 2.5 Hz, time per pair; both with 2 threads (openvo's time measured inside \`openvo flow\`)."
section flow_independent "Optical flow on real images against OpenCV DIS" ".venv/tools/bin/python benches/flow_independent.py $BIN" \
  "Pairs openvo's renderer did not make: 6 frames of each real clip, each warped by OpenCV onto a second view by the homography a plane induces under a random camera motion (turns up to 2 deg, translations up to 6 % of the plane's distance, the plane tilted up to 30 deg), so the exact flow is known at every pixel; mean end-point error over the pixels whose target stays in view, time per pair, both with 2 threads. openvo accurate runs OpenCV DIS MEDIUM's settings (patches of 8 every 3 px to the half-resolution level, refinement) but 16 iterations instead of 25 (chosen on the renderer's pairs above, the development set; these pairs validate it)."
section stages "Per-stage latency" "cargo bench --bench stages" \
  "640x384 synthetic frames, p50/p99 ms: PNG decode, the flow, the geometric estimator's step, serialising the outputs; single process, no DDS." \
  "$(bench_rows stages '^\||^throughput|^per-stage')"
section realtime "Real time as a user runs it" "benches/realtime.sh" \
  "\`openvo run\` with the default estimator, wall time from start to exit (start-up, decoding and self-calibration included), on real clips and a 960x540 H.264 video a dashcam would write, each the fastest of 3 runs (this machine's speed varies by about 10 % from run to run, and over tens of minutes by up to two and a half times); the whole step's p50/p99 from the run summary, CPU (100 % a core) and peak resident memory of that run; then the video's H.264 decoding alone on one thread, the same work every run: the machine's speed when the rows were measured (on 2026-12-24 it read from 82 to 207 frames/s), so only rows measured together compare."
section network "Network and estimator latency" "cargo bench --bench network" \
  "The OpenVO network on 640x384 synthetic frames stage by stage, and each estimator's whole step (the window, the geometric estimator, the network's own steps), p50/p99 ms." \
  "$(bench_rows network '^\||^latency')"
section step_covariance "Step covariance against the truth" "cargo bench --bench step_covariance" \
  "Pairs 0.2 s apart of the KITTI clip (with its calibration) and held-out drives: the step's error against the truth normalised by the covariance reported with it, the network's own steps (network-only) beside the window's (share within 2 sigma: 95 % when calibrated; RMS: 1)." \
  "$(bench_rows step_covariance '^\||^step')"
section pose_covariance "Pose covariance against the truth" "benches/pose_covariance.sh" \
  "Every frame's position error (first-frame alignment) against the position covariance published with it: the share of frames inside the 3-sigma ellipsoid (NEES <= 9; calibrated: 97.1 %) and the median NEES (calibrated: 2.37; larger: over-confident, smaller: under-confident), with the ATE (first-frame alignment, and after a Sim(3) fit: the only one for a hand-held camera without depth, whose scale is not observed). Run as a user would: camera-height sigma 5 cm, the intrinsics' own (calibrated 0.5 %, a configured FoV 2 %, the default FoV 45 %), and where measured depths hold the scale the depth camera's 1 % instead of the height's; the estimators' shared biases were measured on development drives (synthetic seeds 201-203), none of the inputs here; the window's pitch bias also carries each run's road-plane tilt uncertainty, measured on the run itself (its road points' spread about their plane over their depth)."
section rgbd_baseline "The kitchen's depth against an independent baseline" ".venv/tools/bin/python benches/rgbd_baseline.py $BIN" \
  "The 7-Scenes stretch with its depth images: OpenCV PnP (Lucas-Kanade tracks back-projected on the first frame's depth, RANSAC) on pairs 1, 3 and 6 frames apart, every third frame, beside openvo's window (--platform handheld --use-depth, calibrated): each cell the median ratio of the step's length / of its rotation angle (the pairs whose true step moved 1 cm / turned 1 deg a frame apart or more). Where the two agree with each other and not with the ground truth (KinectFusion on the depth camera, whose colour camera was never calibrated against it), the pose covariance cannot cover the difference without knowing it."
section backends "CPU backend" "cargo bench --bench backends --features bench-ndarray" \
  "The OpenVO network (CPU configuration) on each burn CPU backend: forward at batch 1, a training step at batch 16, p50." \
  "cargo bench --bench backends --features bench-ndarray 2>/dev/null | grep -E '^\||^OpenVO'"
section message_path "Message path over DDS" "OPENVO_ROS_PYTHON=.venv/ros/bin/python cargo bench --bench message_path" \
  "An rclpy peer (ROS 2 Jazzy, Fast DDS with launch_scripts/fastdds_large_buffers.xml) publishes 300 raw 640x480 rgb8 images at 20 Hz on loopback; the node runs with a trivial estimator; in a private loopback namespace." \
  "${DDS}OPENVO_ROS_PYTHON=.venv/ros/bin/python cargo bench --bench message_path 2>/dev/null' | grep -E '^message path|^node counters'"
section live_rate "Live rate over DDS" "benches/live_rate.sh" \
  "Real frames published by an rclpy peer as a camera driver does (best effort, keep last 5, mono8) at 10 and 30 Hz through the binary node (default estimator) over DDS on loopback: the frames that got odometry (the node measures the newest frame waiting and skips older ones) and the publish-to-odometry latency the peer measured." \
  "${DDS}benches/live_rate.sh' | grep '^|'"
section soak "Soak" "benches/soak.sh 20000" \
  "20 000 synthetic 64x48 rgb8 images from an rclpy peer (as fast as it publishes) through the binary node (default estimator) over DDS on loopback; the node's RSS sampled every second." \
  "${DDS}benches/soak.sh 20000' | grep '^soak'"
section synth_render "Synthetic world rendering speed" "cargo bench --bench synth_render" \
  "Frames rendered per second by \`openvo synth\`'s renderer." \
  "$(bench_rows synth_render '^\|')"

# BENCHMARKS.md anew: the sections just run, the others as they were, in SECTIONS' order.
python3 - BENCHMARKS.md "$OUT" "${SECTIONS[@]}" <<'EOF'
import os, re, sys
path, fresh, keys = sys.argv[1], sys.argv[2], sys.argv[3:]
old = {}
if os.path.exists(path):
    for m in re.finditer(r"<!-- section: (\w+) -->\n.*?(?=<!-- section: |\Z)", open(path).read(), re.S):
        old[m.group(1)] = m.group(0)
parts = ["# Benchmarks\n\nCurrent numbers only, one section per benchmark, each headed by the command, commit,\n"
         "machine and date that gave it. Regenerate all with `benches/run_all.sh`, or some with\n"
         "`benches/run_all.sh SECTION...` (`--list` names them). What earlier runs measured is in git.\n"
         "How the network was trained, and its ablations, are in models/MODEL_CARD.md.\n\n"]
for key in keys:
    f = os.path.join(fresh, key + ".md")
    text = open(f).read() if os.path.exists(f) else old.get(key)
    if text:
        parts.append(text.rstrip("\n") + "\n\n")
open(path, "w").write("".join(parts).rstrip("\n") + "\n")
EOF
echo "BENCHMARKS.md written ($(wc -c <BENCHMARKS.md) characters)"
