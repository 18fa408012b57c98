#!/usr/bin/env python3
"""rclpy peer of benches/message_path.rs: publishes raw images and times how long each takes to
come back as nav_msgs/Odometry with the same stamp. Prints one JSON line."""
import argparse
import json
import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image
from nav_msgs.msg import Odometry
from diagnostic_msgs.msg import DiagnosticArray


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args()
    rclpy.init()
    node = Node("openvo_latency_peer")
    pub = node.create_publisher(Image, "/camera/image_raw", qos_profile_sensor_data)
    sent, back = {}, {}
    diag = {}

    def on_odom(msg):
        t = time.perf_counter_ns()
        key = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        back.setdefault(key, t)

    def on_diag(msg):
        for s in msg.status:
            diag.update({kv.key: kv.value for kv in s.values})

    node.create_subscription(Odometry, "/openvo/odom", on_odom, 10)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    deadline = time.time() + 30
    while pub.get_subscription_count() == 0 and time.time() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    end = time.time() + 1.0
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.05)

    w, h = args.width, args.height
    rng = np.random.default_rng(0)
    payload = rng.integers(0, 255, size=w * h * 3, dtype=np.uint8).tobytes()
    img = Image(height=h, width=w, encoding="rgb8", step=w * 3, data=payload)
    period = 1.0 / args.rate
    for i in range(args.frames):
        key = 2000 * 1_000_000_000 + int(i * period * 1e9)
        img.header.stamp.sec, img.header.stamp.nanosec = divmod(key, 1_000_000_000)
        sent[key] = time.perf_counter_ns()
        pub.publish(img)
        t_next = time.time() + period
        while time.time() < t_next:
            rclpy.spin_once(node, timeout_sec=max(0.0, t_next - time.time()))
    end = time.time() + 2.5
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    lat = sorted((back[k] - sent[k]) / 1e6 for k in sent if k in back)
    out = {"sent": len(sent), "received": len(lat)}
    if lat:
        out.update({"rtt_p50_ms": lat[len(lat) // 2], "rtt_p99_ms": lat[min(len(lat) - 1, int(len(lat) * 0.99))]})
    out["node_latency_p50_ms"] = diag.get("latency_p50_ms")
    out["node_latency_p99_ms"] = diag.get("latency_p99_ms")
    print(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
