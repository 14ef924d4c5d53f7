"""What the team's ROS 2 tools see of `agent serve --ros2`, read by Cyclone DDS (PyPI cyclonedds):
its map (nav_msgs/OccupancyGrid, reliable and transient local, as RViz and Nav2 ask for it), its
transforms (tf2_msgs/TFMessage on /tf), its pose (geometry_msgs/PoseStamped) and its landmarks
(visualization_msgs/MarkerArray). Used by the robots the peers play; `late_map` joins after the
fact, as an RViz started late would, and must be handed the map at once."""
import bisect
import math
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from ros2_msgs import MarkerArray, OccupancyGrid, PoseStamped, TFMessage

# A map as RViz's and Nav2's map subscribers take it.
MAP_QOS = Qos(Policy.Reliability.Reliable(0), Policy.Durability.TransientLocal,
              Policy.History.KeepLast(1))
RELIABLE = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(100))


def valid(samples, kind):
    """The samples that are messages (a writer that went away is told as an invalid sample)."""
    return [s for s in samples if isinstance(s, kind)]


def seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def yaw(q):
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def map_summary(m):
    """A map as JSON: its geometry and cells."""
    cells = list(m.data)
    return {
        "frame": m.header.frame_id,
        "stamp": seconds(m.header.stamp),
        "width": m.info.width,
        "height": m.info.height,
        "resolution": m.info.resolution,
        "origin": [m.info.origin.position.x, m.info.origin.position.y,
                   yaw(m.info.origin.orientation)],
        "occupied": sum(1 for c in cells if c == 100),
        "free": sum(1 for c in cells if c == 0),
        "unknown": sum(1 for c in cells if c == -1),
        "other": sum(1 for c in cells if c not in (100, 0, -1)),
        "cells": cells,
    }


class Watch:
    """Reads the agent's outputs as they come."""

    def __init__(self, dp, namespace=""):
        self.dp = dp
        self.ns = namespace
        self.map_topic = Topic(dp, f"rt{namespace}/map", OccupancyGrid)
        self.maps = DataReader(dp, self.map_topic, qos=MAP_QOS)
        self.poses = DataReader(dp, Topic(dp, f"rt{namespace}/pose", PoseStamped), qos=RELIABLE)
        self.tf = DataReader(dp, Topic(dp, "rt/tf", TFMessage), qos=RELIABLE)
        self.landmarks = DataReader(dp, Topic(dp, f"rt{namespace}/landmarks", MarkerArray),
                                    qos=MAP_QOS)
        self.map_count = 0
        self.last_map = None
        # (stamp, when the agent published it (wall clock), x, y, yaw)
        self.pose_arrivals = []
        self.transforms = {}  # (parent, child) -> count
        self.last_transform = {}
        self.marker_arrays = 0
        self.last_markers = None

    def poll(self):
        now = time.time()
        for m in valid(self.maps.take(10), OccupancyGrid):
            self.map_count += 1
            self.last_map = m
        for p in valid(self.poses.take(100), PoseStamped):
            # When the agent published it (its writer's stamp), else when it came.
            info = getattr(p, "sample_info", None)
            source = info.source_timestamp * 1e-9 if info and info.source_timestamp > 0 else now
            self.pose_arrivals.append((seconds(p.header.stamp), source, p.pose.position.x,
                                       p.pose.position.y, yaw(p.pose.orientation)))
        for batch in valid(self.tf.take(100), TFMessage):
            for t in batch.transforms:
                key = (t.header.frame_id, t.child_frame_id)
                self.transforms[key] = self.transforms.get(key, 0) + 1
                self.last_transform[key] = t
        for a in valid(self.landmarks.take(10), MarkerArray):
            self.marker_arrays += 1
            self.last_markers = a

    def late_map(self, wait=5.0):
        """A reader that joins now: the map it is handed, and how long that took (s)."""
        late = DataReader(self.dp, self.map_topic, qos=MAP_QOS)
        began = time.monotonic()
        while time.monotonic() - began < wait:
            got = valid(late.take(1), OccupancyGrid)
            if got:
                return got[0], time.monotonic() - began
            time.sleep(0.01)
        return None, wait

    def latencies(self, sent):
        """(scan stamp, seconds) from each scan being written (`sent`: stamp -> wall time) to
        the agent publishing its pose, for the poses matched to a scan by stamp."""
        stamps = sorted(sent)
        out = []
        for stamp, arrived, *_ in self.pose_arrivals:
            # The stamp comes back through two float conversions: the nearest within 1 ms.
            i = bisect.bisect_left(stamps, stamp)
            near = [k for k in (i - 1, i) if 0 <= k < len(stamps)]
            if not near:
                continue
            k = min(near, key=lambda k: abs(stamps[k] - stamp))
            if abs(stamps[k] - stamp) < 1e-3:
                out.append((stamp, arrived - sent[stamps[k]]))
        return out

    def summary(self, sent):
        matched = self.latencies(sent)
        lat = sorted(d for _, d in matched)
        first = min(sent) if sent else 0.0
        worst = sorted(matched, key=lambda m: -m[1])[:10]

        def pct(p):
            return lat[min(len(lat) - 1, int(p * len(lat)))] if lat else None
        markers = []
        if self.last_markers is not None:
            for m in self.last_markers.markers:
                markers.append({"ns": m.ns, "id": m.id, "type": m.type, "action": m.action,
                                "frame": m.header.frame_id,
                                "position": [m.pose.position.x, m.pose.position.y,
                                             m.pose.position.z],
                                "text": m.text})
        transforms = {}
        for (parent, child), n in self.transforms.items():
            t = self.last_transform[(parent, child)].transform
            transforms[f"{parent}>{child}"] = {
                "count": n,
                "last": [t.translation.x, t.translation.y, yaw(t.rotation)],
            }
        return {
            "maps": self.map_count,
            "map": map_summary(self.last_map) if self.last_map is not None else None,
            "poses": len(self.pose_arrivals),
            "poses_matched": len(lat),
            "latency_p50_s": pct(0.5),
            "latency_p99_s": pct(0.99),
            "latency_worst": [[round(t - first, 3), round(d, 4)] for t, d in worst],
            "last_pose": list(self.pose_arrivals[-1][2:]) if self.pose_arrivals else None,
            "transforms": transforms,
            "marker_arrays": self.marker_arrays,
            "markers": markers,
        }
