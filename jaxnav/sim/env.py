"""A gymnasium environment: an action picks a waypoint (or EOS), the robot drives there in closed loop
(global plan, DWA, PID) and the next state comes back.

    env = make_env("office-real")
    obs, info = env.reset(seed=0)               # obs["image"] uint8 [224, 224, 3], obs["prompt"] str
    obs, reward, terminated, truncated, info = env.step(k)   # k == len(env.unwrapped.options) is EOS

Reward is 1 at EOS when the expert judges the task done, else 0; info carries the expert's action at
every state and, at the end, "success".
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from jaxnav.nav.navigator import Navigator, NavigatorConfig, NavResult
from jaxnav.nav.robot import KinematicRobot
from jaxnav.sim.scene import Scene, load_scene, yaw_towards
from jaxnav.sim.tasks import Expert, Task, sample_task
from jaxnav.sim.world import HiddenState, World, sample_hidden


@dataclasses.dataclass(frozen=True)
class Option:
    """An annotated waypoint: its name, sentence, pose, and the state image taken there."""

    name: str
    description: str
    pose: tuple[float, float, float]
    image: np.ndarray  # uint8 [224, 224, 3]


class NavEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"]}

    def __init__(
        self,
        scene: str | Scene = "office-real",
        max_steps: int = 8,
        navigator: NavigatorConfig = NavigatorConfig(),
        render_mode: str | None = None,
    ):
        self.scene = load_scene(scene) if isinstance(scene, str) else scene
        self.max_steps = max_steps
        self.navigator = Navigator(navigator)
        self.render_mode = render_mode
        k = len(self.scene.waypoints)
        self.action_space = gym.spaces.Discrete(k + 1)
        self.observation_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (224, 224, 3), np.uint8),
                "prompt": gym.spaces.Text(
                    max_length=512, charset=frozenset(gym.spaces.text.alphanumeric) | frozenset(" .,'")
                ),
            }
        )
        self.options = self._visit_waypoints()
        self._world: World | None = None

    def _visit_waypoints(self) -> list[Option]:
        """The robot visits each waypoint once, door open and no cone, to photograph it."""
        world = World(self.scene, sample_hidden(self.scene, np.random.default_rng(0), True, False))
        rng = np.random.default_rng(0)
        return [Option(w.name, w.description, w.pose, world.state_image(w.pose, rng)) for w in self.scene.waypoints]

    @property
    def eos(self) -> int:
        return len(self.options)

    @property
    def world(self) -> World:
        """The current episode's world (occupancy with the objects present, sensors)."""
        if self._world is None:
            raise RuntimeError("call reset() first")
        return self._world

    # -- gymnasium API ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        options = options or {}
        self.task: Task = options.get("task") or sample_task(self.scene, rng)
        needs = {**self.task.needs(), **{k: options[k] for k in ("door_open", "cone_present") if k in options}}
        self.hidden: HiddenState = sample_hidden(self.scene, rng, **needs)
        self._world = World(self.scene, self.hidden)
        self.expert = Expert(self.scene, self.task, self.hidden)
        self.robot = KinematicRobot(self._world.costmap, self._start_pose(rng))
        self.taken: list[int] = []
        self.poses = [self.robot.pose()]
        self.nav_results: list[NavResult] = []
        return self._observation(), self._info()

    def step(self, action: int):
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        k = int(action)
        if not 0 <= k <= self.eos:
            raise ValueError(f"action {k} is outside 0..{self.eos} ({self.eos} options + EOS)")
        self.taken.append(k)
        if k == self.eos:
            # Done means the expert's waypoints, in order, each actually reached, then EOS.
            success = self.expert.success(self.taken) and all(r.reached for r in self.nav_results)
            return self._observation(), float(success), True, False, {**self._info(), "success": success}
        result = self.navigator.navigate(self.robot, self.scene.waypoints[k].pose)
        self.nav_results.append(result)
        self.poses.append(self.robot.pose())
        truncated = len(self.taken) >= self.max_steps
        info = {**self._info(), "nav": result}
        if truncated:
            info["success"] = False
        return self._observation(), 0.0, False, truncated, info

    def render(self):
        return self._last_image

    # -- helpers ----------------------------------------------------------------------------------------------
    def _start_pose(self, rng: np.random.Generator) -> np.ndarray:
        x, y, yaw = self.scene.start
        j = self.scene.start_jitter
        x, y = x + rng.uniform(-j, j), y + rng.uniform(-j, j)
        if self.task.start_facing:
            target = self.scene.object(self.task.start_facing)
            yaw = yaw_towards((x, y), target.center)
        return np.array([x, y, yaw + rng.uniform(-0.1, 0.1)])

    def _observation(self) -> dict[str, Any]:
        self._last_image = self._world.state_image(self.robot.pose(), self.np_random)
        return {"image": self._last_image, "prompt": self.task.prompt}

    def _info(self) -> dict[str, Any]:
        return {
            "expert_action": self.expert.action(self.taken),
            "plan": [self.scene.waypoints[i].name for i in self.expert.plan],
            "pose": self.robot.pose(),
            "hidden": {"door_open": self.hidden.door_open, "cone_present": self.hidden.cone_present},
        }


def make_env(scene: str | Scene = "office-real", **kwargs: Any) -> NavEnv:
    """The environment for a built-in scene name ("office-virtual", "office-real") or a scene folder."""
    return NavEnv(scene, **kwargs)
