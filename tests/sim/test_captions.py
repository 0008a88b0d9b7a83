"""The simulator's captions name exactly the things a brute-force line of sight finds in the camera's
view (the ray sampled every millimetre against each object's outline, and against every cell of the
walls the camera renders), each on its side; at the cone task's junction, exactly when the frame shows
the cone."""

import math

import numpy as np
import pytest
from test_camera import pink_pixels

from jaxnav.sim import make_env, scene_tasks
from jaxnav.sim.captions import AHEAD, AT, MAX_RANGE, caption, seen

MARGIN = 0.03  # metres / radians: a thing this near a boundary of the test is left out as ambiguous
STEP = 0.001  # metres between the samples of a line of sight


def segment_hits(raycaster, start, angle: float, length: float, grow: float) -> bool:
    """Does the segment cross an occupied cell grown by `grow` metres (negative: shrunk)? Every cell
    against the segment exactly (slab intersection), not the raycaster's walk from cell to cell."""
    assert raycaster.origin[2] == 0
    rows, cols = np.nonzero(raycaster.occupied)
    x0 = raycaster.origin[0] + cols * raycaster.resolution - grow
    y0 = raycaster.origin[1] + rows * raycaster.resolution - grow
    x1, y1 = x0 + raycaster.resolution + 2 * grow, y0 + raycaster.resolution + 2 * grow
    with np.errstate(divide="ignore", invalid="ignore"):
        ux, uy = math.cos(angle), math.sin(angle)
        tx = np.sort(np.stack([(x0 - start[0]) / ux, (x1 - start[0]) / ux]), 0) if abs(ux) > 1e-12 else None
        ty = np.sort(np.stack([(y0 - start[1]) / uy, (y1 - start[1]) / uy]), 0) if abs(uy) > 1e-12 else None
    inside_x = (x0 <= start[0]) & (start[0] <= x1)
    inside_y = (y0 <= start[1]) & (start[1] <= y1)
    low = np.maximum(tx[0] if tx is not None else np.where(inside_x, -np.inf, np.inf),
                     ty[0] if ty is not None else np.where(inside_y, -np.inf, np.inf))  # fmt: skip
    high = np.minimum(tx[1] if tx is not None else np.inf, ty[1] if ty is not None else np.inf)
    return bool(np.any((low <= high) & (high >= 0) & (low <= length)))


def inside(o, points, grow: float) -> np.ndarray:
    """[N] bool: which points [N, 2] lie within the object's outline grown by `grow` metres."""
    dx, dy = points[:, 0] - o.center[0], points[:, 1] - o.center[1]
    if o.kind == "cylinder":
        return dx * dx + dy * dy <= (o.radius + grow) ** 2
    return (np.abs(dx) <= o.size[0] / 2 + grow) & (np.abs(dy) <= o.size[1] / 2 + grow)


def blocked(world, start, angle: float, length: float, own, grow: float) -> bool:
    """Does a wall cell or an object other than `own` (each grown by `grow`) stand on the line of sight?"""
    t = np.arange(0.0, length, STEP)
    points = np.stack([start[0] + t * math.cos(angle), start[1] + t * math.sin(angle)], -1)
    others = (o for o in world.visible_objects if o is not own)
    return segment_hits(world.walls, start, angle, length, grow) or any(inside(o, points, grow).any() for o in others)


def brute_force(world, pose) -> tuple[set[str], set[str]]:
    """(phrases surely in view, names that are borderline): each line of sight sampled against every
    outline and wall cell, a thing borderline where blockers grown or shrunk by MARGIN disagree."""
    x, y, yaw = pose
    things = [(o.center, o, f"the {o.name}") for o in world.visible_objects]
    things += [(w.pose[:2], None, w.label) for w in world.scene.waypoints if w.label]
    half = world.camera.fov / 2
    sure, borderline = set(), set()
    for (px, py), own, name in things:
        if any(p.startswith(name + " ") for p in sure) or name in borderline:
            continue  # an object and a waypoint of one name ("the fridge"): the first seen is named
        d = math.hypot(px - x, py - y)
        bearing = (math.atan2(py - y, px - x) - yaw + math.pi) % (2 * math.pi) - math.pi
        if d > MAX_RANGE + MARGIN or abs(bearing) > half + MARGIN:
            continue
        length = d
        if own is not None:  # to where the line of sight first enters the object's own outline
            t = np.arange(0.0, d + STEP, STEP)
            ray = np.stack([x + t * math.cos(yaw + bearing), y + t * math.sin(yaw + bearing)], -1)
            length = float(t[np.argmax(inside(own, ray, 0.0))])
        grown, shrunk = (blocked(world, (x, y), yaw + bearing, length, own, g) for g in (MARGIN, -MARGIN))
        edges = (abs(d - MAX_RANGE), abs(abs(bearing) - half), abs(abs(bearing) - AHEAD * half))
        if min(edges) < MARGIN or grown != shrunk:
            borderline.add(name)
        elif not grown:
            where = "ahead" if abs(bearing) <= AHEAD * half else ("on the left" if bearing > 0 else "on the right")
            sure.add(f"{name} {where}")
    return sure, borderline


@pytest.mark.parametrize("scene", ["office-real", "office-virtual"])
def test_captions_name_what_a_brute_force_line_of_sight_sees(scene):
    env = make_env(scene)
    rng = np.random.default_rng(0)
    checked = named = 0
    for seed in range(6):
        env.reset(seed=seed)
        world = env._world
        free = np.argwhere(~world.costmap.in_collision())  # where the robot's centre can be
        for r, c in free[rng.choice(len(free), 40)]:
            xy = world.grid.cell_to_world(np.array([r + 0.5, c + 0.5]))
            pose = (float(xy[0]), float(xy[1]), float(rng.uniform(-math.pi, math.pi)))
            sure, borderline = brute_force(world, pose)
            got = {p for _, p in seen(world, pose)}
            ambiguous = {p for p in got if any(p.startswith(b + " ") for b in borderline)}
            assert got - ambiguous == sure, (pose, got, sure)
            checked += 1
            named += len(sure)
    assert checked == 240 and named > 100  # the poses see many things, not none


def test_a_caption_places_things_left_ahead_and_right_and_names_where_the_robot_is():
    env = make_env("office-real")
    env.reset(seed=0)
    world = env._world
    fridge = next(o for o in world.visible_objects if o.name == "fridge")
    at = next(w for w in world.scene.waypoints if w.label == "the fridge")
    x, y = at.pose[:2]
    towards = math.atan2(fridge.center[1] - y, fridge.center[0] - x)
    for turn, where in ((0.0, "ahead"), (-0.6, "on the left"), (0.6, "on the right")):
        text = caption(world, (x, y, towards + turn))
        assert text.startswith("At the fridge. In view: ") and f"the fridge {where}" in text, text
    away = caption(world, (x, y, towards + math.pi))
    assert "the fridge" not in away.split("At the fridge.")[1]
    far = (x + 2 * AT * math.cos(towards + math.pi), y + 2 * AT * math.sin(towards + math.pi), towards)
    assert not caption(world, far).startswith("At ")


def test_at_the_cone_tasks_junction_the_caption_names_the_cone_exactly_when_the_frame_shows_it():
    env = make_env("office-real")
    cone = next(t for t in scene_tasks(env.scene) if t.template == "cone")
    shown = {True: 0, False: 0}
    for seed in range(40):
        obs, info = env.reset(seed=seed, options={"task": cone})
        while not info["caption"].startswith("At the hall outside the lab"):
            obs, _, terminated, truncated, info = env.step(info["expert_action"])
            assert not (terminated or truncated)
        visible = pink_pixels(obs["image"]) > 0  # the frame the state image shows
        assert ("the pink cone" in info["caption"]) == visible, (seed, info["caption"])
        shown[visible] += 1
    assert shown[True] >= 10 and shown[False] >= 10
