import math

import numpy as np

from jaxnav.sim import load_scene
from jaxnav.sim.camera import CameraConfig
from jaxnav.sim.office import PINK
from jaxnav.sim.world import World, sample_hidden


def pink_pixels(image):
    """Pixels of the cone's hue at any brightness (distance shading scales all channels)."""
    r, g, b = (image[:112, :, i].astype(float) for i in range(3))
    ratio_rg, ratio_bg = PINK[0] / PINK[1], PINK[2] / PINK[1]
    return int(
        np.sum(
            (r > 60) & (np.abs(r / np.maximum(g, 1) - ratio_rg) < 0.5) & (np.abs(b / np.maximum(g, 1) - ratio_bg) < 0.4)
        )
    )


def test_camera_sees_the_cone_exactly_when_in_view_and_unoccluded():
    scene = load_scene("office-virtual")
    world = World(scene, sample_hidden(scene, np.random.default_rng(0), {"door": False, "pink_cone": True}))
    cone = scene.object("pink_cone")
    cx, cy = next(o.center for o in world.hidden.objects if o.role == "pink_cone")
    fov = CameraConfig().fov
    rng = np.random.default_rng(1)
    seen_cases = {True: 0, False: 0}
    for _ in range(150):
        x, y = rng.uniform(0.4, 7.6), rng.uniform(0.4, 7.6)
        if world.costmap.costs[tuple(world.grid.world_to_cell((x, y)))] >= 253:
            continue
        yaw = rng.uniform(-math.pi, math.pi)
        bearing = math.atan2(cy - y, cx - x)
        off = abs(math.remainder(bearing - yaw, 2 * math.pi))
        dist = math.hypot(cx - x, cy - y)
        margin = math.atan2(cone.radius, dist) + 0.02
        if abs(off - fov / 2) < margin or dist < 0.5:
            continue  # straddling the edge of the image, or too close: not a clear case
        occluders = [o for o in world.visible_objects if o.role != "pink_cone"]
        spread = math.asin(min(cone.radius / dist, 1.0))
        rays = bearing + spread * np.array([-1.2, -0.6, 0.0, 0.6, 1.2])  # across the cone, and just past it
        walls = world.walls.cast(np.tile([x, y], (5, 1)), rays, 20.0)
        nearest = np.minimum(walls, np.min([o.ray_hits(np.array([x, y]), rays) for o in occluders], axis=0))
        blocked_rays = nearest < dist - cone.radius
        if not (blocked_rays.all() or not blocked_rays[1:4].any()):
            continue  # partly hidden behind an edge: not a clear case
        blocked = bool(blocked_rays.all())
        expected = off < fov / 2 and not blocked
        assert (pink_pixels(world.camera_image((x, y, yaw))) > 0) == expected, (x, y, yaw)
        seen_cases[expected] += 1
    assert seen_cases[True] >= 5 and seen_cases[False] >= 20


def test_state_image_layout_and_real_office_noise():
    scene = load_scene("office-real")
    world = World(scene, sample_hidden(scene, np.random.default_rng(0)))
    pose = scene.waypoints[0].pose
    image = world.state_image(pose, np.random.default_rng(0))
    assert image.shape == (224, 224, 3) and image.dtype == np.uint8
    panel = image[112:]
    assert panel[..., 0].max() == 255  # occupied map cells
    assert panel[..., 1].max() == 255 and panel[..., 2].max() == 255  # pose arrow and scan points
    again = world.state_image(pose, np.random.default_rng(0))
    np.testing.assert_array_equal(image, again)  # seeded noise
    assert np.abs(world.state_image(pose, np.random.default_rng(1)).astype(int) - image).max() > 0
