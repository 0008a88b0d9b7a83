"""The ROS bridge live: a real ROS 1 master (Debian's ros-core), the bridge under the robot's Python
(.venv-robot: Debian's rospy beside the client's packages, no JAX), a stand-in robot publishing a
scripted episode, and `jaxnav serve`, both started with docs/guides/serving.md's commands. The goals the
bridge publishes are the waypoints the in-process policy chooses on the same episode, then EOS."""

import json
import math
import os
import shlex
import shutil
import socket
import subprocess

import numpy as np
import pytest
from doc_blocks import bash_lines

from jaxnav.serve.process import ServerProcess
from jaxnav.serve.ros_bridge import quaternion_from_yaw, scan_angles, yaw_from_quaternion
from jaxnav.sim.scene import BUILTIN

pytestmark = pytest.mark.slow
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ROBOT_PYTHON = os.environ.get("JAXNAV_ROBOT_PYTHON", os.path.join(ROOT, ".venv-robot", "bin", "python"))
SEED = 2


def reference_episode(run, seed):
    """Drive the simulator with the in-process policy on the state images the server composes from what
    the bridge sends (float32 ranges, the LaserScan's beam angles, the yaw through a quaternion)."""
    from jaxnav.sim import make_env
    from jaxnav.sim.world import lidar_panel, stack_state_image
    from jaxnav.train.trained import TrainedPolicy

    policy = TrainedPolicy(run, "last")
    env = make_env("office-virtual")
    env.reset(seed=seed)
    names = [o.name for o in env.options]
    decoder = policy.decoder(policy.embed_options(env.options))
    angle_min, increment = np.float32(-math.pi), np.float32(2 * math.pi / 360)
    cameras, scans, poses, chosen = [], [], [], []
    for t in range(8):
        x, y, yaw = (float(v) for v in env.robot.pose())
        yaw = yaw_from_quaternion(*quaternion_from_yaw(yaw))
        camera = env.world.camera_image((x, y, yaw), np.random.default_rng(t))
        ranges = env.world.scan((x, y, yaw)).astype(np.float32)
        angles = scan_angles(angle_min, increment, len(ranges))
        state = stack_state_image(camera, lidar_panel(env.scene.grid, (x, y, yaw), ranges.astype(float), angles + yaw))
        k = int(np.argmax(np.asarray(decoder.observe(policy.embed([state], [env.task.prompt])[0]))))
        decoder.act(k)
        cameras.append(camera), scans.append(ranges), poses.append((x, y, yaw)), chosen.append(k)
        if k == len(names):
            break
        env.step(k)
    episode = {"cameras": np.stack(cameras), "scans": np.stack(scans), "poses": np.array(poses),
               "prompt": env.task.prompt, "angle_min": angle_min, "angle_increment": increment}  # fmt: skip
    return episode, [([*names, "EOS"])[k] for k in chosen], [env.options[k].pose for k in chosen if k < len(names)]


def serving_guide() -> dict[str, str]:
    """The serving guide's shell lines by what they start: the token's, `jaxnav serve`'s, the bridge's
    (continuations joined) and the task's (`rostopic pub`)."""
    lines = bash_lines("docs/guides/serving.md")
    starts = {"token": "head -c", "serve": "jaxnav serve", "bridge": "PYTHONPATH=", "task": "rostopic pub"}
    return {k: next(x for x in lines if x.startswith(v)) for k, v in starts.items()}


def swap(words: list[str], swaps: dict[str, str]) -> list[str]:
    return [swaps.get(w, w) for w in words]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_bridge_sends_move_base_the_waypoints_the_in_process_policy_chooses(served_run, tmp_path):
    """The guide's commands with this machine's names: the run and a map (office-virtual's own, so the
    in-process reference sees the same LIDAR panel), loopback for 0.0.0.0 (the token still required),
    free ports, the robot's Python. The stand-in robot sends the task on the guide's topic itself."""
    if not os.path.isfile(ROBOT_PYTHON) or not shutil.which("rosmaster"):
        pytest.fail("the live ROS test needs Debian's ros-core and .venv-robot: `make install-dev` sets both up")
    guide = serving_guide()
    subprocess.run(guide["token"], shell=True, check=True, cwd=tmp_path)  # as the guide has the user type it
    assert len((tmp_path / "token").read_text().strip()) >= 32 and (tmp_path / "token").stat().st_mode & 0o077 == 0
    token = str(tmp_path / "token")
    the_map = os.path.join(BUILTIN, "office-virtual", "map.yaml")
    names = {"runs/floor": served_run, "floor.yaml": the_map, "0.0.0.0": "127.0.0.1", "8765": "0", "token": token}
    serve = swap(shlex.split(guide["serve"], comments=True), names)
    assert serve[:2] == ["jaxnav", "serve"] and "--token-file" in serve
    assert shlex.split(guide["task"])[3:5] == ["/jaxnav/task", "std_msgs/String"]  # the bridge's default
    episode, want_choices, want_goals = reference_episode(served_run, SEED)
    assert len(want_choices) > 1, "the policy ended at once; the test needs goals"
    np.savez(tmp_path / "episode.npz", **episode)
    port = free_port()
    env = {**os.environ, "ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_HOSTNAME": "127.0.0.1",
           "ROS_LOG_DIR": str(tmp_path / "roslog"), "PYTHONPATH": ROOT}  # fmt: skip
    master = subprocess.Popen(["rosmaster", "--core", "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)  # fmt: skip
    bridge = robot = server = None
    try:
        server = ServerProcess(served_run, *serve[2:])
        robot_names = {"~/jaxnav-robot/bin/python": ROBOT_PYTHON, "token": token, "ws://GPU-HOST:8765": server.url}
        bridge_cmd = swap(shlex.split(guide["bridge"], comments=True)[1:], robot_names)
        bridge_cmd += ["--arrive-distance", "0"]  # the stand-in robot arrives exactly
        bridge = subprocess.Popen(bridge_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        robot_cmd = [ROBOT_PYTHON, os.path.join(ROOT, "tests", "serve", "ros_robot.py"), str(tmp_path / "episode.npz"),
                     str(tmp_path / "out.json")]  # fmt: skip
        robot = subprocess.run(robot_cmd, env=env, capture_output=True, text=True, timeout=400)
        assert robot.returncode == 0, robot.stderr[-3000:]
    finally:
        for p in (bridge, master):
            if p is not None:
                p.terminate()
                p.wait(timeout=30)
        if server is not None:
            assert server.stop() == 0, server.errors()
    log = bridge.stdout.read()
    out = json.loads((tmp_path / "out.json").read_text())
    assert [s.get("choice") for s in out["statuses"]] == want_choices, (out["statuses"], log[-3000:])
    assert len(out["goals"]) == len(want_goals)
    for got, want in zip(out["goals"], want_goals, strict=True):
        assert got[3] == "map"
        np.testing.assert_allclose(got[:2], want[:2], atol=1e-9)
        assert abs(math.remainder(got[2] - want[2], 2 * math.pi)) < 1e-9
    assert "import jax" not in log
