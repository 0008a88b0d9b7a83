"""The 2D world that closes the loop: scenes, LIDAR, camera, state images, tasks with an expert, a gymnasium env.

ranges = lidar_scan(grid, pose, n_beams=360, max_range=8.0)
env = make_env("office-real"); obs, info = env.reset(seed=0); env.step(info["expert_action"])
"""

from jaxnav.sim.camera import CameraConfig, render
from jaxnav.sim.env import NavEnv, Option, make_env
from jaxnav.sim.lidar import Raycaster, lidar_scan
from jaxnav.sim.scene import Scene, SceneObject, Waypoint, load_scene
from jaxnav.sim.tasks import Expert, Task, sample_task, scene_tasks
from jaxnav.sim.world import HiddenState, World, drawn_roles, forced_roles, sample_hidden

__all__ = [
    "CameraConfig",
    "Expert",
    "HiddenState",
    "NavEnv",
    "Option",
    "Raycaster",
    "Scene",
    "SceneObject",
    "Task",
    "Waypoint",
    "World",
    "lidar_scan",
    "load_scene",
    "make_env",
    "render",
    "drawn_roles",
    "forced_roles",
    "sample_hidden",
    "sample_task",
    "scene_tasks",
]
