"""A user's own building as a scene: start one from a map_server map, then check it before collecting.

jaxnav scene init --map my_floor.yaml --out scenes/lab   # scene.yaml + the map, a start, no waypoints
(edit scenes/lab/scene.yaml: waypoints, objects, tasks)
jaxnav scene check scenes/lab                            # every problem named; scenes/lab/check.png
jaxnav collect --scene scenes/lab --episodes 100 --out data/lab
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import shutil
from typing import Any

import numpy as np
import yaml
from scipy import ndimage

from jaxnav.atomic import read_yaml, write_text
from jaxnav.nav.costmap import INSCRIBED, inflate
from jaxnav.nav.grid import MapFileError, OccupancyGrid
from jaxnav.nav.planner import GlobalPlanner, PlannerConfig
from jaxnav.sim.scene import Scene, rasterize
from jaxnav.sim.tasks import check_tasks, scene_tasks
from jaxnav.sim.world import HiddenState, drawn_roles, forced_roles

TEMPLATE = """\
# A jaxnav scene (see jaxnav/sim/scene.py for every field). Add waypoints, then run `jaxnav scene check`.
name: {name}
map: {map}
start: [{x:.3f}, {y:.3f}, 0.0]   # where episodes begin: the most open spot of the map's largest free area
start_jitter: 0.2
wall_height: 2.5
visuals: {{textured: false, lighting: 0.0, camera_noise: 0.0}}
navigation: {{allow_unknown: false, inflate_unknown: false, unknown_speck_area: 0.1}}
objects: []
# waypoints:
#   - name: kitchen
#     description: position facing the kitchen counter
#     pose: [1.0, 2.0, 1.57]
#     label: the kitchen
waypoints: []
# tasks: (optional; by default "Go to X." for every waypoint and "Go to X, then go to Y." for every pair)
#   - {{template: goto, prompt: "Go to {{0}}."}}
"""


def open_spot(grid: OccupancyGrid) -> tuple[float, float]:
    """The free cell farthest from any obstacle or unknown cell within the largest free area (x, y)."""
    free = grid.data == 0
    labels, n = ndimage.label(free, structure=np.ones((3, 3)))
    if n == 0:
        raise MapFileError("the map has no free cell to start from")
    largest = labels == 1 + int(np.argmax(np.bincount(labels.ravel())[1:]))
    clearance = ndimage.distance_transform_edt(largest)
    r, c = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
    x, y = grid.cell_to_world((r, c))
    return float(x), float(y)


def init_scene(map_yaml: str, out: str, name: str | None = None) -> str:
    """Write out/scene.yaml beside a copy of the map (yaml and image, byte for byte); returns its path."""
    grid = OccupancyGrid.from_yaml(map_yaml)  # the map must read before anything is written
    path = os.path.join(out, "scene.yaml")
    if os.path.exists(path):
        raise FileExistsError(f"{path} exists; scene init writes a new scene")
    if os.path.isfile(out) or (os.path.isdir(out) and os.listdir(out)):
        raise FileExistsError(f"--out {out} holds other files; scene init writes a new (or empty) folder")
    with open(map_yaml) as f:
        image = yaml.safe_load(f)["image"]
    os.makedirs(out, exist_ok=True)
    source = os.path.dirname(os.path.abspath(map_yaml))
    shutil.copyfile(map_yaml, os.path.join(out, os.path.basename(map_yaml)))
    if not os.path.isabs(image):
        os.makedirs(os.path.dirname(os.path.join(out, image)) or out, exist_ok=True)
        shutil.copyfile(os.path.join(source, image), os.path.join(out, image))
    x, y = open_spot(grid)
    text = TEMPLATE.format(
        name=name or os.path.basename(os.path.abspath(out)), map=os.path.basename(map_yaml), x=x, y=y
    )
    write_text(path, text)
    return path


@dataclasses.dataclass
class SceneCheck:
    problems: list[str]  # empty when the scene is ready to collect in
    scene: Scene | None  # None while the file has no waypoints yet
    path: str  # the scene.yaml checked

    @property
    def ok(self) -> bool:
        return not self.problems


def check_scene(folder: str) -> SceneCheck:
    """Everything that would make collection in this scene wrong, each named (`jaxnav.viz.plot_scene_check`
    draws it)."""
    doc, path = read_yaml(folder, MapFileError, "scene file", "scene.yaml")
    if isinstance(doc or {}, dict) and not (doc or {}).get("waypoints"):
        return SceneCheck([f"{path}: no waypoints yet: add at least one (name, description, pose)"], None, path)
    scene = Scene.from_yaml(path)
    return SceneCheck(scene_problems(scene), scene, path)


def scene_problems(scene: Scene) -> list[str]:
    """What would make collecting in `scene` wrong, each named (empty when nothing): duplicate names,
    a start or waypoint off the map or in an obstacle, a task naming what the scene lacks, and a
    waypoint a task drives to that cannot be reached in an episode where the task drives there."""
    names = [w.name for w in scene.waypoints]
    problems = [f"waypoint name {n!r} is used {names.count(n)} times" for n in sorted(set(names)) if names.count(n) > 1]
    # The map with every dynamic object present: a goal must be free however an episode draws them.
    grid = rasterize(scene.grid, [o for o in scene.objects if not o.static])
    costmap = inflate(grid, scene.costmap)
    start_cell = grid.world_to_cell(scene.start[:2])
    if not grid.contains(start_cell):
        problems.append(f"start {list(scene.start[:2])} is outside the map")
    elif costmap.costs[start_cell[0], start_cell[1]] >= INSCRIBED:
        problems.append(f"start {list(scene.start[:2])} is in or too close to an obstacle")
    for w in scene.waypoints:
        cell = grid.world_to_cell(w.pose[:2])
        where = f"waypoint {w.name!r} at {list(w.pose[:2])}"
        if not grid.contains(cell):
            problems.append(f"{where} is outside the map")
            continue
        cost = int(costmap.costs[cell[0], cell[1]])
        if cost >= INSCRIBED:
            kind = {254: "inside an obstacle", 255: "in unknown space"}.get(
                cost, "closer to an obstacle than the robot's radius"
            )
            problems.append(f"{where} is {kind}")
    for o in scene.objects:
        if not grid.contains(grid.world_to_cell(o.center)):
            problems.append(f"object {o.name!r} at {list(o.center)} is outside the map")
    tasks = scene_tasks(scene)
    task_problems = check_tasks(scene, tasks)
    if not problems and not task_problems:
        problems += unreachable_goals(scene, tasks)
    return problems + task_problems


def unreachable_goals(scene: Scene, tasks: list) -> list[str]:
    """For each branch an episode can draw (each drawn role there or not, a blocker only in the tasks
    that ask about it) with every other dynamic object present, the goals some task drives to in that
    branch that the planner cannot reach from the start, each named once with the branch and a task."""
    planners: dict[frozenset[str], GlobalPlanner] = {}
    problems: dict[str, str] = {}
    for task in tasks:
        for present in task_branches(scene, task):
            objects = tuple(branch_objects(scene, present))
            if present not in planners:
                costmap = inflate(rasterize(scene.grid, list(objects)), scene.costmap)
                planners[present] = GlobalPlanner(costmap, PlannerConfig(allow_unknown=scene.allow_unknown))
            for name in task.plan(HiddenState(present, 1.0, objects)):
                plan = planners[present].plan(scene.start, scene.waypoints[scene.waypoint(name)].pose)
                if not plan.ok and name not in problems:
                    problems[name] = (
                        f"waypoint {name!r} cannot be reached from the start with {describe_branch(scene, present)}, "
                        f"where task {task.prompt!r} drives there: {plan.message}"
                    )
    return list(problems.values())


def task_branches(scene: Scene, task: Any) -> list[frozenset[str]]:
    """The sets of present roles an episode of `task` can draw (a blocker it does not ask about: away)."""
    forced = forced_roles(scene, task.asks())
    choices = [(forced[r],) if r in forced else (False, True) for r in drawn_roles(scene)]
    return [frozenset(r for r, there in zip(drawn_roles(scene), values, strict=True) if there)
            for values in itertools.product(*choices)]  # fmt: skip


def describe_branch(scene: Scene, present: frozenset[str]) -> str:
    """'the door closed, the pink_cone absent': each drawn role of the branch (a blocker there is closed)."""
    words = []
    for role in drawn_roles(scene):
        blocker = scene.object(role).only_in_its_tasks
        state = ("closed" if role in present else "open") if blocker else ("there" if role in present else "absent")
        words.append(f"the {role} {state}")
    return ", ".join(words) or "every object there"


def branch_objects(scene: Scene, present: frozenset[str]) -> list:
    """The dynamic objects of a branch, at their centres: those with a role only when it is present,
    every other one (drawn by its presence in an episode) as if present."""
    return [o for o in scene.objects if not o.static and (not o.role or o.role in present)]
