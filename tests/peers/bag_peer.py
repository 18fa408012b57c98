#!/usr/bin/env python3
"""Python bag peers for tests/bags.rs: the `mcap` + `mcap-ros2-support` readers and the
`rosbags` reader/writer (pure Python, no ROS install).

  bag_peer.py read-mcap BAG      decode every message with mcap-ros2-support; print a JSON summary
  bag_peer.py read-rosbags BAG   decode every message with rosbags; print a JSON summary
  bag_peer.py write-rosbags DIR  write a rosbag2 (MCAP storage) with mono8 images + CameraInfo
"""
import json
import sys


def summary_add(summary, topic, type_name, msg):
    entry = summary.setdefault(topic, {"type": type_name, "count": 0})
    entry["count"] += 1
    if type_name.endswith("Image") and hasattr(msg, "encoding"):
        entry["first_image"] = {"width": msg.width, "height": msg.height, "encoding": msg.encoding,
                                "len": len(msg.data), "stamp": [msg.header.stamp.sec, msg.header.stamp.nanosec]}
    if type_name.endswith("Odometry"):
        p = msg.pose.pose.position
        entry["last_position"] = [p.x, p.y, p.z]
        entry["child_frame_id"] = msg.child_frame_id
    if type_name.endswith("Path"):
        entry["poses"] = len(msg.poses)


def read_mcap(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    summary = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        for schema, channel, message, ros_msg in reader.iter_decoded_messages():
            summary_add(summary, channel.topic, schema.name, ros_msg)
    print(json.dumps({"profile": header.profile, "topics": summary}))


def read_rosbags(path):
    from pathlib import Path
    from rosbags.highlevel import AnyReader
    summary = {}
    p = Path(path)
    with AnyReader([p]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            summary_add(summary, conn.topic, conn.msgtype, msg)
    print(json.dumps({"topics": summary}))


def write_rosbags(out):
    from pathlib import Path
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    Image = ts.types["sensor_msgs/msg/Image"]
    CameraInfo = ts.types["sensor_msgs/msg/CameraInfo"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    RegionOfInterest = ts.types["sensor_msgs/msg/RegionOfInterest"]
    import numpy as np
    w, h = 64, 48
    with Writer(Path(out), version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        img_conn = writer.add_connection("/cam/image_raw", Image.__msgtype__, typestore=ts)
        info_conn = writer.add_connection("/cam/camera_info", CameraInfo.__msgtype__, typestore=ts)
        for i in range(10):
            t = 1_000_000_000 * 50 + i * 100_000_000
            header = Header(stamp=Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000), frame_id="cam")
            data = np.array([(x * 5 + i) % 256 for x in range(w * h)], dtype=np.uint8)
            img = Image(header=header, height=h, width=w, encoding="mono8", is_bigendian=0, step=w, data=data)
            info = CameraInfo(header=header, height=h, width=w, distortion_model="plumb_bob", d=np.zeros(5),
                              k=np.array([40.0, 0, 31.5, 0, 40.0, 23.5, 0, 0, 1]), r=np.eye(3).flatten(),
                              p=np.array([40.0, 0, 31.5, 0, 0, 40.0, 23.5, 0, 0, 0, 1, 0]), binning_x=0, binning_y=0,
                              roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
            writer.write(info_conn, t, ts.serialize_cdr(info, CameraInfo.__msgtype__))
            writer.write(img_conn, t, ts.serialize_cdr(img, Image.__msgtype__))
    print(json.dumps({"written": 10}))


if __name__ == "__main__":
    cmd, arg = sys.argv[1], sys.argv[2]
    {"read-mcap": read_mcap, "read-rosbags": read_rosbags, "write-rosbags": write_rosbags}[cmd](arg)
