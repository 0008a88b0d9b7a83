"""Scenes as files: a map_server map, objects with footprint, height and colour, annotated waypoints, and
what changes per episode (a cone present or not, a door open or closed, objects jittered).

    scene.yaml
      name, map (a map.yaml beside it), wall_height, visuals {textured, lighting, camera_noise},
      objects: [{name, kind: box|cylinder, center [x, y], size [w, d] | radius, height, color [r, g, b],
                 static: true (in the map) | false, presence: probability, jitter: metres, role}]
      waypoints: [{name, description, pose [x, y, yaw], label}]
      navigation: {allow_unknown, track_unknown_space, inflate_unknown, unknown_speck_area, inscribed_radius,
                   inflation_radius, cost_scaling_factor}   (optional; CostmapConfig's fields and the planner's
                   allow_unknown, used by the env's planner and DWA alike)
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import numpy as np
import yaml

from jaxnav.atomic import read_yaml, write_text
from jaxnav.errors import one_line
from jaxnav.nav.costmap import CostmapConfig
from jaxnav.nav.grid import OCCUPIED, MapFileError, OccupancyGrid

BUILTIN = os.path.join(os.path.dirname(os.path.abspath(__file__)), "scenes")


@dataclasses.dataclass(frozen=True)
class SceneObject:
    name: str
    kind: str  # "box" or "cylinder"
    center: tuple[float, float]
    height: float
    color: tuple[int, int, int]
    size: tuple[float, float] = (0.0, 0.0)  # box: width (x) and depth (y)
    radius: float = 0.0  # cylinder
    static: bool = True  # static objects are part of the map file
    presence: float = 1.0  # probability that a dynamic object is there in an episode
    jitter: float = 0.0  # metres of uniform jitter of a dynamic object's centre
    role: str = ""  # what tasks look for: "pink_cone", "door", ...; a dynamic object's role is drawn once
    # A blocker (a closed door): there only in tasks whose condition asks about its role, so the routes
    # of every other task stay open. Its draw decides whether the way is clear (there with `presence`).
    only_in_its_tasks: bool = False

    def __post_init__(self) -> None:
        if self.kind not in ("box", "cylinder"):
            raise ValueError(f"object {self.name!r}: kind must be 'box' or 'cylinder', got {self.kind!r}")
        if self.height <= 0:
            raise ValueError(f"object {self.name!r}: height must be positive, got {self.height}")
        if self.kind == "box" and min(self.size) <= 0:
            raise ValueError(f"object {self.name!r}: a box needs a positive size [w, d], got {self.size}")
        if self.kind == "cylinder" and self.radius <= 0:
            raise ValueError(f"object {self.name!r}: a cylinder needs a positive radius, got {self.radius}")
        if not 0.0 <= self.presence <= 1.0:
            raise ValueError(f"object {self.name!r}: presence must be a probability, got {self.presence}")

    def moved(self, center) -> SceneObject:
        return dataclasses.replace(self, center=(float(center[0]), float(center[1])))

    def footprint(self, grid: OccupancyGrid) -> np.ndarray:
        """[H, W] bool: the cells whose centres lie inside the object."""
        h, w = grid.shape
        rows, cols = np.mgrid[0:h, 0:w]
        xy = grid.cell_to_world(np.stack([rows, cols], -1))
        dx, dy = xy[..., 0] - self.center[0], xy[..., 1] - self.center[1]
        if self.kind == "cylinder":
            return dx * dx + dy * dy <= self.radius**2
        return (np.abs(dx) <= self.size[0] / 2) & (np.abs(dy) <= self.size[1] / 2)

    def ray_hits(self, origin: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Distance along rays [N] from origin (x, y) to this object's outline (inf when missed)."""
        ox, oy = origin[0] - self.center[0], origin[1] - self.center[1]
        ux, uy = np.cos(angles), np.sin(angles)
        if self.kind == "cylinder":
            b = ox * ux + oy * uy
            c = ox * ox + oy * oy - self.radius**2
            disc = b * b - c
            t = -b - np.sqrt(np.maximum(disc, 0.0))
            return np.where((disc >= 0) & (t >= 0), t, np.inf)
        half = np.array(self.size) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1x, t2x = (-half[0] - ox) / ux, (half[0] - ox) / ux
            t1y, t2y = (-half[1] - oy) / uy, (half[1] - oy) / uy
        near = np.maximum(np.minimum(t1x, t2x), np.minimum(t1y, t2y))
        far = np.minimum(np.maximum(t1x, t2x), np.maximum(t1y, t2y))
        return np.where((near <= far) & (far >= 0), np.maximum(near, 0.0), np.inf)


@dataclasses.dataclass(frozen=True)
class Waypoint:
    name: str
    description: str
    pose: tuple[float, float, float]
    label: str = ""  # how task prompts name it: "the fridge"


@dataclasses.dataclass(frozen=True)
class Visuals:
    textured: bool = False
    lighting: float = 0.0  # +- relative brightness change per episode
    camera_noise: float = 0.0  # std of Gaussian pixel noise (0..255)


@dataclasses.dataclass
class Scene:
    name: str
    grid: OccupancyGrid  # the static map (walls and static objects), as SLAM would give it
    objects: list[SceneObject]
    waypoints: list[Waypoint]
    visuals: Visuals = Visuals()
    wall_height: float = 2.5
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # episode start pose (jittered)
    start_jitter: float = 0.2
    costmap: CostmapConfig = CostmapConfig()
    allow_unknown: bool = False  # may the robot plan and drive through unknown cells
    tasks: list[dict[str, Any]] = dataclasses.field(default_factory=list)  # task templates (jaxnav.sim.tasks)

    def object(self, role: str) -> SceneObject | None:
        return next((o for o in self.objects if o.role == role), None)

    def waypoint(self, name: str) -> int:
        for i, w in enumerate(self.waypoints):
            if w.name == name:
                return i
        raise KeyError(f"scene {self.name!r} has no waypoint {name!r}")

    @classmethod
    def from_yaml(cls, path: str) -> Scene:
        """Read scene.yaml (and the map it names); a bad field raises naming the file and field."""
        doc, path = read_yaml(path, MapFileError, "scene file", "scene.yaml")
        if not isinstance(doc, dict):
            raise MapFileError(f"{path}: expected a mapping of scene fields, got {type(doc).__name__}")

        def read(name: str, make: Any) -> Any:
            """make(), a bad value named by its field."""
            try:
                return make()
            except MapFileError:
                raise
            except (KeyError, TypeError, ValueError, AttributeError, IndexError) as e:
                raise MapFileError(f"{path}: field {name}: {one_line(e)}") from e

        grid = read("map", lambda: OccupancyGrid.from_yaml(os.path.join(os.path.dirname(path), doc["map"])))
        objects = [read(f"objects[{i}]", lambda o=o: _object(o)) for i, o in enumerate(doc.get("objects") or [])]
        waypoints = [
            read(f"waypoints[{i}] ({w.get('name') if isinstance(w, dict) else w!r})", lambda w=w: _waypoint(w))
            for i, w in enumerate(read("waypoints", lambda: list(doc["waypoints"] or [])))
        ]
        navigation = read("navigation", lambda: dict(doc.get("navigation") or {}))
        allow_unknown = navigation.pop("allow_unknown", False)
        if not isinstance(allow_unknown, bool):
            raise MapFileError(f"{path}: field navigation.allow_unknown must be true or false, got {allow_unknown!r}")
        scene = cls(
            read("name", lambda: str(doc["name"])),
            grid,
            objects,
            waypoints,
            read("visuals", lambda: Visuals(**(doc.get("visuals") or {}))),
            read("wall_height", lambda: float(doc.get("wall_height", 2.5))),
            read("start", lambda: _pose(doc["start"])),
            read("start_jitter", lambda: float(doc.get("start_jitter", 0.2))),
            read("navigation", lambda: CostmapConfig(**navigation)),
            allow_unknown,
            read("tasks", lambda: _task_templates(doc.get("tasks") or [])),
        )
        if not scene.waypoints:
            raise MapFileError(f"{path}: a scene needs at least one waypoint")
        return scene

    def to_yaml(self, path: str) -> None:
        """Write scene.yaml and its map (map.yaml + map.pgm) into the folder of path."""
        folder = os.path.dirname(os.path.abspath(path))
        self.grid.to_yaml(os.path.join(folder, "map.yaml"))
        doc = {
            "name": self.name,
            "map": "map.yaml",
            "wall_height": self.wall_height,
            "start": list(self.start),
            "start_jitter": self.start_jitter,
            "visuals": dataclasses.asdict(self.visuals),
            "navigation": {"allow_unknown": self.allow_unknown, **dataclasses.asdict(self.costmap)},
            "tasks": self.tasks,
            "objects": [_object_doc(o) for o in self.objects],
            "waypoints": [
                {"name": w.name, "description": w.description, "pose": list(w.pose), "label": w.label}
                for w in self.waypoints
            ],
        }
        write_text(path, yaml.safe_dump(doc, sort_keys=False))


def _task_templates(docs: list) -> list[dict[str, Any]]:
    """The `tasks` block, checked for shape (names are checked against the scene by `check_tasks`)."""
    if not isinstance(docs, list):
        raise ValueError(f"tasks must be a list of templates, got {docs!r}")
    for i, t in enumerate(docs):
        if not isinstance(t, dict) or not isinstance(t.get("template"), str) or not isinstance(t.get("prompt"), str):
            raise ValueError(f"tasks[{i}] needs a 'template' name and a 'prompt', got {t!r}")
        c = t.get("condition")
        if c is not None and not (isinstance(c, dict) and {"object", "present", "absent"} <= set(c)):
            raise ValueError(f"tasks[{i}].condition needs 'object', 'present' and 'absent', got {c!r}")
    return docs


def _pose(values: Any) -> tuple[float, float, float]:
    """[x, y, yaw] in the map frame (metres, radians)."""
    pose = tuple(float(v) for v in values)
    if len(pose) != 3:
        raise ValueError(f"a pose is [x, y, yaw], got {list(values)!r}")
    return pose


def _waypoint(w: dict[str, Any]) -> Waypoint:
    return Waypoint(str(w["name"]), str(w["description"]), _pose(w["pose"]), str(w.get("label") or ""))


def _object(d: dict[str, Any]) -> SceneObject:
    return SceneObject(
        name=d["name"],
        kind=d["kind"],
        center=tuple(float(v) for v in d["center"]),
        height=float(d["height"]),
        color=tuple(int(v) for v in d["color"]),
        size=tuple(float(v) for v in d.get("size", (0.0, 0.0))),
        radius=float(d.get("radius", 0.0)),
        static=bool(d.get("static", True)),
        presence=float(d.get("presence", 1.0)),
        jitter=float(d.get("jitter", 0.0)),
        role=d.get("role", ""),
        only_in_its_tasks=bool(d.get("only_in_its_tasks", False)),
    )


def _object_doc(o: SceneObject) -> dict[str, Any]:
    d = {"name": o.name, "kind": o.kind, "center": list(o.center), "height": o.height, "color": list(o.color)}
    d.update({"size": list(o.size)} if o.kind == "box" else {"radius": o.radius})
    d.update(static=o.static, presence=o.presence, jitter=o.jitter, role=o.role)
    if o.only_in_its_tasks:
        d["only_in_its_tasks"] = True
    return d


def load_scene(name_or_path: str) -> Scene:
    """A built-in scene by name ("office-virtual", "office-real") or a scene folder / scene.yaml path."""
    builtin = os.path.join(BUILTIN, name_or_path)
    if os.path.isdir(builtin):
        return Scene.from_yaml(builtin)
    if os.path.exists(name_or_path):
        return Scene.from_yaml(name_or_path)
    names = sorted(os.listdir(BUILTIN)) if os.path.isdir(BUILTIN) else []
    raise FileNotFoundError(f"no scene {name_or_path!r}: not a path, and the built-in scenes are {names}")


def rasterize(grid: OccupancyGrid, objects: list[SceneObject]) -> OccupancyGrid:
    """A copy of grid with the objects' footprints occupied."""
    data = grid.data.copy()
    for o in objects:
        data[o.footprint(grid)] = OCCUPIED
    return OccupancyGrid(data, grid.resolution, grid.origin)


def yaw_towards(a, b) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])
