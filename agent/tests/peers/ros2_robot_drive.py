"""Cyclone DDS (PyPI cyclonedds, the DDS beneath ROS 2's rmw_cyclonedds_cpp) as a ROS 2 node
that nobody here wrote, against `agent sim-robot --ros2`: it reads the robot's scan and odom,
drives it forward and round by cmd_vel, then goes silent and watches the base's watchdog stop
it. It takes scan best effort (as RViz may) and odom reliable (as Nav2 does).
Prints one JSON object with what it saw. Run inside a network namespace of its own.

usage: ros2_robot_drive.py DOMAIN_ID AGENT [ARGS...]   (AGENT ARGS starts the robot)
"""
import json
import math
import subprocess
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from ros2_msgs import LaserScan, Odometry, Twist, Vector3


def main():
    domain = int(sys.argv[1])
    robot = subprocess.Popen(sys.argv[2:], stdout=sys.stderr, stderr=sys.stderr)
    dp = DomainParticipant(domain)
    sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(50))
    scans = DataReader(dp, Topic(dp, "rt/scan", LaserScan), qos=sensor)
    odoms = DataReader(dp, Topic(dp, "rt/odom", Odometry),
                       qos=Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(50)))
    cmd = DataWriter(dp, Topic(dp, "rt/cmd_vel", Twist),
                     qos=Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(10)))
    seen = {"scans": [], "odom": [], "wall": []}

    def gather(seconds, command=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for s in scans.take(50):
                seen["scans"].append((time.monotonic(), s))
                seen["wall"].append((time.time(), s))
            for o in odoms.take(50):
                seen["odom"].append((time.monotonic(), o))
            if command is not None:
                cmd.write(command)
            time.sleep(0.05)

    # Until the first scan (discovery), at most 10 s.
    end = time.monotonic() + 10
    while not seen["scans"] and time.monotonic() < end:
        gather(0.1)
    first = time.monotonic()
    gather(2.0)
    standing = seen["odom"][-1][1] if seen["odom"] else None
    gather(3.0, Twist(Vector3(0.2, 0.0, 0.0), Vector3(0.0, 0.0, 0.0)))
    driven = seen["odom"][-1][1] if seen["odom"] else None
    gather(2.0, Twist(Vector3(0.0, 0.0, 0.0), Vector3(0.0, 0.0, 0.5)))
    turned = seen["odom"][-1][1] if seen["odom"] else None
    silent_from = time.monotonic()
    gather(2.0)
    robot.terminate()
    robot.wait(timeout=10)

    def position(o):
        return None if o is None else [o.pose.pose.position.x, o.pose.pose.position.y]

    after = [o for t, o in seen["odom"] if t > silent_from + 1.0]

    def yaw(o):
        q = o.pose.pose.orientation
        return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))

    # How far each scan's stamp is from the wall clock when it arrived (same machine).
    lags = [arrived_wall - (s.header.stamp.sec + s.header.stamp.nanosec * 1e-9)
            for arrived_wall, s in seen["wall"]]
    last = seen["scans"][-1][1] if seen["scans"] else None
    print(json.dumps({
        "scans": len(seen["scans"]),
        "scan_seconds": seen["scans"][-1][0] - first if seen["scans"] else 0.0,
        "beams": len(last.ranges) if last else 0,
        "angle_min": last.angle_min if last else None,
        "angle_max": last.angle_max if last else None,
        "angle_increment": last.angle_increment if last else None,
        "frame": last.header.frame_id if last else None,
        "finite_ranges": sum(1 for r in last.ranges if r == r and r != float("inf")) if last else 0,
        "odom": len(seen["odom"]),
        "odom_frames": [standing.header.frame_id, standing.child_frame_id] if standing else None,
        "standing": position(standing),
        "driven": position(driven),
        "speed_while_driven": driven.twist.twist.linear.x if driven else None,
        "speed_after_silence": [o.twist.twist.linear.x for o in after],
        "yaw_turned": yaw(turned) - yaw(driven) if turned and driven else None,
        "turn_rate_while_turned": turned.twist.twist.angular.z if turned else None,
        "stamp_lag_s": [min(lags), max(lags)] if lags else None,
    }))


main()
