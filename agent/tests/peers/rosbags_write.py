"""Writes a laser run as a ROS 2 bag folder with `rosbags` (Ternaris, from PyPI), a rosbag2
writer nobody here wrote: its own sqlite3 and MCAP storage, metadata.yaml, CDR serialiser and
Humble message definitions.

Usage: rosbags_write.py RUN.jsonl OUT_DIR sqlite3|mcap none|file|message [IMAGE_EVERY]

RUN.jsonl: a first line {"mount": [x, y, z, yaw]} (the laser in base_link), then one line per
scan: {"t": s, "angle_min", "angle_increment", "range_min", "range_max", "ranges": [m or null
for no return], "odom": [x, y, theta]}. Every IMAGE_EVERY-th scan (20 unless given) also gets a
300 kB camera image, as a real robot's bag has, that a reader of the laser must pass over.
"""

import json
import math
import sys

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore

source, out, storage, compression = sys.argv[1:5]
image_every = int(sys.argv[5]) if len(sys.argv) > 5 else 20
store = get_typestore(Stores.ROS2_HUMBLE)
T = store.types
LaserScan = T["sensor_msgs/msg/LaserScan"]
Image = T["sensor_msgs/msg/Image"]
Odometry = T["nav_msgs/msg/Odometry"]
TFMessage = T["tf2_msgs/msg/TFMessage"]
Header = T["std_msgs/msg/Header"]
Time = T["builtin_interfaces/msg/Time"]


def stamp(t):
    ns = round(t * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(t, frame):
    return Header(stamp=stamp(t), frame_id=frame)


def yaw_quaternion(yaw):
    return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
writer = Writer(out, version=8, storage_plugin=plugin)
if compression != "none":
    # Set before the bag is opened, as rosbags asks.
    mode = CompressionMode.FILE if compression == "file" else CompressionMode.MESSAGE
    writer.set_compression(mode, CompressionFormat.ZSTD)
with writer:
    scan_topic = writer.add_connection("/scan", LaserScan.__msgtype__, typestore=store)
    odom_topic = writer.add_connection("/odom", Odometry.__msgtype__, typestore=store)
    tf_topic = writer.add_connection("/tf_static", TFMessage.__msgtype__, typestore=store)
    camera_topic = writer.add_connection("/camera/image_raw", Image.__msgtype__, typestore=store)
    scans = 0
    with open(source) as lines:
        mount = json.loads(next(lines))["mount"]
        for line in lines:
            s = json.loads(line)
            t = s["t"]
            ns = round(t * 1e9)
            if scans == 0:
                transform = T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=mount[0], y=mount[1], z=mount[2]),
                    rotation=yaw_quaternion(mount[3]),
                )
                tf = TFMessage(
                    transforms=[
                        T["geometry_msgs/msg/TransformStamped"](
                            header=header(t, "base_link"), child_frame_id="laser", transform=transform
                        )
                    ]
                )
                writer.write(tf_topic, ns, store.serialize_cdr(tf, TFMessage.__msgtype__))
            ranges = np.array([math.inf if r is None else r for r in s["ranges"]], dtype=np.float32)
            scan = LaserScan(
                header=header(t, "laser"),
                angle_min=s["angle_min"],
                angle_max=s["angle_min"] + s["angle_increment"] * (len(ranges) - 1),
                angle_increment=s["angle_increment"],
                time_increment=0.0,
                scan_time=0.025,
                range_min=s["range_min"],
                range_max=s["range_max"],
                ranges=ranges,
                intensities=np.array([], dtype=np.float32),
            )
            writer.write(scan_topic, ns, store.serialize_cdr(scan, LaserScan.__msgtype__))
            x, y, theta = s["odom"]
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=yaw_quaternion(theta)
            )
            vector = T["geometry_msgs/msg/Vector3"]
            twist = T["geometry_msgs/msg/Twist"](linear=vector(x=0.0, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=0.0))
            odometry = Odometry(
                header=header(t, "odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
            )
            writer.write(odom_topic, ns, store.serialize_cdr(odometry, Odometry.__msgtype__))
            if scans % image_every == 0:
                image = Image(
                    header=header(t, "camera"),
                    height=240,
                    width=416,
                    encoding="rgb8",
                    is_bigendian=0,
                    step=416 * 3,
                    data=np.full(240 * 416 * 3, scans % 256, dtype=np.uint8),
                )
                writer.write(camera_topic, ns + 1, store.serialize_cdr(image, Image.__msgtype__))
            scans += 1
print(json.dumps({"scans": scans}))
