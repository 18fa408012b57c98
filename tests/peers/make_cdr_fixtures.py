#!/usr/bin/env python3
"""Writes tests/fixtures/cdr/*.cdr: messages serialized by real ROS 2 (rclpy's serialize_message
on the Jazzy wheels, i.e. Fast CDR through rosidl typesupport). tests/cdr_fixtures.rs builds the
same values in Rust and checks both directions byte for byte.

Run: $OPENVO_ROS_PYTHON tests/peers/make_cdr_fixtures.py
     $OPENVO_ROS_PYTHON tests/peers/make_cdr_fixtures.py --check DIR   (decode DIR/*.cdr written
     by openvo with rclpy and compare with the same values; exit 1 on any difference)
     $OPENVO_ROS_PYTHON tests/peers/make_cdr_fixtures.py --padding   (writes padding.json: for
     each fixture, the byte offsets ROS 2's own decoder ignores — the alignment padding —
     found by changing each byte in turn and decoding)
"""
import json
import os
import sys

from rclpy.serialization import deserialize_message

from rclpy.serialization import serialize_message
from builtin_interfaces.msg import Time
from std_msgs.msg import Header
from sensor_msgs.msg import Image, CompressedImage, CameraInfo, RegionOfInterest
from geometry_msgs.msg import (Point, Quaternion, Pose, PoseWithCovariance, Twist, TwistWithCovariance,
                               Vector3, Transform, TransformStamped, PoseStamped)
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_srvs.srv import Trigger

OUT = os.path.join(os.path.dirname(__file__), "..", "fixtures", "cdr")


def header():
    return Header(stamp=Time(sec=1700000000, nanosec=123456789), frame_id="camera_optical_frame")


def pose():
    return Pose(position=Point(x=1.5, y=-2.25, z=0.125), orientation=Quaternion(x=0.1, y=0.2, z=0.3, w=0.9))


def cov(offset):
    return [offset + i * 0.5 for i in range(36)]


def expected_messages():
    twist = Twist(linear=Vector3(x=3.0, y=0.5, z=-0.25), angular=Vector3(x=0.01, y=-0.02, z=0.3))
    ts = TransformStamped(header=Header(stamp=Time(sec=5, nanosec=6), frame_id="odom"), child_frame_id="base_link",
                          transform=Transform(translation=Vector3(x=1.0, y=2.0, z=3.0),
                                              rotation=Quaternion(x=0.0, y=0.0, z=0.6, w=0.8)))
    messages = {
        "Time": Time(sec=-3, nanosec=999999999),
        "Header": header(),
        "Image": Image(header=header(), height=2, width=3, encoding="rgb8", is_bigendian=0, step=9,
                       data=bytes(range(18))),
        "CompressedImage": CompressedImage(header=header(), format="jpeg", data=bytes([0xff, 0xd8, 0xff, 0xe0, 7])),
        "CameraInfo": CameraInfo(header=header(), height=480, width=640, distortion_model="plumb_bob",
                                 d=[-0.1, 0.01, 0.001, -0.002, 0.0],
                                 k=[500.0, 0.0, 319.5, 0.0, 501.0, 239.5, 0.0, 0.0, 1.0],
                                 r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                                 p=[500.0, 0.0, 319.5, 0.0, 0.0, 501.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0],
                                 binning_x=1, binning_y=2,
                                 roi=RegionOfInterest(x_offset=1, y_offset=2, height=3, width=4, do_rectify=True)),
        "PoseWithCovariance": PoseWithCovariance(pose=pose(), covariance=cov(0.0)),
        "TwistWithCovariance": TwistWithCovariance(twist=twist, covariance=cov(100.0)),
        "TransformStamped": ts,
        "PoseStamped": PoseStamped(header=header(), pose=pose()),
        "Odometry": Odometry(header=Header(stamp=Time(sec=10, nanosec=20), frame_id="odom"), child_frame_id="base_link",
                             pose=PoseWithCovariance(pose=pose(), covariance=cov(0.0)),
                             twist=TwistWithCovariance(twist=twist, covariance=cov(100.0))),
        "Path": Path(header=Header(stamp=Time(sec=10, nanosec=20), frame_id="odom"),
                     poses=[PoseStamped(header=header(), pose=pose()), PoseStamped(header=Header(frame_id="x"), pose=Pose())]),
        "Clock": Clock(clock=Time(sec=42, nanosec=7)),
        "DiagnosticArray": DiagnosticArray(header=header(), status=[
            DiagnosticStatus(level=b"\x01", name="openvo", message="degraded", hardware_id="/openvo",
                             values=[KeyValue(key="frames_in", value="12"), KeyValue(key="gaps", value="1")])]),
        "TriggerRequest": Trigger.Request(),
        "TriggerResponse": Trigger.Response(success=True, message="reset"),
    }
    return messages


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "--check":
        bad = 0
        for name, msg in expected_messages().items():
            with open(os.path.join(sys.argv[2], name + ".cdr"), "rb") as f:
                got = deserialize_message(f.read(), type(msg))
            if got != msg:
                print(f"{name}: rclpy decoded {got!r}, expected {msg!r}")
                bad += 1
        print(f"checked {len(expected_messages())} messages, {bad} differ")
        return 1 if bad else 0
    if len(sys.argv) == 2 and sys.argv[1] == "--padding":
        padding = {}
        for name, msg in expected_messages().items():
            with open(os.path.join(OUT, name + ".cdr"), "rb") as f:
                data = f.read()
            ignored = []
            # The first 4 bytes are the encapsulation header (its options bytes are not read).
            # A byte is ignored when no other value of it changes the decoding (a bool's byte
            # keeps its value under most changes, but not when zeroed).
            for i in range(4, len(data)):
                same = True
                for value in (0x00, 0x01, 0x5A, 0xFF):
                    if value == data[i]:
                        continue
                    changed = bytearray(data)
                    changed[i] = value
                    try:
                        same = deserialize_message(bytes(changed), type(msg)) == msg
                    except Exception:
                        same = False
                    if not same:
                        break
                if same:
                    ignored.append(i)
            padding[name] = ignored
        with open(os.path.join(OUT, "padding.json"), "w") as f:
            json.dump(padding, f, indent=0, sort_keys=True)
            f.write("\n")
        print(f"wrote the padding of {len(padding)} fixtures to {os.path.normpath(OUT)}/padding.json")
        return 0
    os.makedirs(OUT, exist_ok=True)
    messages = expected_messages()
    # tf2_msgs has no wheel; TFMessage is a sequence of TransformStamped, checked in Rust from
    # the TransformStamped fixture.
    for name, msg in messages.items():
        with open(os.path.join(OUT, name + ".cdr"), "wb") as f:
            f.write(serialize_message(msg))
    print(f"wrote {len(messages)} fixtures to {os.path.normpath(OUT)}")


if __name__ == "__main__":
    sys.exit(main())
