"""`jaxnav ros-bridge`: a ROS 1 node that lets a `jaxnav serve` drive a robot through its own move_base.

    python3 -m jaxnav.serve.ros_bridge --server ws://GPU-HOST:8765 --token-file ~/.jaxnav-token

It keeps the newest camera frame (Image or CompressedImage), /scan and /amcl_pose. A task on the task
topic (std_msgs/String: the prompt) opens a session over the server's waypoints and asks for a decision;
the chosen waypoint goes to move_base as a PoseStamped goal; each time the robot reaches it (move_base's
result says SUCCEEDED, or the pose comes within --arrive-distance) the bridge asks again, and at EOS it
stops. A decision waits for a camera frame, a scan and a pose that all arrived after the task or the
arrival (topics are delivered independently, so the newest frame at that moment may predate it).
Every decision is also published on the status topic (std_msgs/String, JSON), for people and tools.

It runs under the robot's own Python: rospy and the message packages from ROS, numpy, websockets and
msgpack (the client's), nothing of JAX. rospy is imported only in `main`, so the helpers below (how a
LaserScan's beams, a quaternion and an Image become numbers) are shared with the tests.
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

SUCCEEDED = 3  # actionlib_msgs/GoalStatus.SUCCEEDED
FRESH_WAIT_S = 5.0  # how long a decision waits for sensors newer than its event before using the newest
CHANNELS = {"rgb8": (3, False), "bgr8": (3, True), "rgba8": (4, False), "bgra8": (4, True), "mono8": (1, False)}


def scan_angles(angle_min: float, angle_increment: float, n: int) -> np.ndarray:
    """The robot-frame angle [N] of each beam of a LaserScan."""
    return float(angle_min) + np.arange(n) * float(angle_increment)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def image_array(encoding: str, height: int, width: int, step: int, data: bytes) -> np.ndarray:
    """A sensor_msgs/Image's pixels as uint8 [H, W, 3] RGB."""
    if encoding not in CHANNELS:
        raise ValueError(f"camera encoding {encoding!r} is not one of {sorted(CHANNELS)}")
    channels, bgr = CHANNELS[encoding]
    rows = np.frombuffer(data, np.uint8).reshape(height, step)[:, : width * channels]
    pixels = rows.reshape(height, width, channels)
    if channels == 1:
        return np.repeat(pixels, 3, axis=2)
    pixels = pixels[..., :3]
    return np.ascontiguousarray(pixels[..., ::-1] if bgr else pixels)


def compressed_array(data: bytes) -> np.ndarray:
    """A sensor_msgs/CompressedImage (JPEG or PNG) as uint8 [H, W, 3]; needs Pillow on the robot."""
    import io

    try:
        from PIL import Image
    except ImportError as e:
        raise ImportError("a CompressedImage camera needs Pillow on the robot: pip install pillow") from e
    return np.asarray(Image.open(io.BytesIO(bytes(data))).convert("RGB"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The bridge's flags (one list, for `jaxnav ros-bridge` and `python -m jaxnav.serve.ros_bridge`)."""
    parser.add_argument("--server", required=True, help="ws://HOST:PORT of the `jaxnav serve`")
    parser.add_argument("--token-file", help="the server's shared secret, when it asks for one")
    parser.add_argument("--camera", default="/camera/rgb/image_raw", help="the camera topic")
    parser.add_argument("--compressed", action="store_true", help="the camera topic is a CompressedImage")
    parser.add_argument("--scan", default="/scan", help="the LaserScan topic")
    parser.add_argument("--pose", default="/amcl_pose", help="the PoseWithCovarianceStamped topic (map frame)")
    parser.add_argument("--task", default="/jaxnav/task", help="the std_msgs/String topic prompts arrive on")
    parser.add_argument("--goal", default="/move_base_simple/goal", help="where goals go (PoseStamped)")
    parser.add_argument("--result", default="/move_base/result", help="move_base's MoveBaseActionResult ('' = none)")
    parser.add_argument("--status", default="/jaxnav/status", help="each decision as JSON (std_msgs/String)")
    parser.add_argument("--frame", default="map", help="the goals' frame_id")
    parser.add_argument(
        "--arrive-distance", type=float, default=0.3, help="metres: arrived without move_base's word (0: only its word)"
    )


class Bridge:
    """The node's state; ROS callbacks only store messages and queue events, the main loop decides."""

    def __init__(self, args: argparse.Namespace, client: Any, publish_goal: Any, publish_status: Any):
        self.args, self.client = args, client
        self.publish_goal, self.publish_status = publish_goal, publish_status
        self.poses = {n: tuple(p) for n, p in client.metadata["waypoint_poses"].items()}
        self.camera: np.ndarray | None = None
        self.scan: tuple[np.ndarray, np.ndarray] | None = None
        self.pose: tuple[float, float, float] | None = None
        self.goal: tuple[float, float, float] | None = None
        self.events: queue.Queue = queue.Queue()
        self.received = {"camera": 0, "scan": 0, "pose": 0}  # messages so far, per sensor

    # -- callbacks (rospy's threads) -----------------------------------------------------------------------
    def on_camera(self, msg: Any) -> None:
        if self.args.compressed:
            self.camera = compressed_array(msg.data)
        else:
            self.camera = image_array(msg.encoding, msg.height, msg.width, msg.step, msg.data)
        self.received["camera"] += 1

    def on_scan(self, msg: Any) -> None:
        ranges = np.asarray(msg.ranges, np.float32)
        self.scan = ranges, scan_angles(msg.angle_min, msg.angle_increment, len(ranges))
        self.received["scan"] += 1

    def on_pose(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.pose = (p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))
        self.received["pose"] += 1
        goal, near = self.goal, self.args.arrive_distance
        if goal is not None and near > 0 and math.hypot(p.x - goal[0], p.y - goal[1]) <= near:
            self.events.put(("arrived", goal))

    def on_result(self, msg: Any) -> None:
        if msg.status.status == SUCCEEDED and self.goal is not None:
            self.events.put(("arrived", self.goal))

    def on_task(self, msg: Any) -> None:
        self.events.put(("task", msg.data))

    # -- the main loop -------------------------------------------------------------------------------------
    def handle(self, event: tuple[str, Any], log: Any = print) -> None:
        """One task or arrival; a refusal from the server is logged and published, never fatal."""
        kind, value = event
        seen = dict(self.received)
        try:
            if kind == "task":  # a new task replaces the one under way
                self.client.start(value, list(self.poses))
                self.decide(seen, log)
            elif kind == "arrived" and value == self.goal:  # once per goal, whichever word came first
                self.goal = None
                self.decide(seen, log)
        except (RuntimeError, OSError, ValueError) as e:  # ServerError, a lost server, no sensors yet
            log(f"jaxnav bridge: {e}")
            self.publish_status(json.dumps({"error": str(e)}))

    def wait_for_sensors(self, seen: dict[str, int], log: Any) -> None:
        deadline = time.monotonic() + FRESH_WAIT_S
        while any(self.received[k] <= seen[k] for k in seen) and time.monotonic() < deadline:
            time.sleep(0.01)
        stale = [k for k in seen if self.received[k] <= seen[k]]
        if stale:
            log(f"jaxnav bridge: no {', '.join(stale)} since the event in {FRESH_WAIT_S} s; deciding on the newest")

    def decide(self, seen: dict[str, int], log: Any) -> None:
        self.wait_for_sensors(seen, log)
        if self.camera is None or self.scan is None or self.pose is None:
            raise RuntimeError("no camera frame, scan or pose yet: check --camera, --scan and --pose")
        ranges, angles = self.scan
        d = self.client.decide(image=self.camera, scan=ranges, angles=angles, pose=self.pose)
        self.publish_status(json.dumps({"step": d.step, "choice": d.choice, "probabilities": d.probabilities}))
        if d.done:
            self.client.end()
            return
        self.goal = d.pose if d.pose is not None else self.poses[d.choice]
        self.publish_goal(self.goal)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="jaxnav ros-bridge", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """The node, until ROS shuts down (Ctrl-C, rosnode kill)."""
    import rospy
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    from sensor_msgs.msg import CompressedImage, Image, LaserScan
    from std_msgs.msg import String

    from jaxnav.client import PolicyClient

    token = None
    if args.token_file:
        with open(args.token_file) as f:
            token = f.read().strip()
    rospy.init_node("jaxnav_bridge", disable_signals=False)
    goals = rospy.Publisher(args.goal, PoseStamped, queue_size=1, latch=True)
    status = rospy.Publisher(args.status, String, queue_size=10, latch=True)

    def publish_goal(pose: tuple[float, float, float]) -> None:
        msg = PoseStamped()
        msg.header.stamp, msg.header.frame_id = rospy.Time.now(), args.frame
        msg.pose.position.x, msg.pose.position.y = pose[0], pose[1]
        q = quaternion_from_yaw(pose[2])
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = q
        goals.publish(msg)

    client = PolicyClient(args.server, token)
    bridge = Bridge(args, client, publish_goal, lambda text: status.publish(String(data=text)))
    rospy.Subscriber(args.camera, CompressedImage if args.compressed else Image, bridge.on_camera, queue_size=1)
    rospy.Subscriber(args.scan, LaserScan, bridge.on_scan, queue_size=1)
    rospy.Subscriber(args.pose, PoseWithCovarianceStamped, bridge.on_pose, queue_size=1)
    rospy.Subscriber(args.task, String, bridge.on_task, queue_size=10)
    if args.result:
        from move_base_msgs.msg import MoveBaseActionResult

        rospy.Subscriber(args.result, MoveBaseActionResult, bridge.on_result, queue_size=10)
    rospy.loginfo(f"jaxnav bridge: {args.server} ({client.metadata['scene']}), tasks on {args.task}")
    while not rospy.is_shutdown():
        try:
            event = bridge.events.get(timeout=0.2)
        except queue.Empty:
            continue
        bridge.handle(event, rospy.logwarn)
    client.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
