"""Cyclone DDS (PyPI cyclonedds) as a ROS 2 robot that nobody here wrote, against
`agent serve --ros2`: it plays a CARMEN laser log (front laser and odometry) as a robot's drivers
would publish it, LaserScan on scan and Odometry on odom under the ROS 2 type names, reliable
(REP 2003), stamped with the wall clock at the log's own rate; one scan is sent with more ranges
than its angles hold, as a broken driver might. It takes what the agent sends on cmd_vel.
Prints one JSON object with what it sent (the log time of each scan, for scoring against the
log's relations), what it got, and the agent's output. Run inside a
network namespace of its own.

The laser's geometry and mount come from the log's PARAM lines where it has them (the
simulator's logs do), else a CARMEN FLASER's 180°. With --side, other programs (stations) are
started and killed at given seconds into the log, as SIDE.json lists them
([{"name", "argv", "start_at", "kill_at" (or null)}]), and their output and the times they were
started and killed are reported; every cmd_vel is reported with the time it arrived.

usage: ros2_log_robot.py DOMAIN_ID LOG SECONDS [--side SIDE.json] [AGENT ARGS...]
(AGENT ARGS starts the agent; without it, the agent is already running)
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

# A CARMEN FLASER with no PARAM lines is the front laser's 180° (the SICK of the Radish logs);
# no return is 81.9 m.
FOV = math.pi
RANGE_MAX = 81.0


def read_log(path, seconds):
    """The laser's geometry (PARAM lines, else a FLASER's defaults), and (log time, "scan",
    ranges) and (log time, "odom", (x, y, theta, v, w)) in time order, for the first `seconds`
    of the log."""
    records = []
    laser = {"fov": FOV, "resolution": None, "range_max": RANGE_MAX}
    with open(path) as f:
        for line in f:
            words = line.split()
            if not words:
                continue
            if words[0] == "PARAM" and len(words) >= 3:
                key = {"laser_front_laser_fov": "fov",
                       "laser_front_laser_resolution": "resolution",
                       "robot_front_laser_max": "range_max"}.get(words[1])
                if key is not None:
                    value = float(words[2])
                    laser[key] = math.radians(value) if key != "range_max" else value
            elif words[0] == "FLASER":
                n = int(words[1])
                ranges = [float(r) for r in words[2:2 + n]]
                t = float(words[2 + n + 6])
                records.append((t, "scan", ranges))
            elif words[0] == "ODOM":
                x, y, theta, v, w = (float(v) for v in words[1:6])
                records.append((float(words[7]), "odom", (x, y, theta, v, w)))
    records.sort(key=lambda r: r[0])
    start = records[0][0]
    return laser, [r for r in records if r[0] - start <= seconds]


def stamp(now):
    sec = int(now)
    return Time(sec=sec, nanosec=int((now - sec) * 1e9))


def scan_message(laser, ranges, now):
    """A scan as a ROS 2 laser driver sends it; the beams spread as the agent's CARMEN reader
    spreads them (an odd count over the whole field of view, an even one half-open)."""
    n, fov = len(ranges), laser["fov"]
    increment = laser["resolution"] or (fov / (n - 1) if n % 2 == 1 and n > 1 else fov / n)
    # No return is +inf in ROS 2 (REP 117); the log writes the range limit.
    top = laser["range_max"]
    return LaserScan(
        header=Header(stamp=stamp(now), frame_id="base_laser"),
        angle_min=-fov / 2, angle_max=-fov / 2 + increment * (n - 1),
        angle_increment=increment, time_increment=0.0, scan_time=0.025,
        range_min=0.0, range_max=top,
        ranges=[r if r < top else math.inf for r in ranges], intensities=[])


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


class Side:
    """Programs started and killed at given seconds into the log (stations)."""

    def __init__(self, path):
        self.plan = json.load(open(path)) if path else []
        self.running = {}
        self.report = {p["name"]: {} for p in self.plan}

    def tick(self, into_log, wall):
        for p in self.plan:
            name, r = p["name"], self.report[p["name"]]
            if "started" not in r and into_log >= p["start_at"]:
                self.running[name] = subprocess.Popen(p["argv"], stdout=subprocess.PIPE,
                                                      stderr=subprocess.PIPE, text=True)
                r["started"] = wall
            kill_at = p.get("kill_at")
            if name in self.running and kill_at is not None and "killed" not in r \
                    and into_log >= kill_at:
                # A radio gone: no goodbye on the link.
                self.running[name].kill()
                r["killed"] = time.time()

    def finish(self):
        for name, process in self.running.items():
            out, err = process.communicate(timeout=60)
            self.report[name].update({"status": process.returncode, "stdout": out,
                                      "stderr": err})
        return self.report


def main():
    domain, log, seconds = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
    rest = sys.argv[4:]
    side_plan = None
    if rest[:1] == ["--side"]:
        side_plan, rest = rest[1], rest[2:]
    side = Side(side_plan)
    laser, records = read_log(log, seconds)
    agent = subprocess.Popen(rest, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True) if rest else None
    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(10))
    scans = DataWriter(dp, Topic(dp, "rt/scan", LaserScan), qos=reliable)
    odoms = DataWriter(dp, Topic(dp, "rt/odom", Odometry), qos=reliable)
    commands = DataReader(dp, Topic(dp, "rt/cmd_vel", Twist), qos=reliable)
    watch = Watch(dp)
    got = []  # (arrival wall time, linear x, angular z)

    def take_commands(n):
        now = time.time()
        got.extend((now, c.linear.x, c.angular.z) for c in valid(commands.take(n), Twist))

    # The agent's subscriptions, found by discovery, before the log starts.
    give_up = time.monotonic() + 30
    while not (scans.get_matched_subscriptions() and odoms.get_matched_subscriptions()):
        ended = agent is not None and agent.poll() is not None
        if time.monotonic() > give_up or ended:
            out, err = agent.communicate(timeout=30) if ended else ("", "")
            print(json.dumps({"error": "the agent never subscribed", "stdout": out,
                              "stderr": err}))
            return
        time.sleep(0.05)
    sent = {"scans": 0, "odom": 0, "bad_scans": 0}
    scan_times = []
    scan_stamps = []
    scan_sent_at = {}  # stamp -> wall time written
    odom_path, last = 0.0, None
    start_log, start_wall = records[0][0], time.time()
    bad_at = len(records) // 2
    for k, (t, kind, data) in enumerate(records):
        due = start_wall + (t - start_log)
        while time.time() < due:
            take_commands(20)
            watch.poll()
            side.tick(time.time() - start_wall, time.time())
            time.sleep(min(0.002, max(0.0, due - time.time())))
        now = time.time()
        if kind == "scan":
            if k >= bad_at and sent["bad_scans"] == 0:
                broken = scan_message(laser, data, now)
                broken.ranges = list(broken.ranges) + [1.0]
                scans.write(broken)
                sent["bad_scans"] += 1
            message = scan_message(laser, data, now)
            scans.write(message)
            scan_sent_at[message.header.stamp.sec + message.header.stamp.nanosec * 1e-9] = \
                time.time()
            sent["scans"] += 1
            scan_times.append(t)
            scan_stamps.append(message.header.stamp.sec + message.header.stamp.nanosec * 1e-9)
        else:
            odoms.write(odom_message(data, now))
            sent["odom"] += 1
            if last is not None:
                odom_path += math.hypot(data[0] - last[0], data[1] - last[1])
            last = data
    # The last poses and map round, then an RViz that joins late.
    settle = time.monotonic() + 2.5
    while time.monotonic() < settle:
        take_commands(20)
        watch.poll()
        time.sleep(0.01)
    late, late_wait = watch.late_map()
    sides = side.finish()
    out, err = agent.communicate(timeout=120) if agent is not None else ("", "")
    take_commands(100)
    watch.poll()
    seen = watch.summary(scan_sent_at)
    print(json.dumps({
        "sent": sent,
        "seconds": records[-1][0] - start_log,
        "log_started": start_wall,
        "odom_path": odom_path,
        "scan_log_times": scan_times,
        "scan_stamps": scan_stamps,
        "cmd_vel": len(got),
        "cmd_vel_moving": sum(1 for _, v, w in got if v != 0.0 or w != 0.0),
        "cmd_vel_log": got,
        "side": sides,
        "outputs": seen,
        "late_map": map_summary(late) if late is not None else None,
        "late_map_wait_s": late_wait,
        "agent_status": agent.returncode if agent is not None else None,
        "stdout": out,
        "stderr": err,
    }))


if __name__ == "__main__":
    main()
