"""Cyclone DDS (PyPI cyclonedds) as a ROS 2 robot that nobody here wrote, against
`agent serve --ros2`: it plays a CARMEN laser log (front laser and odometry) as a robot's drivers
would publish it, LaserScan on scan and Odometry on odom under the ROS 2 type names, reliable
(REP 2003), stamped with the wall clock at the log's own rate; one scan is sent with more ranges
than its angles hold, as a broken driver might. It takes what the agent sends on cmd_vel.
Prints one JSON object with what it sent (the log time of each scan, for scoring against the
log's relations), what it got, and the agent's output. Run inside a
network namespace of its own.

usage: ros2_log_robot.py DOMAIN_ID LOG SECONDS AGENT [ARGS...]   (AGENT ARGS starts the agent)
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

from ros2_msgs import (Header, LaserScan, Odometry, Point, Pose, PoseWithCovariance, Quaternion,
                       Time, Twist, TwistWithCovariance, Vector3)
from ros2_watch import Watch, map_summary, valid

# A CARMEN FLASER is the front laser's 180° (the SICK of the Radish logs); no return is 81.9 m.
FOV = math.pi
RANGE_MAX = 81.0


def read_log(path, seconds):
    """(log time, "scan", ranges) and (log time, "odom", (x, y, theta, v, w)), in time order,
    for the first `seconds` of the log."""
    records = []
    with open(path) as f:
        for line in f:
            words = line.split()
            if not words:
                continue
            if words[0] == "FLASER":
                n = int(words[1])
                ranges = [float(r) for r in words[2:2 + n]]
                t = float(words[2 + n + 6])
                records.append((t, "scan", ranges))
            elif words[0] == "ODOM":
                x, y, theta, v, w = (float(v) for v in words[1:6])
                records.append((float(words[7]), "odom", (x, y, theta, v, w)))
    records.sort(key=lambda r: r[0])
    start = records[0][0]
    return [r for r in records if r[0] - start <= seconds]


def stamp(now):
    sec = int(now)
    return Time(sec=sec, nanosec=int((now - sec) * 1e9))


def scan_message(ranges, now):
    n = len(ranges)
    increment = FOV / n
    return LaserScan(
        header=Header(stamp=stamp(now), frame_id="base_laser"),
        angle_min=-FOV / 2, angle_max=-FOV / 2 + increment * (n - 1),
        angle_increment=increment, time_increment=0.0, scan_time=0.2,
        range_min=0.0, range_max=RANGE_MAX, ranges=ranges, intensities=[])


def odom_message(o, now):
    x, y, theta, v, w = o
    zero = [0.0] * 36
    return Odometry(
        header=Header(stamp=stamp(now), frame_id="odom"), child_frame_id="base_link",
        pose=PoseWithCovariance(
            pose=Pose(position=Point(x=x, y=y, z=0.0),
                      orientation=Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2),
                                             w=math.cos(theta / 2))),
            covariance=zero),
        twist=TwistWithCovariance(
            twist=Twist(linear=Vector3(x=v, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=w)),
            covariance=zero))


def main():
    domain, log, seconds = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
    records = read_log(log, seconds)
    agent = subprocess.Popen(sys.argv[4:], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(10))
    scans = DataWriter(dp, Topic(dp, "rt/scan", LaserScan), qos=reliable)
    odoms = DataWriter(dp, Topic(dp, "rt/odom", Odometry), qos=reliable)
    commands = DataReader(dp, Topic(dp, "rt/cmd_vel", Twist), qos=reliable)
    watch = Watch(dp)
    got = []
    # The agent's subscriptions, found by discovery, before the log starts.
    give_up = time.monotonic() + 30
    while not (scans.get_matched_subscriptions() and odoms.get_matched_subscriptions()):
        if time.monotonic() > give_up or agent.poll() is not None:
            out, err = agent.communicate(timeout=30) if agent.poll() is not None else ("", "")
            print(json.dumps({"error": "the agent never subscribed", "stdout": out,
                              "stderr": err}))
            return
        time.sleep(0.05)
    sent = {"scans": 0, "odom": 0, "bad_scans": 0}
    scan_times = []
    scan_sent_at = {}  # stamp -> wall time written
    odom_path, last = 0.0, None
    start_log, start_wall = records[0][0], time.time()
    bad_at = len(records) // 2
    for k, (t, kind, data) in enumerate(records):
        due = start_wall + (t - start_log)
        while time.time() < due:
            got.extend(valid(commands.take(20), Twist))
            watch.poll()
            time.sleep(min(0.005, max(0.0, due - time.time())))
        now = time.time()
        if kind == "scan":
            if k >= bad_at and sent["bad_scans"] == 0:
                broken = scan_message(data, now)
                broken.ranges = data + [1.0]
                scans.write(broken)
                sent["bad_scans"] += 1
            message = scan_message(data, now)
            scans.write(message)
            scan_sent_at[message.header.stamp.sec + message.header.stamp.nanosec * 1e-9] = \
                time.time()
            sent["scans"] += 1
            scan_times.append(t)
        else:
            odoms.write(odom_message(data, now))
            sent["odom"] += 1
            if last is not None:
                odom_path += math.hypot(data[0] - last[0], data[1] - last[1])
            last = data
    # The last poses and map round, then an RViz that joins late.
    settle = time.monotonic() + 2.5
    while time.monotonic() < settle:
        watch.poll()
        time.sleep(0.01)
    late, late_wait = watch.late_map()
    out, err = agent.communicate(timeout=120)
    got.extend(valid(commands.take(100), Twist))
    watch.poll()
    seen = watch.summary(scan_sent_at)
    print(json.dumps({
        "sent": sent,
        "seconds": records[-1][0] - start_log,
        "odom_path": odom_path,
        "scan_log_times": scan_times,
        "cmd_vel": len(got),
        "cmd_vel_moving": sum(1 for c in got if c.linear.x != 0.0 or c.angular.z != 0.0),
        "outputs": seen,
        "late_map": map_summary(late) if late is not None else None,
        "late_map_wait_s": late_wait,
        "agent_status": agent.returncode,
        "stdout": out,
        "stderr": err,
    }))


if __name__ == "__main__":
    main()
