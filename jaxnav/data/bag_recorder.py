"""Record simulated expert episodes as a ROS bag, as a teleoperated robot's recording would be: a prompt
on /task, camera frames, scans and poses while it drives, and a goal each time a waypoint is sent.

It is the other half of `jaxnav.data.rosbag`: `jaxnav record-bag` makes a bag to try the import on
(or to look at in rviz or Foxglove), and the tests import it back against the episodes it returns.

    truth = record_bag("sim.mcap", "office-real", episodes=5, storage="mcap", image="compressed")
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import shutil
from collections.abc import Callable
from typing import Any

import numpy as np
from PIL import Image

from jaxnav.data.episodes import DatasetError, refuse_unready_scene
from jaxnav.data.rosbag import BagTopics, compose_2d
from jaxnav.sim.env import make_env
from jaxnav.sim.world import lidar_panel, stack_state_image

STORAGES = ("ros1", "sqlite3", "mcap")
TF_PERIOD = 0.25  # seconds between the map -> odom corrections of pose_source="odom" (AMCL-like)


@dataclasses.dataclass
class RecordedEpisode:
    """What the bag holds for one episode, to compare an import with."""

    prompt: str
    actions: list[int]  # the last is EOS
    poses: list[list[float]]  # [T, 3] where each state was taken
    images: list[np.ndarray]  # T x uint8 [224, 224, 3] state images as the simulator draws them


def _quaternion(ts: Any, yaw: float) -> Any:
    return ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _inverse(p: np.ndarray) -> np.ndarray:
    c, s = math.cos(p[2]), math.sin(p[2])
    return np.array([-(c * p[0] + s * p[1]), s * p[0] - c * p[1], -p[2]])


class _Messages:
    """Builds messages of one typestore (ROS 1 headers have a seq field, ROS 2's do not)."""

    def __init__(self, ros1: bool):
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.ros1 = ros1
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if ros1:  # noetic's /tf type, which rosbags' ROS 1 store does not carry
            tf_message = get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
            self.ts.register(tf_message)
        self.t = self.ts.types

    def serialize(self, msg: Any) -> bytes:
        return (self.ts.serialize_ros1 if self.ros1 else self.ts.serialize_cdr)(msg, msg.__msgtype__)

    def header(self, time: float, frame: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=int(time), nanosec=int(round((time % 1) * 1e9)) % 10**9)
        extra = {"seq": 0} if self.ros1 else {}
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def pose(self, p: np.ndarray) -> Any:
        point = self.t["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=0.0)
        return self.t["geometry_msgs/msg/Pose"](position=point, orientation=_quaternion(self.ts, float(p[2])))

    def transform(self, time: float, parent: str, child: str, p: np.ndarray) -> Any:
        tr = self.t["geometry_msgs/msg/Transform"](
            translation=self.t["geometry_msgs/msg/Vector3"](x=float(p[0]), y=float(p[1]), z=0.0),
            rotation=_quaternion(self.ts, float(p[2])),
        )
        return self.t["geometry_msgs/msg/TransformStamped"](
            header=self.header(time, parent), child_frame_id=child, transform=tr
        )


def record_bag(
    path: str,
    scene: str = "office-real",
    episodes: int = 3,
    seed: int = 0,
    storage: str = "ros1",
    image: str = "raw",
    pose_source: str = "amcl",
    camera_size: tuple[int, int] = (224, 112),
    topics: BagTopics = BagTopics(),
    start_time: float = 1.0,
) -> list[RecordedEpisode]:
    """Drive `episodes` expert episodes (seeds seed, seed + 1, ...) and write them to a new bag at path.

    storage: "ros1" (.bag), "sqlite3" or "mcap" (ROS 2 bag folders); image: "raw" (sensor_msgs/Image
    rgb8), "compressed" (PNG) or "jpeg"; pose_source: "amcl" (PoseWithCovarianceStamped in the map
    frame) or "odom" (nav_msgs/Odometry plus a drifting map -> odom transform on /tf); camera_size:
    (width, height) the camera publishes, resized from the simulator's 224 x 112; start_time: seconds
    of the first message (a later one continues a recording in a second bag)."""
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    if image not in ("raw", "compressed", "jpeg") or pose_source not in ("amcl", "odom"):
        raise ValueError(f"image must be raw|compressed|jpeg and pose_source amcl|odom, got {image!r}, {pose_source!r}")
    if os.path.exists(path):
        raise FileExistsError(f"{path} exists; a bag is written only to a new path")
    m = _Messages(storage == "ros1")
    env = make_env(scene)
    refuse_unready_scene(env.scene)
    tmp = f"{path}.partial"
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)  # as every other --out
    written = [0]  # message bytes so far
    try:
        with _open_writer(tmp, storage) as writer:
            conns: dict[str, Any] = {}

            def write(topic: str, time: float, msg: Any) -> None:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=m.ts)
                data = m.serialize(msg)
                written[0] += len(data)
                writer.write(conns[topic], int(round(time * 1e9)), data)

            truth, t = [], start_time
            for i in range(episodes):
                episode, t = _record_episode(env, m, write, seed + i, t, image, pose_source, camera_size, topics)
                truth.append(episode)
                if i == 0:
                    refuse_unfit_bag(path, written[0], episodes)
    except BaseException:  # nothing half-written is left behind
        if os.path.isdir(tmp):
            shutil.rmtree(tmp)
        elif os.path.exists(tmp):
            os.remove(tmp)
        raise
    os.replace(tmp, path)
    return truth


def refuse_unfit_bag(path: str, first_episode_bytes: int, episodes: int) -> None:
    """A DatasetError naming --episodes when `episodes` episodes the size of the first (with a 1.5x
    margin) would not fit on the disk holding `path`, after that first one."""
    need = 1.5 * first_episode_bytes * episodes
    free = shutil.disk_usage(os.path.dirname(os.path.abspath(path))).free
    if need > free:
        raise DatasetError(
            f"--episodes {episodes}: episodes of about {first_episode_bytes / 2**20:.1f} MiB of messages each "
            f"need {need / 2**30:.1f} GiB, but {free / 2**30:.1f} GiB is free beside {path}; record fewer"
        )


def _open_writer(path: str, storage: str) -> Any:
    if storage == "ros1":
        from rosbags.rosbag1 import Writer

        return Writer(path)
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    return Writer(path, version=9, storage_plugin=plugin)


class _Publisher:
    """One episode's messages: poses (AMCL's, or odometry with a drifting map -> odom TF), camera and scan."""

    def __init__(self, env: Any, m: _Messages, write: Callable[[str, float, Any], None], seed: int, t: float,
                 image: str, pose_source: str, camera_size: tuple[int, int], topics: BagTopics):  # fmt: skip
        self.env, self.m, self.write, self.topics = env, m, write, topics
        self.image, self.pose_source, self.camera_size = image, pose_source, camera_size
        self.rng = np.random.default_rng(seed)
        # AMCL corrects map -> odom a few times a second, odometry comes with every pose: an importer has
        # to interpolate the correction between its samples.
        self.next_tf = t

    @staticmethod
    def map_to_odom(time: float) -> np.ndarray:
        return np.array([0.5 + 1e-3 * time, -0.3, 0.2 + 5e-4 * time])  # a slowly drifting localisation

    def tf(self, time: float) -> None:
        m = self.m
        tf = m.t["tf2_msgs/msg/TFMessage"](transforms=[m.transform(time, "map", "odom", self.map_to_odom(time))])
        self.write(self.topics.tf, time, tf)
        self.next_tf = time + TF_PERIOD

    def pose(self, time: float, pose: np.ndarray) -> None:
        m = self.m
        if self.pose_source == "amcl":
            cov = m.t["geometry_msgs/msg/PoseWithCovariance"](pose=m.pose(pose), covariance=np.zeros(36))
            msg = m.t["geometry_msgs/msg/PoseWithCovarianceStamped"](m.header(time, "map"), cov)
            self.write(self.topics.pose, time, msg)
            return
        odom_pose = compose_2d(_inverse(self.map_to_odom(time)), pose)
        if time >= self.next_tf:
            self.tf(time)
        zero = np.zeros(36)
        still = m.t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twist = m.t["geometry_msgs/msg/TwistWithCovariance"](
            twist=m.t["geometry_msgs/msg/Twist"](linear=still, angular=still), covariance=zero
        )
        odom = m.t["nav_msgs/msg/Odometry"](
            header=m.header(time, "odom"),
            child_frame_id="base_link",
            pose=m.t["geometry_msgs/msg/PoseWithCovariance"](pose=m.pose(odom_pose), covariance=zero),
            twist=twist,
        )
        self.write(self.topics.pose, time, odom)

    def sensors(self, time: float, pose: np.ndarray) -> np.ndarray:
        """Camera frame and scan at pose; returns the simulator's state image of that moment."""
        world, m = self.env.world, self.m
        frame = world.camera_image(pose, self.rng)
        ranges = world.scan(pose)
        published = (
            frame
            if self.camera_size == frame.shape[1::-1]
            else np.asarray(Image.fromarray(frame).resize(self.camera_size, Image.BILINEAR))
        )
        self.write(self.topics.image, time, _image_msg(m, time, published, self.image))
        n = len(ranges)
        scan = m.t["sensor_msgs/msg/LaserScan"](
            header=m.header(time + 0.01, "base_laser"),
            angle_min=-math.pi,
            angle_max=math.pi - 2 * math.pi / n,
            angle_increment=2 * math.pi / n,
            time_increment=0.0,
            scan_time=0.1,
            range_min=0.05,
            range_max=8.0,
            ranges=ranges.astype(np.float32),
            intensities=np.zeros(0, np.float32),
        )
        self.write(self.topics.scan, time + 0.01, scan)
        return stack_state_image(frame, lidar_panel(self.env.scene.grid, pose, ranges))


def _record_episode(
    env: Any,
    m: _Messages,
    write: Callable[[str, float, Any], None],
    seed: int,
    t: float,
    image: str,
    pose_source: str,
    camera_size: tuple[int, int],
    topics: BagTopics,
) -> tuple[RecordedEpisode, float]:
    """Publish one episode from time t on; returns it and the time it ended."""
    _, info = env.reset(seed=seed)
    dt = 1.0 / env.navigator.config.dwa.controller_frequency
    out = _Publisher(env, m, write, seed, t, image, pose_source, camera_size, topics)
    write(topics.task, t, m.t["std_msgs/msg/String"](data=env.task.prompt))
    actions, poses, images = [], [], []
    while True:
        pose = info["pose"].copy()
        out.pose(t + 0.01, pose)
        images.append(out.sensors(t + 0.02, pose))
        poses.append(pose.tolist())
        action = int(info["expert_action"])
        actions.append(action)
        if action == env.eos:
            break
        goal = env.scene.waypoints[action].pose
        write(topics.goal, t + 0.05, m.t["geometry_msgs/msg/PoseStamped"](m.header(t + 0.05, "map"), m.pose(goal)))
        out.pose(t + 0.05, pose)  # still there when the goal is sent; it moves from the next tick on
        _, _, _, truncated, info = env.step(action)
        trajectory = info["nav"]["trajectory"]
        for i, p in enumerate(trajectory):
            time = t + 0.05 + (i + 1) * dt
            out.pose(time, p)
            if i % 10 == 5:  # the camera and the laser keep streaming while the robot drives
                out.sensors(time, p)
        t = t + 0.05 + len(trajectory) * dt + 0.2
        if truncated:
            raise RuntimeError(f"episode seed {seed}: the expert ran past the step limit")
    if pose_source == "odom":
        out.tf(t + 0.1)  # a correction after the last frame, so no frame's pose is extrapolated
    return RecordedEpisode(env.task.prompt, actions, poses, images), t + 0.2


def _image_msg(m: _Messages, time: float, frame: np.ndarray, image: str) -> Any:
    header = m.header(time, "camera")
    if image == "raw":
        h, w, _ = frame.shape
        return m.t["sensor_msgs/msg/Image"](
            header=header, height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w, data=frame.reshape(-1)
        )
    buf = io.BytesIO()
    Image.fromarray(frame).save(buf, format="PNG" if image == "compressed" else "JPEG", quality=95)
    fmt = "png" if image == "compressed" else "jpeg"
    return m.t["sensor_msgs/msg/CompressedImage"](
        header=header, format=fmt, data=np.frombuffer(buf.getvalue(), np.uint8)
    )
