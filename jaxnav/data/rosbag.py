"""ROS 1 (.bag) and ROS 2 (sqlite3 .db3, .mcap) recordings of a teleoperated robot become a dataset,
read with `rosbags` (pure Python, no ROS install; the optional extra `jaxnav[ros]`).

    import_bags(["run1.bag"], "map.yaml", "waypoints.yaml", "data/real")

A prompt on the task topic starts an episode. Each goal sent is a decision: its state is taken at the
goal's time (the newest camera frame and scan before it, the pose interpolated there) and its action is
the waypoint whose pose the goal matches. The episode ends at the next prompt or the end of the
recording, where a last state is taken with the action EOS (the newest frame, scan and pose before
that moment: the robot is waiting, and the next prompt may find it elsewhere). The state image is the simulator's layout
(`jaxnav.sim.world.stack_state_image`): the camera frame resized above the LIDAR map panel drawn from the
map, the scan and the pose.

Times are the bag's record timestamps, which every message has (a std_msgs/String has no header, and
header stamps of a simulated clock need not share the recorder's clock). Message types are read from the
bag; the scan's beams are taken in the robot's frame (a laser mounted facing forward at the centre).
"""

from __future__ import annotations

import bisect
import contextlib
import dataclasses
import heapq
import io
import math
import os
from collections.abc import Iterator, Sequence
from typing import Any, ClassVar

import numpy as np
from PIL import Image

from jaxnav.data.episodes import DatasetError
from jaxnav.data.importing import (
    MATCH_ALIASES,
    ImportedEpisode,
    ImportReport,
    MatchConfig,
    VocabularyEntry,
    finish_import,
    match_waypoint,
    read_vocabulary,
)
from jaxnav.nav.grid import OccupancyGrid
from jaxnav.settings import check_number
from jaxnav.sim.world import lidar_panel, stack_state_image

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
POSE_TYPES = (
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/PoseStamped",
    "nav_msgs/msg/Odometry",
)
EXPECTED = {
    "image": IMAGE_TYPES,
    "scan": ("sensor_msgs/msg/LaserScan",),
    "pose": POSE_TYPES,
    "goal": ("geometry_msgs/msg/PoseStamped",),
    "task": ("std_msgs/msg/String",),
}


class BagImportError(DatasetError):
    """A recording that cannot become a dataset; the message names the bag, topic, time or field."""


@dataclasses.dataclass(frozen=True)
class BagTopics:
    image: str = "/camera/image_raw"  # sensor_msgs/Image or CompressedImage
    scan: str = "/scan"  # sensor_msgs/LaserScan
    pose: str = "/amcl_pose"  # PoseWithCovarianceStamped / PoseStamped in the map frame, or nav_msgs/Odometry
    goal: str = "/move_base_simple/goal"  # geometry_msgs/PoseStamped (Nav2: /goal_pose)
    task: str = "/task"  # std_msgs/String
    tf: str = "/tf"  # the map -> odom transform, needed with Odometry poses


@dataclasses.dataclass(frozen=True)
class BagImportConfig:
    topics: BagTopics = BagTopics()
    match: MatchConfig = MatchConfig()
    sensor_tolerance: float = 0.5  # seconds: the newest frame and scan before a decision must be this recent
    keep_unmatched: bool = False  # keep an episode with a goal that matches no waypoint (dropping that goal)
    map_frame: str = "map"  # the frame goals and poses are given in

    # `jaxnav import-bag`'s short flags: --image-topic for topics.image, --position-tolerance, ...
    ALIASES: ClassVar[dict[str, str]] = {
        **{f"{role}_topic": f"topics.{role}" for role in ("image", "scan", "pose", "goal", "task", "tf")},
        **MATCH_ALIASES,
    }

    def __post_init__(self) -> None:
        check_number(self, "sensor_tolerance", above=0)


# -- geometry ---------------------------------------------------------------------------------------------------
def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _pose2d(p: Any) -> tuple[float, float, float]:
    return (float(p.position.x), float(p.position.y), _yaw(p.orientation))


def compose_2d(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """The 2D transform a then b: a's frame -> b's frame -> point."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


class PoseTrack:
    """Timestamped 2D poses, interpolated in time (yaw the short way round), or the newest sample at or
    before a time. After the last sample the last pose holds (AMCL publishes only after the robot
    moved); before the first there is none."""

    def __init__(self, name: str):
        self.name = name
        self.times: list[float] = []
        self.poses: list[tuple[float, float, float]] = []

    def add(self, t: float, pose: tuple[float, float, float]) -> None:
        if not all(math.isfinite(v) for v in pose):
            raise BagImportError(f"{self.name}: non-finite pose {pose} at t = {t:.3f} s")
        self.times.append(t)
        self.poses.append(pose)

    def _after_newest(self, t: float) -> int:
        """i with times[i - 1] <= t < times[i] (bisect_right); an error if no sample is at or before t."""
        i = bisect.bisect_right(self.times, t)
        if i == 0:
            first = f"the first is at {self.times[0]:.3f} s" if self.times else "there are none"
            raise BagImportError(f"{self.name}: no pose at or before t = {t:.3f} s ({first})")
        return i

    def newest_time(self, t: float) -> float:
        """The stamp of the newest sample at or before t."""
        return self.times[self._after_newest(t) - 1]

    def at(self, t: float, interpolate: bool = True) -> tuple[float, float, float]:
        i = self._after_newest(t)
        if not interpolate or i == len(self.times):  # bisect_right: times[i - 1] <= t < times[i]
            return self.poses[i - 1]
        (t0, p0), (t1, p1) = (self.times[i - 1], self.poses[i - 1]), (self.times[i], self.poses[i])
        a = (t - t0) / (t1 - t0)
        dyaw = (p1[2] - p0[2] + math.pi) % (2 * math.pi) - math.pi
        yaw = (p0[2] + a * dyaw + math.pi) % (2 * math.pi) - math.pi
        return (p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1]), yaw)


# -- messages -> arrays -----------------------------------------------------------------------------------------
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8UC1": 1, "8UC3": 3, "8UC4": 4}


def decode_image(msg: Any, msgtype: str) -> np.ndarray:
    """uint8 [H, W, 3] RGB from a sensor_msgs/Image (8-bit encodings) or CompressedImage (JPEG, PNG)."""
    if msgtype.endswith("CompressedImage"):
        try:
            return np.asarray(Image.open(io.BytesIO(bytes(msg.data))).convert("RGB"))
        except OSError as e:
            raise BagImportError(f"CompressedImage of format {msg.format!r} cannot be decoded: {e}") from e
    enc = msg.encoding
    if enc not in _CHANNELS:
        raise BagImportError(f"Image encoding {enc!r} is not supported (8-bit {sorted(_CHANNELS)})")
    c = _CHANNELS[enc]
    if msg.step < msg.width * c or len(msg.data) < msg.step * msg.height:
        raise BagImportError(
            f"Image {msg.width}x{msg.height} {enc}: step {msg.step} and {len(msg.data)} bytes do not fit"
        )
    rows = np.frombuffer(bytes(msg.data), np.uint8)[: msg.step * msg.height].reshape(msg.height, msg.step)
    pixels = rows[:, : msg.width * c].reshape(msg.height, msg.width, c)
    if c == 1:
        return np.repeat(pixels, 3, axis=2)
    if enc.startswith("bgr") or enc in ("8UC3", "8UC4"):  # cv_bridge's 8UC3 is BGR
        pixels = pixels[..., [2, 1, 0]]
    return np.ascontiguousarray(pixels[..., :3])


def scan_ranges(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(ranges [N], angles in the laser frame [N]); readings outside [range_min, range_max] become inf."""
    ranges = np.asarray(msg.ranges, np.float64)
    angles = float(msg.angle_min) + np.arange(len(ranges)) * float(msg.angle_increment)
    valid = np.isfinite(ranges) & (ranges >= msg.range_min) & (ranges <= msg.range_max)
    return np.where(valid, ranges, np.inf), angles


# -- reading the bag --------------------------------------------------------------------------------------------
@dataclasses.dataclass
class _Decision:
    time: float
    goal: tuple[float, float, float] | None  # None: the end of the episode (EOS)
    goal_frame: str  # the goal's header frame_id
    frame: Any  # (time, msg, msgtype) of the newest camera frame before it, or None
    scan: Any  # (time, msg) of the newest scan before it, or None


@dataclasses.dataclass
class _Recording:
    prompts: list[tuple[float, str, list[_Decision]]]
    pose: Any  # (t, interpolate) -> pose in the map frame
    ignored_goals: int


def _connections(reader: Any, topics: BagTopics, path: str) -> tuple[dict[str, Any], str]:
    """The connection per role, checked for presence and type; and the pose topic's type."""
    present = {c.topic: c.msgtype for c in reader.connections}
    chosen = {}
    for role, allowed in EXPECTED.items():
        topic = getattr(topics, role)
        if topic not in present:
            listing = ", ".join(f"{t} ({m})" for t, m in sorted(present.items())) or "none"
            raise BagImportError(f"{path}: no {role} topic {topic!r}; the bag holds {listing}")
        if present[topic] not in allowed:
            raise BagImportError(f"{path}: {role} topic {topic} has type {present[topic]}, expected one of {allowed}")
        chosen[role] = [c for c in reader.connections if c.topic == topic]
    if present[topics.pose] == "nav_msgs/msg/Odometry":
        if topics.tf not in present:
            raise BagImportError(f"{path}: Odometry poses need the map -> odom transform, but there is no {topics.tf}")
        chosen["tf"] = [c for c in reader.connections if c.topic == topics.tf]
    return chosen, present[topics.pose]


def _messages(paths: Sequence[str], topics: BagTopics) -> Iterator[tuple[str, float, Any, str]]:
    """(role, time in s, message, msgtype) over all bags in record-time order."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with contextlib.ExitStack() as stack:
        streams = []
        for path in paths:
            if not os.path.exists(path):
                raise BagImportError(f"{path}: no such bag")
            store = get_typestore(Stores.ROS1_NOETIC if path.endswith(".bag") else Stores.ROS2_HUMBLE)
            try:
                reader = stack.enter_context(AnyReader([_bag_path(path)], default_typestore=store))
            except Exception as e:  # rosbags raises several unrelated types for unreadable files
                raise BagImportError(f"{path}: not a readable ROS bag ({type(e).__name__}: {e})") from e
            if reader.message_count == 0:
                raise BagImportError(f"{path}: the bag holds no messages")
            chosen, _ = _connections(reader, topics, path)
            role_of = {c.id: role for role, cs in chosen.items() for c in cs}
            conns = [c for cs in chosen.values() for c in cs]

            def stream(reader=reader, role_of=role_of, conns=conns):
                for conn, stamp, raw in reader.messages(connections=conns):
                    yield stamp, role_of[conn.id], conn.msgtype, reader, raw

            streams.append(stream())
        for stamp, role, msgtype, reader, raw in heapq.merge(*streams, key=lambda m: m[0]):
            yield role, stamp * 1e-9, reader.deserialize(raw, msgtype), msgtype


def _bag_path(path: str) -> Any:
    """rosbags opens a ROS 2 bag by its folder; a lone .db3 or .mcap file is opened through its folder."""
    from pathlib import Path

    p = Path(path)
    if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").exists():
        return p.parent
    return p


def _frame(name: str) -> str:
    return name.lstrip("/")


def read_recording(paths: Sequence[str], config: BagImportConfig) -> _Recording:
    """One pass over the bags: prompts with their decisions, and the pose track."""
    topics = config.topics
    prompts: list[tuple[float, str, list[_Decision]]] = []
    frame = scan = None
    map_track = PoseTrack(f"pose topic {topics.pose}")
    odom_track = PoseTrack(f"odometry {topics.pose}")
    from_map: dict[str, PoseTrack] = {}  # child frame -> the map -> child transforms seen on /tf
    odom_frame = ""
    ignored = 0
    t = 0.0
    for role, t, msg, msgtype in _messages(paths, topics):
        if role == "image":
            frame = (t, msg, msgtype)
        elif role == "scan":
            scan = (t, msg)
        elif role == "pose":
            if msgtype == "nav_msgs/msg/Odometry":
                odom_frame = _frame(msg.header.frame_id)
                odom_track.add(t, _pose2d(msg.pose.pose))
            else:
                pose = msg.pose.pose if msgtype.endswith("WithCovarianceStamped") else msg.pose
                map_track.add(t, _pose2d(pose))
        elif role == "tf":
            for tr in msg.transforms:
                if _frame(tr.header.frame_id) == config.map_frame:
                    child = _frame(tr.child_frame_id)
                    track = from_map.setdefault(child, PoseTrack(f"{topics.tf} {config.map_frame} -> {child}"))
                    xy = tr.transform.translation
                    track.add(t, (float(xy.x), float(xy.y), _yaw(tr.transform.rotation)))
        elif role == "task":
            if prompts:
                prompts[-1][2].append(_Decision(t, None, "", frame, scan))
            prompts.append((t, str(msg.data), []))
        elif role == "goal":
            if not prompts:
                ignored += 1
                continue
            prompts[-1][2].append(_Decision(t, _pose2d(msg.pose), _frame(msg.header.frame_id), frame, scan))
    if prompts:  # the last episode ends with the recording
        prompts[-1][2].append(_Decision(t, None, "", frame, scan))
    if not odom_track.times:
        return _Recording(prompts, map_track.at, ignored)
    if odom_frame not in from_map:
        raise BagImportError(
            f"{topics.tf} has no {config.map_frame} -> {odom_frame} transform for the odometry "
            f"(it has {config.map_frame} -> {sorted(from_map)})"
        )
    tf_track = from_map[odom_frame]

    def pose(t: float, interpolate: bool) -> tuple[float, float, float]:
        """The odometry at t (or its newest sample) composed with the map -> odom correction at the
        same stamp, interpolated between the corrections as tf2 looks a transform up."""
        stamp = t if interpolate else odom_track.newest_time(t)
        return compose_2d(tf_track.at(stamp), odom_track.at(stamp))

    return _Recording(prompts, pose, ignored)


def _state_image(grid: OccupancyGrid, pose, d: _Decision, tolerance: float) -> np.ndarray:
    for name, item in (("camera frame", d.frame), ("scan", d.scan)):
        if item is None or d.time - item[0] > tolerance:
            age = "none before it" if item is None else f"the newest is {d.time - item[0]:.2f} s old"
            raise BagImportError(f"decision at t = {d.time:.3f} s: no {name} within {tolerance} s ({age})")
    camera = decode_image(d.frame[1], d.frame[2])
    ranges, angles = scan_ranges(d.scan[1])
    return stack_state_image(camera, lidar_panel(grid, pose, ranges, angles + pose[2]))


def build_episodes(
    recording: _Recording,
    grid: OccupancyGrid,
    entries: Sequence[VocabularyEntry],
    config: BagImportConfig,
    source: str,
) -> tuple[list[tuple[ImportedEpisode, list[str]]], list[str], int]:
    """Episodes from the prompts' decisions, each with its unmatched goals; the skipped; the merged goals."""
    eos = len(entries)
    candidates, skipped, merged = [], [], 0
    for start, prompt, decisions in recording.prompts:
        actions, poses, images, bad = [], [], [], []
        try:
            for d in decisions:
                if d.goal is None:
                    action = eos
                elif d.goal_frame not in ("", config.map_frame):
                    bad.append(f"t = {d.time:.3f} s: goal in frame {d.goal_frame!r}, not {config.map_frame!r}")
                    continue
                else:
                    action = match_waypoint(d.goal, entries, config.match)
                    if action is None:
                        bad.append(f"t = {d.time:.3f} s: goal {[round(v, 3) for v in d.goal]} matches no waypoint")
                        continue
                    if actions and actions[-1] == action:
                        merged += 1
                        continue
                # The last state is the robot waiting after the episode: the newest pose, not one
                # interpolated towards wherever the next episode starts.
                pose = recording.pose(d.time, d.goal is not None)
                actions.append(action)
                poses.append([float(v) for v in pose])
                images.append(_state_image(grid, pose, d, config.sensor_tolerance))
        except BagImportError as e:
            skipped.append(f"{prompt!r} (prompt at t = {start:.3f} s): {e}")
            continue
        where = {"bag": source, "start": start, "end": decisions[-1].time}
        candidates.append((ImportedEpisode(prompt, actions, poses, images, where), bad))
    return candidates, skipped, merged


def import_bags(
    bags: Sequence[str],
    map_yaml: str,
    waypoints: str,
    out: str,
    config: BagImportConfig = BagImportConfig(),
) -> ImportReport:
    """Read the bags (merged in record-time order: a recording split over files continues across them),
    write the dataset to out."""
    if not bags:
        raise BagImportError("no bags given")
    grid = OccupancyGrid.from_yaml(map_yaml)
    scene, entries = read_vocabulary(waypoints)
    recording = read_recording(bags, config)
    if not recording.prompts:
        raise BagImportError(f"{', '.join(bags)}: no prompt on {config.topics.task}, so no episode")
    source = ", ".join(os.path.basename(b) for b in bags)
    candidates, skipped, merged = build_episodes(recording, grid, entries, config, source)
    report = finish_import(
        out, waypoints, scene, entries, candidates, skipped, config.match, config.keep_unmatched, bags, "rosbag",
        dataclasses.asdict(config) | {"map": os.path.abspath(map_yaml)},
    )  # fmt: skip
    report.merged_goals, report.ignored_goals = merged, recording.ignored_goals
    return report
