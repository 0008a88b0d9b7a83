"""Pictures and recordings of what the robot saw and chose: episodes in Rerun (`jaxnav view`)."""

from jaxnav.viz.rerun_episodes import Decision, ViewError, view, write_recording

__all__ = ["Decision", "ViewError", "view", "write_recording"]
