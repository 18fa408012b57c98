#!/usr/bin/env python3
"""rclpy peer: publishes raw mono8 frames from a folder (frame_NNNNNN.raw with a manifest) as
sensor_msgs/Image with the given stamps, then waits for the node's odometry for every stamp and
prints it as one JSON line, with the publish-to-odometry latency's p50/p99 over the frames that got
odometry. Used by tests/node_kitti_clip.rs and benches/live_rate.sh (--best-effort: as a camera
driver publishes, sensor-data QoS).

Manifest (manifest.json): {"width": W, "height": H, "stamps_ns": [...], "files": [...]}.
"""
import argparse
import json
import os
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, QoSReliabilityPolicy, QoSHistoryPolicy
from sensor_msgs.msg import Image
from nav_msgs.msg import Odometry


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", required=True)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--best-effort", action="store_true", help="publish best effort, keep last 5 (a camera)")
    args = ap.parse_args()
    manifest = json.load(open(os.path.join(args.dir, "manifest.json")))
    rclpy.init()
    node = Node("openvo_replay_peer")
    qos = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE, history=QoSHistoryPolicy.KEEP_LAST)
    if args.best_effort:
        qos = QoSProfile(depth=5, reliability=QoSReliabilityPolicy.BEST_EFFORT, history=QoSHistoryPolicy.KEEP_LAST)
    pub = node.create_publisher(Image, "/camera/image_raw", qos)
    odom = {}
    sent_at = {}
    latency_s = {}

    def on_odom(msg):
        key = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if key in sent_at:
            latency_s[key] = time.time() - sent_at[key]
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        odom[key] = {"stamp_ns": key, "p": [p.x, p.y, p.z], "q": [q.x, q.y, q.z, q.w],
                     "cov_xx": msg.pose.covariance[0]}

    odom_sub = node.create_subscription(Odometry, "/openvo/odom", on_odom, 100)
    # Both directions matched before the first frame: the node's image reader and its odometry
    # writer (each discovered, so reliable delivery covers the first message either way).
    deadline = time.time() + 30
    while (pub.get_subscription_count() == 0 or odom_sub.get_publisher_count() == 0) and time.time() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    if pub.get_subscription_count() == 0 or odom_sub.get_publisher_count() == 0:
        raise SystemExit("the node's image subscription or odometry publisher was not discovered in 30 s")
    w, h = manifest["width"], manifest["height"]
    for stamp, name in zip(manifest["stamps_ns"], manifest["files"]):
        img = Image(height=h, width=w, encoding="mono8", step=w)
        img.header.stamp.sec, img.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        img.header.frame_id = "camera_optical_frame"
        img.data = open(os.path.join(args.dir, name), "rb").read()
        sent_at[stamp] = time.time()
        pub.publish(img)
        t_next = time.time() + 1.0 / args.rate
        while time.time() < t_next:
            rclpy.spin_once(node, timeout_sec=max(0.0, t_next - time.time()))
    deadline = time.time() + args.timeout
    while len(odom) < len(manifest["files"]) and time.time() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    waits = sorted(latency_s.values())
    quantile_ms = lambda q: round(1e3 * waits[round(q * (len(waits) - 1))], 1) if waits else None
    print(json.dumps({"sent": len(manifest["files"]), "odom": [odom[k] for k in sorted(odom)],
                      "latency_p50_ms": quantile_ms(0.5), "latency_p99_ms": quantile_ms(0.99)}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
