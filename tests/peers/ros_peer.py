#!/usr/bin/env python3
"""A real ROS 2 peer (rclpy, Jazzy wheels) for openvo's node integration tests.

Publishes synthetic images (rgb8) and CameraInfo at a fixed rate on the given topics, records
what the node publishes on its odometry and path topics, calls its reset service, reads and
sets a parameter through the standard parameter services, and prints one JSON report on stdout.
"""
import argparse
import json
import math
import struct
import sys
import time
import zlib

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, QoSDurabilityPolicy, QoSReliabilityPolicy, QoSHistoryPolicy, qos_profile_sensor_data

from sensor_msgs.msg import Image, CameraInfo, CompressedImage
from rosgraph_msgs.msg import Clock
from nav_msgs.msg import Odometry, Path
from std_srvs.srv import Trigger
from rcl_interfaces.srv import GetParameters, SetParameters
from rcl_interfaces.msg import Parameter, ParameterValue, ParameterType
from diagnostic_msgs.msg import DiagnosticArray


def png_gray(width, height, pixels):
    """A minimal 8-bit greyscale PNG (no extra Python packages needed)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    raw = b"".join(b"\x00" + bytes(pixels[y * width:(y + 1) * width]) for y in range(height))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def stamp_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--image-topic", default="/camera/image_raw")
    ap.add_argument("--info-topic", default="/camera/camera_info")
    ap.add_argument("--node", default="/openvo", help="fully qualified node name")
    ap.add_argument("--odom-topic", default=None)
    ap.add_argument("--path-topic", default=None)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--height", type=int, default=48)
    ap.add_argument("--start-sec", type=int, default=1000)
    ap.add_argument("--services", action="store_true", help="exercise reset and parameter services")
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--compressed", action="store_true", help="send PNG CompressedImage instead of raw")
    ap.add_argument("--clock", action="store_true", help="publish rosgraph_msgs/Clock at each frame's stamp")
    ap.add_argument("--faults", action="store_true",
                    help="bad CameraInfo (fx 0, NaN), duplicate and stale stamps, a 100000x100000 claim, a corrupt "
                         "JPEG, bad depth images, and stamps jumping forward by an hour")
    ap.add_argument("--depth-topic", default="/camera/depth")
    ap.add_argument("--burst", type=int, default=0,
                    help="first send this many images back to back (stamps 10 ms apart), then the regular frames")
    ap.add_argument("--count-only", action="store_true",
                    help="keep only counts of the odometry (long runs), and whether every number was finite")
    ap.add_argument("--malformed", action="store_true",
                    help="interleave malformed images (bad encoding, short data, zero size, small step)")
    args = ap.parse_args()
    odom_topic = args.odom_topic or args.node + "/odom"
    path_topic = args.path_topic or args.node + "/path"

    rclpy.init()
    node = Node("openvo_test_peer")
    report = {"sent_stamps": [], "odom": [], "path_len": [], "path_last_stamp": [], "path_frame": None,
              "diagnostics": [], "errors": []}

    if args.compressed:
        img_pub = node.create_publisher(CompressedImage, args.image_topic + "/compressed", qos_profile_sensor_data)
    else:
        img_pub = node.create_publisher(Image, args.image_topic, qos_profile_sensor_data)
    clock_pub = node.create_publisher(Clock, "/clock", 10)
    info_pub = node.create_publisher(CameraInfo, args.info_topic, 10)
    depth_pub = node.create_publisher(Image, args.depth_topic, qos_profile_sensor_data)
    jpeg_pub = node.create_publisher(CompressedImage, args.image_topic + "/compressed", qos_profile_sensor_data)
    faults = {}

    def fault(kind):
        faults[kind] = faults.get(kind, 0) + 1

    def on_odom(msg):
        if args.count_only:
            p, c = msg.pose.pose, list(msg.pose.covariance) + list(msg.twist.covariance)
            numbers = [p.position.x, p.position.y, p.position.z, p.orientation.w] + c
            report["odom_count"] = report.get("odom_count", 0) + 1
            report["odom_non_finite"] = report.get("odom_non_finite", 0) + (not all(math.isfinite(v) for v in numbers))
            return
        report["odom"].append({
            "stamp_ns": stamp_ns(msg.header.stamp), "frame_id": msg.header.frame_id,
            "child_frame_id": msg.child_frame_id,
            "position": [msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z],
            "orientation": [msg.pose.pose.orientation.x, msg.pose.pose.orientation.y,
                            msg.pose.pose.orientation.z, msg.pose.pose.orientation.w],
            "pose_cov": list(msg.pose.covariance), "twist_cov": list(msg.twist.covariance),
            "linear": [msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z],
        })

    def on_path(msg):
        report["path_len"].append(len(msg.poses))
        report["path_frame"] = msg.header.frame_id
        report["path_last_stamp"].append(stamp_ns(msg.poses[-1].header.stamp) if msg.poses else None)

    def on_diag(msg):
        report.setdefault("diag_stamps_ns", []).append(stamp_ns(msg.header.stamp))
        for s in msg.status:
            report["diagnostics"].append({"level": int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level),
                                          "name": s.name, "message": s.message,
                                          "values": {kv.key: kv.value for kv in s.values}})

    node.create_subscription(Odometry, odom_topic, on_odom, 10)
    latched = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL, history=QoSHistoryPolicy.KEEP_LAST)
    node.create_subscription(Path, path_topic, on_path, latched)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)

    # Wait until the node's image subscription is matched.
    deadline = time.time() + args.timeout
    while img_pub.get_subscription_count() == 0 and time.time() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    if img_pub.get_subscription_count() == 0:
        report["errors"].append("node never subscribed to " + args.image_topic)
    # Let the reverse direction (our subscriptions) match too.
    t_end = time.time() + 1.0
    while time.time() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)

    w, h = args.width, args.height

    def rgb_image(header, i):
        img = Image()
        img.header = header
        img.width, img.height, img.encoding, img.step = w, h, "rgb8", w * 3
        # Frames differ (a counter in the pattern).
        img.data = bytes(bytearray((x * 7 + i) % 256 for x in range(w * h * 3)))
        return img

    def header_at(stamp_total):
        header = Image().header
        header.stamp.sec, header.stamp.nanosec = divmod(stamp_total, 1_000_000_000)
        header.frame_id = "camera_optical_frame"
        return header

    if args.burst:
        # The burst ends 10 ms before the regular frames start (a 100 Hz camera, then 10 Hz).
        base = args.start_sec * 1_000_000_000 - args.burst * 10_000_000
        for i in range(args.burst):
            img_pub.publish(rgb_image(header_at(base + i * 10_000_000), i))
            report["sent_stamps"].append(base + i * 10_000_000)
        report["burst_sent"] = args.burst
        t_end = time.time() + 2.0
        while time.time() < t_end:
            rclpy.spin_once(node, timeout_sec=0.05)

    period = 1.0 / args.rate
    hour_ns = 0
    for i in range(args.frames):
        if args.faults and i == args.frames // 2:
            hour_ns = 3600 * 1_000_000_000
            fault("hour_jump")
        stamp_total = args.start_sec * 1_000_000_000 + int(round(i * period * 1e9)) + hour_ns
        info = CameraInfo()
        info.header.stamp.sec, info.header.stamp.nanosec = divmod(stamp_total, 1_000_000_000)
        info.header.frame_id = "camera_optical_frame"
        info.width, info.height = w, h
        info.k = [50.0, 0.0, (w - 1) / 2, 0.0, 50.0, (h - 1) / 2, 0.0, 0.0, 1.0]
        info.p = [50.0, 0.0, (w - 1) / 2, 0.0, 0.0, 50.0, (h - 1) / 2, 0.0, 0.0, 0.0, 1.0, 0.0]
        info.distortion_model = "plumb_bob"
        info.d = [0.0] * 5
        if args.faults and i in (3, 4):
            info.k[0] = 0.0 if i == 3 else float("nan")
            fault("camera_info_bad")
        info_pub.publish(info)
        if args.clock:
            clock_pub.publish(Clock(clock=info.header.stamp))
        if args.compressed:
            img = CompressedImage()
            img.header = info.header
            img.format = "png"
            img.data = png_gray(w, h, [(x * 7 + i) % 256 for x in range(w * h)])
        else:
            img = Image()
            img.header = info.header
            img.width, img.height, img.encoding, img.step = w, h, "rgb8", w * 3
            # Frames differ (a counter in the pattern).
            img.data = bytes(bytearray((x * 7 + i) % 256 for x in range(w * h * 3)))
        img_pub.publish(img)
        if args.count_only:
            report["sent"] = report.get("sent", 0) + 1
        else:
            report["sent_stamps"].append(stamp_total)
        if args.faults:
            if i == 5:
                img_pub.publish(img)  # the same stamp again
                fault("duplicate_stamp")
            elif i == 6:
                img_pub.publish(rgb_image(header_at(stamp_total - 300_000_000), i))  # 0.3 s back
                fault("stale_stamp")
            elif i == 7:
                huge = Image()
                huge.header = info.header
                huge.width, huge.height, huge.encoding, huge.step = 100000, 100000, "mono8", 100000
                huge.data = bytes(64)
                img_pub.publish(huge)
                fault("absurd_size")
            elif i == 8:
                bad = CompressedImage()
                bad.header = info.header
                bad.format = "jpeg"
                bad.data = b"\xff\xd8\xff\xe0\x00\x10JFIF\x00" + bytes(range(256)) * 4
                jpeg_pub.publish(bad)
                fault("corrupt_jpeg")
            elif i in (9, 10, 11):
                depth = Image()
                depth.header = info.header
                depth.width, depth.height, depth.encoding, depth.step = w, h, "32FC1", w * 4
                if i == 11:
                    depth.data = bytes(17)  # shorter than step x height
                    fault("depth_short")
                else:
                    # NaN, inf, 0 and negative values (masked) around valid depths.
                    values = [float("nan"), float("inf"), 0.0, -1.0, 5.0]
                    depth.data = struct.pack("<%df" % (w * h), *[values[x % 5] for x in range(w * h)])
                    fault("depth_invalid_values")
                depth_pub.publish(depth)
        if args.malformed and not args.compressed and i % 3 == 1:
            kind = (i // 3) % 4
            bad = Image()
            bad.header = info.header
            if kind == 0:
                bad.width, bad.height, bad.encoding, bad.step = w, h, "bayer_rggb8", w
                bad.data = bytes(w * h)
            elif kind == 1:
                bad.width, bad.height, bad.encoding, bad.step = w, h, "mono8", w
                bad.data = bytes(w * h // 2)
            elif kind == 2:
                bad.width, bad.height, bad.encoding, bad.step = 0, 0, "mono8", 0
            else:
                bad.width, bad.height, bad.encoding, bad.step = w, h, "rgb8", w
                bad.data = bytes(w * h * 3)
            img_pub.publish(bad)
            report.setdefault("malformed_sent", 0)
            report["malformed_sent"] += 1
        t_next = time.time() + period
        while time.time() < t_next:
            rclpy.spin_once(node, timeout_sec=max(0.0, t_next - time.time()))

    # Collect the tail.
    t_end = time.time() + 2.0
    while time.time() < t_end and len(report["odom"]) < args.frames:
        rclpy.spin_once(node, timeout_sec=0.05)
    t_end = time.time() + 1.5
    while time.time() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)

    report["faults_sent"] = faults
    if args.services:
        report["services"] = exercise_services(node, args.node, args.timeout)

    print(json.dumps(report))
    node.destroy_node()
    rclpy.shutdown()


def call(node, client, request, timeout):
    if not client.wait_for_service(timeout_sec=timeout):
        return None
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    return future.result()


def exercise_services(node, fqn, timeout):
    out = {}
    reset = node.create_client(Trigger, fqn + "/reset")
    r = call(node, reset, Trigger.Request(), timeout)
    out["reset"] = None if r is None else {"success": r.success, "message": r.message}

    get = node.create_client(GetParameters, fqn + "/get_parameters")
    r = call(node, get, GetParameters.Request(names=["camera.height", "odom_frame"]), timeout)
    out["get"] = None if r is None else [[v.type, v.double_value, v.string_value] for v in r.values]

    setp = node.create_client(SetParameters, fqn + "/set_parameters")
    ok = Parameter(name="max_gap_s", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.5))
    static = Parameter(name="odom_frame", value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="world"))
    bad = Parameter(name="max_gap_s", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0))
    r = call(node, setp, SetParameters.Request(parameters=[ok, static, bad]), timeout)
    out["set"] = None if r is None else [{"successful": x.successful, "reason": x.reason} for x in r.results]
    r = call(node, get, GetParameters.Request(names=["max_gap_s"]), timeout)
    out["after_set"] = None if r is None else [v.double_value for v in r.values]
    return out


if __name__ == "__main__":
    sys.exit(main())
