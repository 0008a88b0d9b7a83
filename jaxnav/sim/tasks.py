"""Task prompts and the expert that solves them.

A task is a template of the scene file instantiated for the scene; given the episode's hidden state it
expands into the sequence of waypoints the expert drives to, then EOS. Conditional templates depend on
what the camera can see (a pink cone in the hallway, the door open or closed), so a policy that ignores
the image cannot tell their branches apart. The scene file declares them:

    tasks:
      - {template: goto, prompt: "Go to {0}.", exclude: [start]}             # one task per waypoint
      - {template: sequence, prompt: "Go to {0}, then go to {1}.", exclude: [start]}   # per ordered pair
      - template: cone
        prompt: "Go to the fridge, then ... If there is a pink cone, turn left into the hall, otherwise turn right."
        targets: [fridge, outside]
        condition: {object: pink_cone, present: [hall_left], absent: [hall_right]}

"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from jaxnav.sim.scene import BUILTIN, Scene, load_scene
from jaxnav.sim.world import HiddenState


@dataclasses.dataclass(frozen=True)
class Condition:
    """What the camera must see: whether an object of `role` is there this episode decides the branch."""

    role: str  # an object role of the scene: "pink_cone", "door" (a door that is there is closed)
    present: tuple[str, ...]  # waypoints driven when it is there
    absent: tuple[str, ...]  # ... and when it is not


@dataclasses.dataclass(frozen=True)
class Task:
    template: str  # the template's name: "goto", "sequence", "cone", "door", or a scene's own
    prompt: str
    targets: tuple[str, ...]  # waypoint names of the unconditional part
    start_facing: str = ""  # an object role the start pose looks towards (e.g. the door), or ""
    condition: Condition | None = None  # a conditional task's branches, driven after the targets

    def plan(self, hidden: HiddenState) -> list[str]:
        """The waypoints the expert visits for this hidden state (EOS follows)."""
        if self.condition is None:
            return list(self.targets)
        there = self.condition.role in hidden.present
        return [*self.targets, *(self.condition.present if there else self.condition.absent)]

    def asks(self) -> tuple[str, ...]:
        """The object roles this task's branches depend on (a blocker is drawn only in tasks that ask)."""
        return () if self.condition is None else (self.condition.role,)


# The tasks of a scene file without a `tasks` block: every waypoint, and every ordered pair.
DEFAULT_TEMPLATES = (
    {"template": "goto", "prompt": "Go to {0}."},
    {"template": "sequence", "prompt": "Go to {0}, then go to {1}."},
)


def expand_templates(scene: Scene, templates: list[dict]) -> list[Task]:
    """Tasks from a scene file's templates. An entry with `targets` or a `condition` is one task; one
    without them is expanded over every waypoint (a prompt with {0}) or ordered pair of distinct
    waypoints ({0} and {1}) not in `exclude`, each named in the prompt by its label."""
    names = [w.name for w in scene.waypoints]
    label = {w.name: w.label or w.name for w in scene.waypoints}
    tasks = []
    for t in templates:
        if "targets" in t or "condition" in t:
            c = t.get("condition")
            condition = None if c is None else Condition(c["object"], tuple(c["present"]), tuple(c["absent"]))
            targets = tuple(t.get("targets", ()))
            tasks.append(Task(t["template"], t["prompt"], targets, t.get("start_facing", ""), condition))
            continue
        usable = [n for n in names if n not in t.get("exclude", ())]
        arity = 2 if "{1}" in t["prompt"] else 1
        combos = [(a,) for a in usable] if arity == 1 else [(a, b) for a in usable for b in usable if a != b]
        tasks += [Task(t["template"], t["prompt"].format(*(label[n] for n in c)), c) for c in combos]
    return tasks


def check_tasks(scene: Scene, tasks: list[Task]) -> list[str]:
    """What is wrong with a scene's tasks: unknown waypoints or object roles (empty when nothing)."""
    names = {w.name for w in scene.waypoints}
    roles = {o.role for o in scene.objects if o.role}
    problems = []
    for t in tasks:
        used = list(t.targets) + (list(t.condition.present + t.condition.absent) if t.condition else [])
        problems += [f"task {t.prompt!r}: no waypoint {n!r}" for n in used if n not in names]
        if t.condition and t.condition.role not in roles:
            problems.append(f"task {t.prompt!r}: no object with role {t.condition.role!r} (roles: {sorted(roles)})")
        if t.start_facing and t.start_facing not in roles:
            problems.append(f"task {t.prompt!r}: start_facing names no object role {t.start_facing!r}")
    return problems


def scene_tasks(scene: Scene) -> list[Task]:
    """Every task the scene's templates give (its file's `tasks` block, or DEFAULT_TEMPLATES)."""
    return expand_templates(scene, list(scene.tasks or DEFAULT_TEMPLATES))


def builtin_scene_texts() -> list[str]:
    """Every prompt the built-in scenes can give and every waypoint sentence they hold."""

    texts = []
    for name in sorted(os.listdir(BUILTIN)):
        scene = load_scene(name)
        texts += [t.prompt for t in scene_tasks(scene)] + [w.description for w in scene.waypoints]
    return texts


def sample_task(scene: Scene, rng: np.random.Generator) -> Task:
    """Conditional templates are drawn as often as all unconditional ones together, when the scene has
    both (a scene of conditional tasks only draws among them)."""
    tasks = scene_tasks(scene)
    conditional = [t for t in tasks if t.condition is not None]
    plain = [t for t in tasks if t.condition is None]
    pool = conditional if conditional and (not plain or rng.random() < 0.5) else plain
    return pool[int(rng.integers(len(pool)))]


class Expert:
    """The right option at every state: the next unvisited waypoint of the plan, then EOS."""

    def __init__(self, scene: Scene, task: Task, hidden: HiddenState):
        self.plan = [scene.waypoint(n) for n in task.plan(hidden)]
        self.eos = len(scene.waypoints)

    def action(self, taken: list[int]) -> int:
        """Option index (or EOS) after the actions taken so far."""
        done = 0
        while done < len(taken) and done < len(self.plan) and taken[done] == self.plan[done]:
            done += 1
        return self.plan[done] if done < len(self.plan) and done == len(taken) else self.eos

    def success(self, taken: list[int]) -> bool:
        """The task is done when exactly the plan was driven and then EOS chosen."""
        return taken == [*self.plan, self.eos]
