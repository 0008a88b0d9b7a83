"""The paper's student office as two built-in scenes on one layout.

    python -m jaxnav.sim.office   # rewrites jaxnav/sim/scenes/office-{virtual,real}/

Layout (metres): the lab is x in [0, 6], y in [0, 8]; a doorway in its east wall (y in [3.5, 4.5])
opens onto a north-south hallway x in [6.1, 7.9]. Facing the hallway from outside the door, the left
hall is north and the right hall south. The fridge and rack stand in the lab's north-west corner.
"""

from __future__ import annotations

import math
import os

import numpy as np

from jaxnav.nav.grid import FREE, OCCUPIED, OccupancyGrid
from jaxnav.sim.scene import BUILTIN, Scene, SceneObject, Visuals, Waypoint, rasterize

RES = 0.05
WIDTH, HEIGHT = 8.0, 8.0
DOOR_Y = (3.5, 4.5)
PINK = (255, 105, 180)


def _walls() -> OccupancyGrid:
    h, w = int(HEIGHT / RES), int(WIDTH / RES)
    data = np.full((h, w), FREE, np.int8)

    def fill(x0, y0, x1, y1, value=OCCUPIED):
        data[int(round(y0 / RES)) : int(round(y1 / RES)), int(round(x0 / RES)) : int(round(x1 / RES))] = value

    fill(0, 0, WIDTH, 0.1)
    fill(0, HEIGHT - 0.1, WIDTH, HEIGHT)
    fill(0, 0, 0.1, HEIGHT)
    fill(WIDTH - 0.1, 0, WIDTH, HEIGHT)
    fill(6.0, 0, 6.1, HEIGHT)  # the lab's east wall
    fill(6.0, DOOR_Y[0], 6.1, DOOR_Y[1], FREE)  # the doorway
    return OccupancyGrid(data, RES, (0.0, 0.0, 0.0))


def _box(name, center, size, height, color, **kw) -> SceneObject:
    return SceneObject(name, "box", center, height, color, size=size, **kw)


def _cone(name, center, color, **kw) -> SceneObject:
    return SceneObject(name, "cylinder", center, 0.45, color, radius=0.15, static=False, **kw)


def build_office(kind: str) -> Scene:
    """The 'virtual' (flat colours, 2 waypoints) or 'real' (textures, lighting, noise, clutter, 5) office."""
    if kind not in ("virtual", "real"):
        raise ValueError(f"kind must be 'virtual' or 'real', got {kind!r}")
    static = [
        _box("fridge", (0.45, 7.5), (0.7, 0.7), 1.8, (235, 235, 240)),
        _box("rack", (1.5, 7.7), (1.1, 0.4), 1.5, (120, 120, 130)),
        _box("shelf", (3.0, 0.3), (2.0, 0.4), 1.2, (140, 90, 50)),
    ]
    dynamic = [
        _box("door", (6.05, 4.0), (0.1, 1.0), 2.0, (150, 100, 60), static=False, presence=0.5, role="door",
             only_in_its_tasks=True),  # closed half the time, only in the task about it
        _cone("pink cone", (7.55, 4.3), PINK, presence=0.5, jitter=0.1, role="pink_cone"),
    ]
    fridge = Waypoint("fridge", "position facing the fridge and rack", (1.3, 6.6, math.radians(110)), "the fridge")
    outside = Waypoint(
        "outside", "position outside the lab facing the hallway", (6.7, 4.0, 0.0), "the hall outside the lab"
    )
    waypoints = [fridge, outside]
    visuals = Visuals()
    if kind == "real":
        static.append(_box("desk", (3.0, 5.5), (1.6, 0.8), 0.75, (180, 150, 110)))
        dynamic += [
            _cone("blue cone", (6.6, 1.5), (40, 80, 220), presence=0.7, jitter=0.2),
            _cone("green cone", (2.0, 2.0), (40, 180, 70), presence=0.7, jitter=0.3),
            _box("box", (4.8, 1.2), (0.4, 0.4), 0.4, (200, 160, 60), static=False, presence=0.7, jitter=0.3),
            _box("bin", (5.5, 6.8), (0.3, 0.3), 0.5, (60, 60, 60), static=False, presence=0.7, jitter=0.2),
        ]
        waypoints += [
            Waypoint("hall_left", "position in the left hall", (7.0, 7.0, math.pi / 2), "the left hall"),
            Waypoint("hall_right", "position in the right hall", (7.0, 1.0, -math.pi / 2), "the right hall"),
            Waypoint("start", "position at the start in the middle of the lab", (3.0, 3.5, 0.0), "the start"),
        ]
        visuals = Visuals(textured=True, lighting=0.25, camera_noise=6.0)
    tasks = [
        {"template": "goto", "prompt": "Go to {0}.", "exclude": ["start"]},
        {"template": "sequence", "prompt": "Go to {0}, then go to {1}.", "exclude": ["start"]},
    ]
    if kind == "real":
        tasks += [
            {
                "template": "cone",
                "prompt": "Go to the fridge, then go to the hall outside the lab. "
                "If there is a pink cone, turn left into the hall, otherwise turn right.",
                "targets": ["fridge", "outside"],
                "condition": {"object": "pink_cone", "present": ["hall_left"], "absent": ["hall_right"]},
            },
            {
                "template": "door",
                "prompt": "Go outside the office, but if the door is closed, go back to the start.",
                "start_facing": "door",
                "condition": {"object": "door", "present": ["start"], "absent": ["outside"]},
            },
        ]
    grid = rasterize(_walls(), static)
    return Scene(
        f"office-{kind}",
        grid,
        static + dynamic,
        waypoints,
        visuals,
        2.5,
        (3.0, 3.5, 0.16),
        0.25,
        tasks=tasks,
    )


def write_builtin_scenes(root: str = BUILTIN) -> None:
    for kind in ("virtual", "real"):
        folder = os.path.join(root, f"office-{kind}")
        os.makedirs(folder, exist_ok=True)
        build_office(kind).to_yaml(os.path.join(folder, "scene.yaml"))


if __name__ == "__main__":
    write_builtin_scenes()
