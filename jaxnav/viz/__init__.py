"""Pictures and recordings of what the robot saw and chose: learning curves, decisions and trajectories
(PNG), a checked scene, and episodes in Rerun (`jaxnav view`). The one layer that draws."""

from jaxnav.viz.pictures import plot_curves, plot_decisions, plot_scene_check, plot_trajectory, trajectory_image
from jaxnav.viz.rerun_episodes import Decision, ViewError, view, write_recording

__all__ = [
    "Decision",
    "ViewError",
    "plot_curves",
    "plot_decisions",
    "plot_scene_check",
    "plot_trajectory",
    "trajectory_image",
    "view",
    "write_recording",
]
