"""Cyclone DDS (PyPI cyclonedds) as a ROS 2 robot's IMU, RGB-D camera and arm, as their drivers
publish them (a RealSense's topic names): colour rgb8 and registered depth 16UC1 of one stamp
with their CameraInfo at 30 Hz, the arm's JointState at 50 Hz, an Imu at 100 Hz, a LaserScan at
10 Hz, and the laser's mount on /tf_static. For two seconds in the middle every colour image is short of its size (a broken driver),
and a node publishes std_msgs/String under joint_states (a topic of the wrong type). It reads
back what the agent sends: keyframe clouds (sensor_msgs/PointCloud2, transient local) and the
arm's trajectory commands. Prints one JSON object. Run inside a network namespace of its own.

usage: ros2_camera_robot.py DOMAIN_ID SECONDS
"""
import json
import math
import struct
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from ros2_msgs import (CameraInfo, Header, Image, Imu, JointState, JointTrajectory, LaserScan,
                       PointCloud2, Quaternion, RegionOfInterest, String, TFMessage, Time,
                       Transform, TransformStamped, Vector3)

WIDTH, HEIGHT = 64, 48
FX = FY = 50.0
CX, CY = 31.5, 23.5
DEPTH_MM = 2000
JOINTS = [0.1, 0.2, 0.3, 0.4]
ROLL, PITCH, YAW_RATE = 0.1, -0.05, 0.2
BAD_FROM, BAD_UNTIL = 4.0, 6.0
# Where the robot's URDF puts its laser: not where the agent's description does.
LASER_X = 0.30

RELIABLE = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(10))
LATCHED = Qos(Policy.Reliability.Reliable(0), Policy.Durability.TransientLocal,
              Policy.History.KeepLast(20))


def stamp(t):
    return Time(int(t), int((t - int(t)) * 1e9))


def colour_bytes(frame):
    """The pattern a frame carries: red by column, green by row, blue the frame's number."""
    out = bytearray()
    for v in range(HEIGHT):
        for u in range(WIDTH):
            out += bytes([(4 * u) % 256, (5 * v) % 256, frame % 256])
    return bytes(out)


def quaternion(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return Quaternion(sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                      cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def decode_cloud(c):
    fields = [[f.name, f.offset, f.datatype, f.count] for f in c.fields]
    data = bytes(c.data)
    points = []
    for i in range(min(c.width * c.height, 5)):
        x, y, z, rgb = struct.unpack_from("<fffI", data, i * c.point_step)
        points.append([x, y, z, (rgb >> 16) & 255, (rgb >> 8) & 255, rgb & 255])
    return {"frame": c.header.frame_id, "width": c.width, "height": c.height,
            "point_step": c.point_step, "row_step": c.row_step, "bytes": len(data),
            "dense": c.is_dense, "fields": fields, "first": points}


def main():
    domain, seconds = int(sys.argv[1]), float(sys.argv[2])
    dp = DomainParticipant(domain)
    colour = DataWriter(dp, Topic(dp, "rt/camera/color/image_raw", Image), qos=RELIABLE)
    depth = DataWriter(dp, Topic(dp, "rt/camera/aligned_depth_to_color/image_raw", Image),
                       qos=RELIABLE)
    info = DataWriter(dp, Topic(dp, "rt/camera/color/camera_info", CameraInfo), qos=RELIABLE)
    joints = DataWriter(dp, Topic(dp, "rt/joint_states", JointState), qos=RELIABLE)
    imu = DataWriter(dp, Topic(dp, "rt/imu", Imu), qos=RELIABLE)
    scan = DataWriter(dp, Topic(dp, "rt/scan", LaserScan), qos=RELIABLE)
    # Another participant, as another node would be, with the wrong type under joint_states.
    other = DomainParticipant(domain)
    wrong = DataWriter(other, Topic(other, "rt/joint_states", String), qos=RELIABLE)
    # Sent once, before the agent joins, as a robot state publisher does.
    statics = DataWriter(dp, Topic(dp, "rt/tf_static", TFMessage),
                         qos=Qos(Policy.Reliability.Reliable(0), Policy.Durability.TransientLocal,
                                 Policy.History.KeepLast(1)))
    statics.write(TFMessage([TransformStamped(
        Header(stamp(time.time()), "base_link"), "laser",
        Transform(Vector3(LASER_X, 0.0, 0.3), Quaternion(0.0, 0.0, 0.0, 1.0)))]))
    clouds = DataReader(dp, Topic(dp, "rt/keyframes", PointCloud2), qos=LATCHED)
    arm = DataReader(dp, Topic(dp, "rt/arm_controller/joint_trajectory", JointTrajectory),
                     qos=RELIABLE)
    seen = {"clouds": [], "trajectories": [], "frames": 0, "bad_frames": 0}
    depth_bytes = struct.pack("<H", DEPTH_MM) * (WIDTH * HEIGHT)
    k = [FX, 0.0, CX, 0.0, FY, CY, 0.0, 0.0, 1.0]
    p = [FX, 0.0, CX, 0.0, 0.0, FY, CY, 0.0, 0.0, 0.0, 1.0, 0.0]
    q = quaternion(ROLL, PITCH, 1.0)
    start = time.monotonic()
    ticks = 0
    while time.monotonic() - start < seconds:
        now, since = time.time(), time.monotonic() - start
        if ticks % 3 == 0:  # 30 Hz camera
            frame = ticks // 3
            header = Header(stamp(now), "camera_color_optical_frame")
            rgb = colour_bytes(frame)
            if BAD_FROM <= since < BAD_UNTIL:
                rgb = rgb[:100]
                seen["bad_frames"] += 1
            else:
                seen["frames"] += 1
            info.write(CameraInfo(header, HEIGHT, WIDTH, "plumb_bob", [0.0] * 5, k,
                                  [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], p, 0, 0,
                                  RegionOfInterest(0, 0, 0, 0, False)))
            depth.write(Image(header, HEIGHT, WIDTH, "16UC1", 0, 2 * WIDTH, depth_bytes))
            colour.write(Image(header, HEIGHT, WIDTH, "rgb8", 0, 3 * WIDTH, rgb))
        if ticks % 2 == 0:  # 50 Hz joints
            joints.write(JointState(Header(stamp(now), ""),
                                    ["joint1", "joint2", "joint3", "joint4", "wheel"],
                                    JOINTS + [7.0], [], []))
        imu.write(Imu(Header(stamp(now), "imu_link"), q, [0.0] * 9,
                      Vector3(0.0, 0.0, YAW_RATE), [0.0] * 9, Vector3(0.0, 0.0, 9.8), [0.0] * 9))
        if ticks % 10 == 0:  # 10 Hz laser
            scan.write(LaserScan(Header(stamp(now), "laser"), -math.pi / 2, math.pi / 2,
                                 math.pi / 180, 0.0, 0.1, 0.1, 10.0, [2.0] * 181, []))
        if ticks % 100 == 0:
            wrong.write(String("not a joint state"))
        for c in clouds.take(10):
            if isinstance(c, PointCloud2):
                seen["clouds"].append(decode_cloud(c))
        for t in arm.take(100):
            if isinstance(t, JointTrajectory):
                seen["trajectories"].append({"names": list(t.joint_names),
                                             "positions": [list(pt.positions) for pt in t.points]})
        ticks += 1
        time.sleep(max(0.0, start + ticks * 0.01 - time.monotonic()))
    print(json.dumps(seen))


main()
