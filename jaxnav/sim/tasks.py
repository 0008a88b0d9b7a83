"""Task prompts and the expert that solves them.

A task is a template instantiated for a scene; given the episode's hidden state it expands into the
sequence of waypoints the expert drives to, then EOS. Conditional templates depend on what the camera
can see (a pink cone in the hallway, the door open or closed), so a policy that ignores the image
cannot tell their branches apart.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from jaxnav.sim.scene import Scene
from jaxnav.sim.world import HiddenState


@dataclasses.dataclass(frozen=True)
class Task:
    template: str  # "goto", "sequence", "cone", "door"
    prompt: str
    targets: tuple[str, ...]  # waypoint names of the unconditional part
    start_facing: str = ""  # a waypoint the start pose looks towards (e.g. the door), or ""

    def plan(self, hidden: HiddenState) -> list[str]:
        """The waypoints the expert visits for this hidden state (EOS follows)."""
        if self.template == "cone":
            return [*self.targets, "hall_left" if hidden.cone_present else "hall_right"]
        if self.template == "door":
            return ["outside" if hidden.door_open else "start"]
        return list(self.targets)

    def needs(self) -> dict[str, bool | None]:
        """How the hidden state is drawn for this task: the door only closes in door tasks."""
        return {"door_open": None if self.template == "door" else True, "cone_present": None}


def scene_tasks(scene: Scene) -> list[Task]:
    """Every task template the scene's waypoints support."""
    names = [w.name for w in scene.waypoints]
    label = {w.name: w.label or w.name for w in scene.waypoints}
    tasks = [Task("goto", f"Go to {label[n]}.", (n,)) for n in names if n != "start"]
    for a in names:
        for b in names:
            if a != b and "start" not in (a, b):
                tasks.append(Task("sequence", f"Go to {label[a]}, then go to {label[b]}.", (a, b)))
    if {"fridge", "outside", "hall_left", "hall_right"} <= set(names) and scene.object("pink_cone"):
        prompt = (
            "Go to the fridge, then go to the hall outside the lab. "
            "If there is a pink cone, turn left into the hall, otherwise turn right."
        )
        tasks.append(Task("cone", prompt, ("fridge", "outside")))
    if {"outside", "start"} <= set(names) and scene.object("door"):
        prompt = "Go outside the office, but if the door is closed, go back to the start."
        tasks.append(Task("door", prompt, (), start_facing="door"))
    return tasks


def builtin_scene_texts() -> list[str]:
    """Every prompt the built-in scenes can give and every waypoint sentence they hold."""
    from jaxnav.sim.scene import BUILTIN, load_scene

    texts = []
    for name in sorted(os.listdir(BUILTIN)):
        scene = load_scene(name)
        texts += [t.prompt for t in scene_tasks(scene)] + [w.description for w in scene.waypoints]
    return texts


def sample_task(scene: Scene, rng: np.random.Generator) -> Task:
    """Conditional templates are drawn as often as all unconditional ones together, when the scene has them."""
    tasks = scene_tasks(scene)
    conditional = [t for t in tasks if t.template in ("cone", "door")]
    plain = [t for t in tasks if t.template not in ("cone", "door")]
    pool = conditional if conditional and rng.random() < 0.5 else plain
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
