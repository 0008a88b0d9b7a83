"""One episode's world: the scene with its hidden state drawn (which objects are there, where, whether
the door is open), the occupancy the robot moves in, its sensors, and the state image.

The state image is the seed's: the camera frame (112x224) above a LIDAR map panel (112x224) holding
the local occupancy map (red), the scan points (blue) and an arrow at the robot's pose (green).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from PIL import Image

from jaxnav.nav.costmap import CostmapConfig, inflate
from jaxnav.nav.grid import OccupancyGrid
from jaxnav.sim.camera import CameraConfig, render
from jaxnav.sim.lidar import Raycaster, beam_angles
from jaxnav.sim.scene import Scene, SceneObject, rasterize

PANEL = (112, 224)  # rows, cols of the LIDAR map panel


@dataclasses.dataclass(frozen=True)
class HiddenState:
    """What the expert knows and the policy must see: the scene's per-episode randomisation."""

    present: frozenset[str] = frozenset()  # the roles of the scene's objects that are there this episode
    brightness: float = 1.0
    objects: tuple[SceneObject, ...] = ()  # the dynamic objects present, at their jittered positions

    def to_dict(self) -> dict[str, Any]:
        """What an episode records of it (JSON)."""
        return {"present": sorted(self.present), "brightness": self.brightness}


def drawn_roles(scene: Scene) -> list[str]:
    """The roles of the scene's dynamic objects, each drawn once an episode, in the file's order."""
    return list(dict.fromkeys(o.role for o in scene.objects if not o.static and o.role))


def forced_roles(scene: Scene, asked: Iterable[str]) -> dict[str, bool]:
    """The roles an episode of a task that asks about `asked` does not draw: every blocker
    (`only_in_its_tasks`) it does not ask about stays away."""
    asked = set(asked)
    return {o.role: False for o in scene.objects if o.only_in_its_tasks and o.role and o.role not in asked}


def sample_hidden(scene: Scene, rng: np.random.Generator, present: Mapping[str, bool] | None = None) -> HiddenState:
    """Draw which dynamic objects are there and where; `present` forces roles ({"door": False})."""
    forced = dict(present or {})
    unknown = sorted(set(forced) - set(drawn_roles(scene)))
    if unknown:
        raise ValueError(f"{scene.name} has no dynamic object with the roles {unknown}")
    there = {}
    for role in drawn_roles(scene):
        if role in forced:
            there[role] = bool(forced[role])
            continue
        o = scene.object(role)
        draw = rng.random()
        there[role] = draw >= 1.0 - o.presence if o.only_in_its_tasks else draw < o.presence
    objects = []
    for o in scene.objects:
        if o.static:
            continue
        keep = there[o.role] if o.role else bool(rng.random() < o.presence)
        jitter = rng.uniform(-o.jitter, o.jitter, 2) if o.jitter else np.zeros(2)
        if keep:
            objects.append(o.moved(np.asarray(o.center) + jitter))
    light = scene.visuals.lighting
    brightness = float(1.0 + rng.uniform(-light, light)) if light else 1.0
    return HiddenState(frozenset(r for r, v in there.items() if v), brightness, tuple(objects))


class World:
    """Sensors and maps for one episode."""

    def __init__(
        self,
        scene: Scene,
        hidden: HiddenState,
        camera: CameraConfig = CameraConfig(),
        costmap: CostmapConfig = CostmapConfig(),
    ):
        self.scene = scene
        self.hidden = hidden
        self.camera = camera
        self.grid = rasterize(scene.grid, list(hidden.objects))  # what the robot can bump into
        self.costmap = inflate(self.grid, costmap)
        self.lidar = Raycaster.from_grid(self.grid)
        walls = scene.grid.occupied.copy()
        for o in scene.objects:
            if o.static:
                walls &= ~o.footprint(scene.grid)
        self.walls = Raycaster(walls, scene.grid.resolution, scene.grid.origin)
        self.visible_objects = [o for o in scene.objects if o.static] + list(hidden.objects)

    def scan(self, pose, n_beams: int = 360, max_range: float = 8.0) -> np.ndarray:
        x, y, yaw = (float(v) for v in pose)
        return self.lidar.cast(np.tile([x, y], (n_beams, 1)), beam_angles(yaw, n_beams), max_range)

    def camera_image(self, pose, rng: np.random.Generator | None = None) -> np.ndarray:
        return render(
            self.walls,
            self.visible_objects,
            pose,
            self.camera,
            self.scene.visuals,
            self.scene.wall_height,
            self.hidden.brightness,
            rng,
        )

    def lidar_panel(self, pose, ranges: np.ndarray) -> np.ndarray:
        """uint8 [112, 224, 3]: the static map around the robot (red), scan hits (blue), pose arrow (green)."""
        return lidar_panel(self.scene.grid, pose, ranges)

    def state_image(self, pose, rng: np.random.Generator | None = None) -> np.ndarray:
        """uint8 [224, 224, 3]: camera frame above the LIDAR map panel."""
        return stack_state_image(self.camera_image(pose, rng), self.lidar_panel(pose, self.scan(pose)))


def stack_state_image(camera: np.ndarray, panel: np.ndarray) -> np.ndarray:
    """uint8 [224, 224, 3]: a camera frame [h, w, 3] of any size, resized (bilinear) to [112, 224],
    above a LIDAR map panel [112, 224, 3]."""
    if camera.shape[:2] != PANEL:
        camera = np.asarray(Image.fromarray(camera).resize(PANEL[::-1], Image.BILINEAR))
    return np.vstack([camera, panel])


def lidar_panel(grid: OccupancyGrid, pose, ranges: np.ndarray, angles: np.ndarray | None = None) -> np.ndarray:
    """The local map in the map frame, one pixel a cell, centred on the robot (north up).

    ranges: [N] metres (non-finite = no return); angles: [N] world-frame beam angles, by default the
    simulator's beams (`beam_angles(yaw, N)`)."""
    h, w = PANEL
    x, y, yaw = (float(v) for v in pose)
    centre = grid.world_to_cell((x, y))
    rows = centre[0] + (h // 2 - 1 - np.arange(h))  # image row 0 is north
    cols = centre[1] + np.arange(w) - w // 2
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    inside = grid.contains(np.stack([rr, cc], -1))
    occ = np.where(inside, grid.data[np.clip(rr, 0, grid.shape[0] - 1), np.clip(cc, 0, grid.shape[1] - 1)], -1)
    panel = np.zeros((h, w, 3), np.uint8)
    panel[..., 0] = np.where(occ < 0, 60, occ.clip(0, 100).astype(np.int32) * 255 // 100)

    def plot(points_xy, channel):
        cells = grid.world_to_cell(points_xy)
        pr, pc = h // 2 - 1 - (cells[:, 0] - centre[0]), cells[:, 1] - centre[1] + w // 2
        ok = (pr >= 0) & (pr < h) & (pc >= 0) & (pc < w)
        panel[pr[ok], pc[ok], channel] = 255

    ranges = np.asarray(ranges, np.float64)
    angles = beam_angles(yaw, len(ranges)) if angles is None else np.asarray(angles, np.float64)
    if angles.shape != ranges.shape:
        raise ValueError(f"lidar_panel: {len(angles)} beam angles for {len(ranges)} ranges")
    finite = np.isfinite(ranges)
    r, a = ranges[finite], angles[finite]
    plot(np.stack([x + r * np.cos(a), y + r * np.sin(a)], -1), 2)
    shaft = np.linspace(0, 0.6, 25)
    barb = np.linspace(0, 0.25, 10)
    tip = (x + 0.6 * math.cos(yaw), y + 0.6 * math.sin(yaw))
    heads = [np.stack([tip[0] - barb * math.cos(yaw + a), tip[1] - barb * math.sin(yaw + a)], -1) for a in (0.5, -0.5)]
    plot(np.concatenate([np.stack([x + shaft * math.cos(yaw), y + shaft * math.sin(yaw)], -1), *heads]), 1)
    return panel
