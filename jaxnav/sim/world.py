"""One episode's world: the scene with its hidden state drawn (which objects are there, where, whether
the door is open), the occupancy the robot moves in, its sensors, and the state image.

The state image is the seed's: the camera frame (112x224) above a LIDAR map panel (112x224) holding
the local occupancy map (red), the scan points (blue) and an arrow at the robot's pose (green).
"""

from __future__ import annotations

import dataclasses
import math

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

    door_open: bool = True
    cone_present: bool = False
    brightness: float = 1.0
    objects: tuple[SceneObject, ...] = ()  # the dynamic objects present, at their jittered positions


def sample_hidden(
    scene: Scene, rng: np.random.Generator, door_open: bool | None = None, cone_present: bool | None = None
) -> HiddenState:
    """Draw which dynamic objects are present and where; door and cone can be forced."""
    present = []
    door = door_open if door_open is not None else bool(rng.random() < 0.5)
    cone = cone_present if cone_present is not None else bool(rng.random() < 0.5)
    for o in scene.objects:
        if o.static:
            continue
        if o.role == "door":
            keep = not door
        elif o.role == "pink_cone":
            keep = cone
        else:
            keep = bool(rng.random() < o.presence)
        jitter = rng.uniform(-o.jitter, o.jitter, 2) if o.jitter else np.zeros(2)
        if keep:
            present.append(o.moved(np.asarray(o.center) + jitter))
    light = scene.visuals.lighting
    brightness = float(1.0 + rng.uniform(-light, light)) if light else 1.0
    return HiddenState(door, cone and scene.object("pink_cone") is not None, brightness, tuple(present))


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
