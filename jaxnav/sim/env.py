"""A gymnasium environment: an action picks a waypoint (or EOS), the robot drives there in closed loop
(global plan, DWA, PID) and the next state comes back.

    env = make_env("office-real")
    obs, info = env.reset(seed=0)               # obs["image"] uint8 [224, 224, 3], obs["prompt"] str
    obs, reward, terminated, truncated, info = env.step(k)   # k == len(env.unwrapped.options) is EOS

Reward is 1 at EOS when the expert judges the task done, else 0; info carries the expert's action and
the state image's caption (`info["caption"]`, what is in the camera's view: jaxnav.sim.captions) at
every state, after a navigation its outcome (`info["nav"]`: reached, reason, time, path length,
collisions, recoveries, trajectory [N, 3]) and, at the end, "success". Stepping an ended episode raises.

The options (this scene's waypoints) are in `info["options"]` at reset, padded to `max_options` so
wrappers and vector envs see one shape: {"image": uint8 [M, 224, 224, 3], "text": M strings, "mask":
bool [M]}; `env.option_space` declares it. Registered as gymnasium ids:

    gymnasium.make("jaxnav/OfficeReal-v0")      # after `import jaxnav.sim`
    gymnasium.make("jaxnav.sim:jaxnav/OfficeVirtual-v0")   # imports it itself
"""

from __future__ import annotations

import dataclasses
import string
from typing import Any

import gymnasium as gym
import numpy as np

from jaxnav.errors import ArgumentError
from jaxnav.nav.costmap import CostmapConfig
from jaxnav.nav.navigator import Navigator, NavigatorConfig, NavResult
from jaxnav.nav.planner import PlannerConfig
from jaxnav.nav.robot import KinematicRobot
from jaxnav.sim.captions import caption
from jaxnav.sim.scene import Scene, load_scene, yaw_towards
from jaxnav.sim.tasks import Expert, Task, sample_task
from jaxnav.sim.world import HiddenState, World, drawn_roles, forced_roles, sample_hidden

PROMPT_LENGTH = 1024


# What reset(options=...) takes: a task to run instead of a drawn one, and the hidden state's switches.
RESET_OPTIONS = ("task", "present", "door_open", "cone_present")
# Short names of the built-in scenes' roles: option -> (role, whether True means the object is away).
ALIASES = {"door_open": ("door", True), "cone_present": ("pink_cone", False)}


class PromptSpace(gym.spaces.Text):
    """Task prompts: any printable text (Unicode too, and tabs and newlines) up to max_length characters.
    Samples are drawn from printable ASCII; gymnasium's Text alone would hold only its finite charset."""

    def __init__(self, max_length: int = PROMPT_LENGTH, seed: int | None = None):
        super().__init__(max_length, min_length=0, charset=frozenset(string.printable) - set("\x0b\x0c"), seed=seed)

    def contains(self, x: Any) -> bool:
        return isinstance(x, str) and len(x) <= self.max_length and all(c.isprintable() or c in "\t\n\r" for c in x)


@dataclasses.dataclass(frozen=True)
class Option:
    """An annotated waypoint: its name, sentence, pose, and the state image taken there."""

    name: str
    description: str
    pose: tuple[float, float, float]
    image: np.ndarray  # uint8 [224, 224, 3]


class NavEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}  # a frame per decision

    def __init__(
        self,
        scene: str | Scene = "office-real",
        max_steps: int = 8,
        navigator: NavigatorConfig | None = None,
        render_mode: str | None = None,
        max_options: int = 16,
        costmap: CostmapConfig | None = None,
    ):
        """navigator / costmap: by default the scene file's `navigation` settings (unknown space, radii)."""
        self.scene = load_scene(scene) if isinstance(scene, str) else scene
        self.max_steps = max_steps
        self.costmap_config = costmap or self.scene.costmap
        if navigator is None:
            navigator = NavigatorConfig(planner=PlannerConfig(allow_unknown=self.scene.allow_unknown))
        self.navigator = Navigator(navigator)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        k = len(self.scene.waypoints)
        if k > max_options:
            raise ValueError(f"scene {self.scene.name!r} has {k} waypoints, more than max_options = {max_options}")
        self.action_space = gym.spaces.Discrete(k + 1)
        text = PromptSpace()
        self.observation_space = gym.spaces.Dict(
            {"image": gym.spaces.Box(0, 255, (224, 224, 3), np.uint8), "prompt": text}
        )
        self.option_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (max_options, 224, 224, 3), np.uint8),
                "text": gym.spaces.Tuple([text] * max_options),
                "mask": gym.spaces.MultiBinary(max_options),
            }
        )
        self.options = self._visit_waypoints()
        self._padded_options = self._pad_options(max_options)
        self._world: World | None = None
        self._ended = False

    def _visit_waypoints(self) -> list[Option]:
        """The robot visits each waypoint once, door open and no cone, to photograph it."""
        nothing = {role: False for role in drawn_roles(self.scene)}  # the door open, no cone
        world = World(self.scene, sample_hidden(self.scene, np.random.default_rng(0), nothing))
        rng = np.random.default_rng(0)
        return [Option(w.name, w.description, w.pose, world.state_image(w.pose, rng)) for w in self.scene.waypoints]

    def _pad_options(self, m: int) -> dict[str, Any]:
        images = np.zeros((m, 224, 224, 3), np.uint8)
        images[: len(self.options)] = [o.image for o in self.options]
        texts = tuple(o.description for o in self.options) + ("",) * (m - len(self.options))
        return {"image": images, "text": texts, "mask": np.arange(m) < len(self.options)}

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
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ArgumentError(f"reset(options=...): unknown keys {unknown}; the keys are {list(RESET_OPTIONS)}")
        if "task" in options and not isinstance(options["task"], Task):
            raise ArgumentError(
                f"reset(options={{'task': ...}}) must be a jaxnav.sim.Task (see scene_tasks), got {options['task']!r}"
            )
        self.task: Task = options.get("task") or sample_task(self.scene, rng)
        forced = {**forced_roles(self.scene, self.task.asks()), **self._forced(options)}
        self.hidden: HiddenState = sample_hidden(self.scene, rng, forced)
        self._world = World(self.scene, self.hidden, costmap=self.costmap_config)
        self.expert = Expert(self.scene, self.task, self.hidden)
        self.robot = KinematicRobot(self._world.costmap, self._start_pose(rng))
        self.taken: list[int] = []
        self.poses = [self.robot.pose()]
        self.nav_results: list[NavResult] = []
        self._ended = False
        options = {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in self._padded_options.items()}
        return self._observation(), {**self._info(), "options": options}  # new arrays: users may keep and edit them

    def step(self, action: int):
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            raise RuntimeError("the episode has ended (terminated or truncated): call reset() before step()")
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise TypeError(f"action must be an integer option id, got {action!r} ({type(action).__name__})")
        k = int(action)
        if not 0 <= k <= self.eos:
            raise ArgumentError(f"action {k} is outside 0..{self.eos} ({self.eos} options + EOS)")
        self.taken.append(k)
        if k == self.eos:
            # Done means the expert's waypoints, in order, each actually reached, then EOS.
            success = self.expert.success(self.taken) and all(r.reached for r in self.nav_results)
            self._ended = True
            return self._observation(), float(success), True, False, {**self._info(), "success": success}
        result = self.navigator.navigate(self.robot, self.scene.waypoints[k].pose)
        self.nav_results.append(result)
        self.poses.append(self.robot.pose())
        truncated = len(self.taken) >= self.max_steps
        info = {**self._info(), "nav": nav_info(result)}
        if truncated:
            info["success"] = False
            self._ended = True
        return self._observation(), 0.0, False, truncated, info

    def render(self):
        if self._world is None:
            raise RuntimeError("call reset() before render()")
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

    def _forced(self, options: dict[str, Any]) -> dict[str, bool]:
        """reset's `present` ({role: there}), and the short names of the built-in scenes' roles."""
        present = options.get("present", {})
        if not isinstance(present, dict):
            raise ArgumentError(f"reset(options={{'present': ...}}) must map roles to True or False, got {present!r}")
        pairs = [(f"present[{r!r}]", r, v) for r, v in present.items()]
        pairs += [(key, ALIASES[key][0], options[key]) for key in ALIASES if key in options]
        forced = {}
        for key, role, value in pairs:
            if not isinstance(value, bool | np.bool_):
                raise ArgumentError(f"reset(options={{{key!r}: ...}}) must be True or False, got {value!r}")
            if role not in drawn_roles(self.scene):
                raise ArgumentError(f"reset(options={{{key!r}: ...}}): {self.scene.name} has no {role!r} object")
            forced[role] = bool(value) != (key in ALIASES and ALIASES[key][1])
        return forced

    def _observation(self) -> dict[str, Any]:
        self._last_image = self._world.state_image(self.robot.pose(), self.np_random)
        return {"image": self._last_image, "prompt": self.task.prompt}

    def _info(self) -> dict[str, Any]:
        return {
            "expert_action": self.expert.action(self.taken),
            "plan": [self.scene.waypoints[i].name for i in self.expert.plan],
            "pose": self.robot.pose(),
            "hidden": self.hidden.to_dict(),
            "caption": caption(self._world, self.robot.pose()),  # what the state image shows (captions.py)
        }


def nav_info(result: NavResult) -> dict[str, Any]:
    """A NavResult as plain values (gymnasium compares and copies info; the plan object stays out)."""
    return {
        "reached": result.reached,
        "reason": result.reason,
        "time": result.time,
        "path_length": result.path_length,
        "collisions": result.collisions,
        "recoveries": result.recoveries,
        "trajectory": result.trajectory,
    }


def make_env(scene: str | Scene = "office-real", **kwargs: Any) -> NavEnv:
    """The environment for a built-in scene name ("office-virtual", "office-real") or a scene folder."""
    return NavEnv(scene, **kwargs)


GYM_IDS = {"jaxnav/OfficeVirtual-v0": "office-virtual", "jaxnav/OfficeReal-v0": "office-real"}
for _id, _scene in GYM_IDS.items():
    if _id not in gym.registry:
        gym.register(_id, entry_point="jaxnav.sim.env:NavEnv", kwargs={"scene": _scene})
