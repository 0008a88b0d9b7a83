"""Episodes in Rerun: a dataset's demonstrations, or an evaluation's episodes, as one .rrd recording.

    jaxnav view data/office-real --out office.rrd                      # from the dataset's files
    jaxnav view eval.episodes.jsonl --out eval.rrd                     # replayed from their seeds

What a recording holds (the "decision" timeline counts an episode's decisions from 0):

    world/map                        GridMap: the scene's occupancy map (static)
    world/waypoints                  Points3D at the waypoints, labelled with their names (static)
    episodes/<id>/robot              Points3D: the pose at the decision (z = 0), heading as an Arrows3D
    episodes/<id>/path               LineStrips3D: the path driven until the decision
    episodes/<id>/scan               Points3D: the LIDAR hits in the map frame
    episodes/<id>/camera             Image: the camera frame (the state image's upper half)
    episodes/<id>/state_image        Image: the state image the encoder reads
    episodes/<id>/prompt             TextDocument
    episodes/<id>/choice             TextLog: the option chosen ("EOS" to stop), and the expert's
    episodes/<id>/probabilities      BarChart over the options and EOS (evaluation episodes)

A dataset holds state images, poses and actions, not raw scans: the scan shown is the LIDAR panel's
hits (the state image's lower half, one pixel a map cell) placed back in the map frame, so it reaches as
far as the panel does. Evaluation episodes are deterministic given their seed and their choices, so
they are replayed in the simulator with the recorded choices (the env's own scan, camera and
trajectory); a replay that does not end as recorded is refused (the scene changed since).

rerun-sdk is an optional extra (`pip install 'jaxnav[view]'`), imported only here.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from PIL import Image

from jaxnav.data.episodes import read_dataset
from jaxnav.errors import ArgumentError, JaxnavError
from jaxnav.nav.grid import OccupancyGrid
from jaxnav.sim import make_env
from jaxnav.sim.lidar import beam_angles
from jaxnav.sim.scene import load_scene

PANEL_ROWS = 112  # the state image: camera rows [0, 112), LIDAR panel rows [112, 224)


class ViewError(JaxnavError):
    """A source the viewer cannot read or place on a map (the message names the file or flag)."""


@dataclasses.dataclass(frozen=True)
class Decision:
    """One decision of an episode, as the recording shows it."""

    state_image: np.ndarray  # uint8 [224, 224, 3]
    pose: np.ndarray  # [3] x, y, yaw in the map frame
    scan: np.ndarray  # [N, 2] LIDAR hits in the map frame
    path: np.ndarray  # [P, 2] the path driven until now
    prompt: str
    choice: str  # an option's name, or "EOS"
    expert: str | None = None  # the expert's choice at this moment (evaluation episodes)
    probabilities: np.ndarray | None = None  # [K + 1] over the options and EOS (evaluation episodes)


@dataclasses.dataclass(frozen=True)
class Waypoint:
    name: str
    pose: tuple[float, float, float]


def panel_scan(state_image: np.ndarray, pose: Sequence[float], grid: OccupancyGrid) -> np.ndarray:
    """[N, 2] the map-frame centres of the cells the state image's LIDAR panel marks as hits (blue 255;
    see `jaxnav.sim.world.lidar_panel`: one pixel a cell, north up, the robot's cell at the centre)."""
    panel = np.asarray(state_image)[PANEL_ROWS:]
    h, w = panel.shape[:2]
    rows, cols = np.nonzero(panel[..., 2] == 255)
    centre = grid.world_to_cell(np.asarray(pose, np.float64)[:2])
    cells = np.stack([centre[0] + h // 2 - 1 - rows, centre[1] + cols - w // 2], -1)
    return grid.cell_to_world(cells).reshape(-1, 2)


def beam_hits(pose: Sequence[float], ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """[N, 2] the map-frame end points of the beams that returned (finite ranges)."""
    ok = np.isfinite(ranges)
    x, y = float(pose[0]), float(pose[1])
    return np.stack([x + ranges[ok] * np.cos(angles[ok]), y + ranges[ok] * np.sin(angles[ok])], -1)


# ---- sources ----------------------------------------------------------------------------------------


def dataset_decisions(dataset: Any, grid: OccupancyGrid) -> Iterator[tuple[str, list[Decision]]]:
    """(episode id, its decisions) for each episode of a dataset, from its files."""
    names = [o.name for o in dataset.options] + ["EOS"]
    for episode in dataset.episodes:
        decisions = []
        for t, path in enumerate(episode.state_paths):
            image = np.asarray(Image.open(path).convert("RGB"))
            pose = np.asarray(episode.poses[t], np.float64)
            decisions.append(
                Decision(
                    image,
                    pose,
                    panel_scan(image, pose, grid),
                    np.asarray(episode.poses[: t + 1])[:, :2],
                    episode.prompt,
                    names[episode.actions[t]],
                )
            )
        yield f"{episode.id:06d}", decisions


def replay_decisions(env: Any, record: dict[str, Any]) -> list[Decision]:
    """An evaluation episode's decisions, replayed in env from its seed with its recorded choices."""

    obs, info = env.reset(seed=int(record["seed"]))
    if env.task.prompt != record["prompt"]:
        raise ViewError(f"episode seed {record['seed']}: the scene draws {env.task.prompt!r}, not {record['prompt']!r}")
    names = [o.name for o in env.options] + ["EOS"]
    path, decisions = [np.asarray(info["pose"])[:2]], []
    for choice in record["choices"]:
        pose = np.asarray(info["pose"], np.float64)
        ranges = env.world.scan(pose)
        decisions.append(
            Decision(
                obs["image"],
                pose,
                beam_hits(pose, ranges, beam_angles(float(pose[2]), len(ranges))),
                np.asarray(path),
                obs["prompt"],
                names[int(choice["index"])],
                names[int(info["expert_action"])],
                np.asarray(choice["probabilities"], np.float64),
            )
        )
        obs, _, terminated, truncated, info = env.step(int(choice["index"]))
        if "nav" in info:
            path.extend(np.asarray(info["nav"]["trajectory"])[:, :2])
        if terminated or truncated:
            break
    if bool(info.get("success")) != bool(record["success"]) or len(decisions) != len(record["choices"]):
        raise ViewError(f"episode seed {record['seed']} did not replay as recorded: the scene or the stack changed")
    return decisions


def read_eval_episodes(path: str, agent: str) -> list[dict[str, Any]]:
    """The records of one agent in an evaluation's .episodes.jsonl (`jaxnav eval --out`)."""
    records = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError as e:
                raise ViewError(f"{path}:{n}: not JSON ({e.msg})") from e
            if not {"agent", "seed", "prompt", "choices", "success"} <= set(record):
                raise ViewError(f"{path}:{n}: not an evaluation episode (jaxnav eval --out writes them)")
            if record["agent"] == agent:
                records.append(record)
    if not records:
        raise ViewError(f"{path}: no episode of --agent {agent}")
    return records


def eval_scene(path: str) -> str | None:
    """The scene of an .episodes.jsonl, from the report written beside it (`<stem>.json`)."""
    report = path[: -len(".episodes.jsonl")] + ".json" if path.endswith(".episodes.jsonl") else None
    if report and os.path.isfile(report):
        with open(report) as f:
            return json.load(f).get("scene")
    return None


# ---- the recording ----------------------------------------------------------------------------------


def log_world(rec: Any, grid: OccupancyGrid, waypoints: Sequence[Waypoint]) -> None:
    """The map (ROS's convention: -1 unknown as 255, 0 free, 100 occupied) and the waypoints, static."""
    import rerun as rr

    h, w = grid.shape
    x0, y0, yaw = grid.origin
    rec.log(
        "world/map",
        rr.GridMap(
            data=np.ascontiguousarray(grid.data.astype(np.int8).view(np.uint8)).tobytes(),
            format=rr.components.ImageFormat(width=w, height=h, color_model="L", channel_datatype="U8"),
            cell_size=grid.resolution,
            translation=[x0, y0, 0.0],
            rotation_axis_angle=rr.RotationAxisAngle(axis=[0, 0, 1], radians=yaw),
            colormap=rr.components.Colormap.RvizMap,
        ),
        static=True,
    )
    xyz = np.array([[p.pose[0], p.pose[1], 0.0] for p in waypoints]).reshape(-1, 3)
    rec.log("world/waypoints", rr.Points3D(xyz, labels=[p.name for p in waypoints], radii=0.15), static=True)


def _xyz(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return np.concatenate([xy, np.zeros((len(xy), 1))], 1)


def log_episode(rec: Any, episode: str, decisions: Sequence[Decision], option_names: Sequence[str]) -> None:
    """One episode's decisions on the "decision" timeline."""
    import rerun as rr

    base = f"episodes/{episode}"
    for t, d in enumerate(decisions):
        rec.set_time("decision", sequence=t)
        x, y, yaw = (float(v) for v in d.pose)
        rec.log(f"{base}/robot", rr.Points3D([[x, y, 0.0]], radii=0.2))
        rec.log(f"{base}/robot/heading", rr.Arrows3D(origins=[[x, y, 0.0]], vectors=[[np.cos(yaw), np.sin(yaw), 0.0]]))
        rec.log(f"{base}/path", rr.LineStrips3D([_xyz(d.path)]))
        rec.log(f"{base}/scan", rr.Points3D(_xyz(d.scan), radii=0.03))
        rec.log(f"{base}/camera", rr.Image(d.state_image[:PANEL_ROWS]))
        rec.log(f"{base}/state_image", rr.Image(d.state_image))
        rec.log(f"{base}/prompt", rr.TextDocument(d.prompt))
        said = f"choice: {d.choice}" + (f" (expert: {d.expert})" if d.expert is not None else "")
        rec.log(f"{base}/choice", rr.TextLog(said))
        if d.probabilities is not None:
            rec.log(f"{base}/probabilities", rr.BarChart(d.probabilities))
    if decisions and decisions[0].probabilities is not None:
        rec.log(f"{base}/probabilities/names", rr.TextDocument(", ".join([*option_names, "EOS"])), static=True)


def check_recording(out: str) -> Any:
    """The rerun module, once it is known to be installed and `out` to name a .rrd file."""
    try:
        import rerun as rr
    except ImportError as e:
        raise ViewError("jaxnav view needs rerun-sdk: pip install 'jaxnav[view]'") from e
    if not out.endswith(".rrd"):
        raise ArgumentError(f"--out {out}: a Rerun recording's name ends in .rrd")
    return rr


def write_recording(
    out: str,
    grid: OccupancyGrid,
    waypoints: Sequence[Waypoint],
    episodes: Iterator[tuple[str, list[Decision]]],
    spawn: bool = False,
) -> int:
    """Write the .rrd (under a temporary name, renamed when complete); returns the episodes written."""
    rr = check_recording(out)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    partial = out + ".partial"
    rec = rr.RecordingStream("jaxnav", recording_id=os.path.basename(out))
    rec.save(partial)
    log_world(rec, grid, waypoints)
    names = [w.name for w in waypoints]
    n = 0
    for episode, decisions in episodes:
        log_episode(rec, episode, decisions, names)
        n += 1
    rec.flush()
    rec.disconnect()
    os.replace(partial, out)
    if spawn:  # the viewer, opening the file, where there is a display
        subprocess.Popen([sys.executable, "-m", "rerun", out])
    return n


def view(
    source: str,
    out: str,
    scene: str | None = None,
    map_yaml: str | None = None,
    agent: str = "policy",
    max_episodes: int | None = None,
    spawn: bool = False,
) -> int:
    """`jaxnav view`: a dataset folder, or an evaluation's .episodes.jsonl, as the recording `out`.

    The map is --map's, else --scene's, else the dataset's (or the evaluation report's) scene."""

    if max_episodes is not None and max_episodes < 1:
        raise ArgumentError(f"--episodes must be a positive integer, got {max_episodes}")
    check_recording(out)  # before any episode is read or replayed
    if os.path.isdir(source):

        dataset = read_dataset(source)
        dataset.episodes = dataset.episodes[:max_episodes]
        grid = _grid(map_yaml, scene or dataset.scene, source)
        waypoints = [Waypoint(o.name, o.pose) for o in dataset.options]
        return write_recording(out, grid, waypoints, dataset_decisions(dataset, grid), spawn)
    if not os.path.isfile(source):
        raise ViewError(f"{source}: no such dataset folder or evaluation file")
    if not source.endswith(".jsonl"):
        raise ViewError(f"{source}: expected a dataset folder or an evaluation's .episodes.jsonl")

    records = read_eval_episodes(source, agent)[:max_episodes]
    name = scene or eval_scene(source)
    if name is None:
        raise ViewError(f"{source}: no report beside it names the scene; pass --scene")
    try:
        env = make_env(load_scene(name))
    except FileNotFoundError as e:
        raise ViewError(f"--scene: {e}") from e
    grid = OccupancyGrid.from_yaml(map_yaml) if map_yaml else env.scene.grid
    waypoints = [Waypoint(w.name, tuple(w.pose)) for w in env.scene.waypoints]
    episodes = ((f"{agent}-seed{r['seed']}", replay_decisions(env, r)) for r in records)
    return write_recording(out, grid, waypoints, episodes, spawn)


def _grid(map_yaml: str | None, scene: str, source: str) -> OccupancyGrid:

    if map_yaml:
        return OccupancyGrid.from_yaml(map_yaml)
    try:
        return load_scene(scene).grid
    except FileNotFoundError as e:
        raise ViewError(
            f"{source}: its scene {scene!r} is not a built-in scene or a folder here; pass --map MAP.yaml or --scene"
        ) from e
