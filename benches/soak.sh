#!/usr/bin/env bash
# Soak: FRAMES synthetic images (default 20 000, 64x48 rgb8, 400 Hz) from an rclpy peer through the
# binary node (default estimator) over DDS. Samples the node's RSS every second and prints one
# markdown line: RSS after warm-up (10 % of the run) and at the end, the growth, the longest path
# published, and the node's own accounting from its last diagnostics.
# Needs the test peers (tests/run_all.sh makes .venv/ros). Run inside a private network namespace
# so that nothing else on the machine joins the DDS domain:
#   unshare -n bash -c 'ip link set lo up && benches/soak.sh'
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release/openvo}
FRAMES=${1:-20000}
PY=${OPENVO_ROS_PYTHON:-.venv/ros/bin/python}
[ -x "$BIN" ] || cargo build --release
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-71}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

"$BIN" node --ros-args -p diagnostics_period_s:=0.5 -p path_max_length:=500 >"$TMP/node.log" 2>&1 &
NODE=$!
(while kill -0 "$NODE" 2>/dev/null; do
  awk '/VmRSS/ {print $2}' "/proc/$NODE/status" 2>/dev/null || true
  sleep 1
done) >"$TMP/rss" &
SAMPLER=$!
start=$(date +%s.%N)
"$PY" tests/peers/ros_peer.py --frames "$FRAMES" --rate 400 --count-only --timeout 60 >"$TMP/report.json"
end=$(date +%s.%N)
kill -INT "$NODE"
wait "$NODE" || true
wait "$SAMPLER" || true

python3 - "$TMP/report.json" "$TMP/rss" "$FRAMES" "$start" "$end" <<'EOF'
import json, sys
report = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
rss = [int(x) for x in open(sys.argv[2]).read().split()]
frames, seconds = int(sys.argv[3]), float(sys.argv[5]) - float(sys.argv[4])
warm = rss[max(1, len(rss) // 10)]
final = rss[-1]
last = report["diagnostics"][-1]["values"]
n = lambda k: int(last[k])
accounted = n("frames_processed") + n("frames_dropped_non_monotonic") + n("frames_undecodable") + n("frames_without_estimator")
print(f"soak: {report.get('sent', 0)} images sent in {seconds:.0f} s; the node received {n('frames_in')} "
      f"(processed {n('frames_processed')}, dropped with a reason {n('frames_in') - n('frames_processed')}, "
      f"accounted {accounted}), published {n('odometry_out')} odometry "
      f"({report.get('odom_non_finite', 0)} with a non-finite number among the {report.get('odom_count', 0)} received); "
      f"RSS {warm / 1024:.1f} MiB after warm-up, {final / 1024:.1f} MiB at the end "
      f"({100 * (final - warm) / warm:+.1f} %), peak {max(rss) / 1024:.1f} MiB; longest path {max(report['path_len'] or [0])} poses "
      f"(path_max_length 500)")
EOF
