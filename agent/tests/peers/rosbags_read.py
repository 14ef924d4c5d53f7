"""Reads a ROS 2 bag with rosbags (PyPI) and prints what it holds as JSON: per topic its message
count, each /scan's stamp, time_increment and beam count, and the /tf_static frames."""
import json
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

out = {"topics": {}, "scans": [], "tf_static": []}
with AnyReader([Path(sys.argv[1])], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
    for connection, _, raw in reader.messages():
        out["topics"][connection.topic] = out["topics"].get(connection.topic, 0) + 1
        message = reader.deserialize(raw, connection.msgtype)
        if connection.topic == "/scan":
            stamp = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
            out["scans"].append([stamp, message.time_increment, len(message.ranges)])
        elif connection.topic == "/tf_static":
            for t in message.transforms:
                out["tf_static"].append([t.header.frame_id, t.child_frame_id, t.transform.translation.x])
print(json.dumps(out))
