"""What the simulator can truthfully say about a state image: the things in the camera's view.

    caption(world, pose)   # "In view: the fridge on the left, the pink cone ahead."

A thing is in view when its centre lies within the camera's field of view, within `MAX_RANGE`, and
the camera's own ray towards that centre meets the thing before any wall or other object: the walls and
object outlines the frame is rendered from (jaxnav.sim.camera), so an object is named by the frame's own
geometry, not by the robot's occupancy cells, whose edges stand up to half a cell outside the outline.
Every object occludes, a low one included, so a caption may leave out a thing the frame shows above a
low one but never names one it does not show. The things are the scene's objects that are there this
episode (a blocker such as a closed door is named only when it is there) and its waypoints, each placed
left, ahead or right as the frame shows it; a waypoint within `AT` is where the robot is.
Encoder pretraining (`jaxnav encoder pretrain`) matches these captions against their images, so the
token learns what is where; an imported bag has no captions and pretrains without them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

MAX_RANGE = 6.0  # metres: beyond it a thing is a few pixels of the 224-wide frame
AHEAD = 1 / 3  # a bearing within this fraction of the half field of view reads as "ahead"
AT = 0.5  # metres: a waypoint this near is where the robot is, not a thing in view


def in_view(world: Any, pose: Any, point: Any, own: Any = None) -> float | None:
    """The bearing (radians, left positive) of a world point [2] the camera at pose [3] sees, else None.
    `own`: the object whose centre the point is; the ray must reach its outline, not the point."""
    x, y, yaw = (float(v) for v in pose)
    dx, dy = float(point[0]) - x, float(point[1]) - y
    distance = math.hypot(dx, dy)
    if distance > MAX_RANGE or distance < 1e-6:
        return None
    bearing = math.remainder(math.atan2(dy, dx) - yaw, math.tau)
    if abs(bearing) > world.camera.fov / 2:
        return None
    origin, ray = np.array([x, y]), np.array([yaw + bearing])
    target = distance if own is None else float(own.ray_hits(origin, ray)[0])
    blockers = [float(o.ray_hits(origin, ray)[0]) for o in world.visible_objects if o is not own]
    nearest = min([float(world.walls.cast(origin[None], ray, distance)[0]), *blockers])
    return bearing if nearest >= target else None


def side(bearing: float, fov: float) -> str:
    if abs(bearing) <= AHEAD * fov / 2:
        return "ahead"
    return "on the left" if bearing > 0 else "on the right"


def seen(world: Any, pose: Any) -> list[tuple[float, str]]:
    """(distance, phrase) of every object and waypoint in view, nearest first."""
    things = []
    for o in world.visible_objects:
        things.append((o.center, o, f"the {o.name}"))
    for w in world.scene.waypoints:
        if w.label:
            things.append((w.pose[:2], None, w.label))
    found, named = [], set()
    for point, own, name in things:
        bearing = in_view(world, pose, point, own)
        if bearing is None or name in named:
            continue
        named.add(name)
        distance = math.hypot(point[0] - float(pose[0]), point[1] - float(pose[1]))
        found.append((distance, f"{name} {side(bearing, world.camera.fov)}"))
    return sorted(found)


def at_waypoint(world: Any, pose: Any) -> str:
    """The label of the waypoint the robot stands at (within AT metres), else ""."""
    x, y = float(pose[0]), float(pose[1])
    near = [(math.hypot(w.pose[0] - x, w.pose[1] - y), w.label) for w in world.scene.waypoints if w.label]
    near = [(d, label) for d, label in near if d <= AT]
    return min(near)[1] if near else ""


def caption(world: Any, pose: Any) -> str:
    """What the camera at pose [x, y, yaw] sees, and the waypoint the robot is at; "" when neither."""
    here = at_waypoint(world, pose)
    phrases = [p for d, p in seen(world, pose) if not (here and p.startswith(here + " ") and d <= AT)]
    sentences = ([f"At {here}."] if here else []) + ([f"In view: {', '.join(phrases)}."] if phrases else [])
    return " ".join(sentences)
