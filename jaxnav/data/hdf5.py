"""The paper's own HDF5 recordings become a dataset (the optional extra `jaxnav[hdf5]`), so users of
the original code bring their episodes over.

    FILE.h5
      states/data_<i>    uint8 [T, H, W, 3]   the camera frame before each decision (resized to 112 x 224)
      maps/data_<i>      [T, 112, 224, C] or [T, C, 112, 224], C >= 2: the LIDAR map panel; channel 0 the
                         occupancy (the seed's occupancy / 100), channel 1 the pose arrow, channel 2 (if
                         any) the scan; floats in [0, 1] or uint8
      pose/data_<i>      [T, 4] x, y, qz, qw (or [T, 3] x, y, yaw): where each state was taken
      actions/data_<i>   [T - 1, 4|3] the goal pose sent after each state but the last (a T-th row, the
                         final state's, is ignored), or int [T] option ids ending in EOS (= K)
      costmaps/...       ignored
    tasks.txt            line i: the prompt of episode i
    mapinfo.json         {"resolution", "origin"}: checked and listed among the sources (the panels are drawn)

Goal poses become option ids as the bag importer does (both tolerances, `MatchConfig`); the seed
matched with a cosine >= 0.999 between pose vectors, which cannot tell near poses apart by distance.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from typing import Any, ClassVar

import numpy as np

from jaxnav.data.episodes import DatasetError
from jaxnav.data.importing import (
    MATCH_ALIASES,
    ImportedEpisode,
    ImportReport,
    MatchConfig,
    finish_import,
    match_waypoint,
    read_vocabulary,
)
from jaxnav.sim.world import PANEL, stack_state_image

GROUPS = ("states", "maps", "pose", "actions")


@dataclasses.dataclass(frozen=True)
class Hdf5ImportConfig:
    match: MatchConfig = MatchConfig()
    keep_unmatched: bool = False  # keep an episode with a goal that matches no waypoint (dropping that goal)
    tasks: str = ""  # tasks.txt; by default beside the file
    mapinfo: str = ""  # mapinfo.json; by default beside the file, optional

    # `jaxnav import-hdf5`'s short flags
    ALIASES: ClassVar[dict[str, str]] = MATCH_ALIASES


def _episode_ids(f: Any, path: str) -> list[int]:
    for g in GROUPS:
        if g not in f:
            raise DatasetError(f"{path}: no group {g!r} (the file has {sorted(f.keys())})")
    ids = {g: sorted(int(m.group(1)) for k in f[g] if (m := re.fullmatch(r"data_(\d+)", k))) for g in GROUPS}
    if not ids["states"]:
        raise DatasetError(f"{path}: group 'states' holds no data_<i> dataset")
    for g in GROUPS[1:]:
        if ids[g] != ids["states"]:
            raise DatasetError(f"{path}: group {g!r} has episodes {ids[g]}, 'states' has {ids['states']}")
    return ids["states"]


def _unit_to_uint8(a: np.ndarray) -> np.ndarray:
    if a.dtype == np.uint8:
        return a
    return np.round(np.clip(np.nan_to_num(a.astype(np.float64)), 0.0, 1.0) * 255).astype(np.uint8)


def _panel(maps: np.ndarray, where: str) -> np.ndarray:
    """[T, 112, 224, 3] uint8 in our colours from the seed's panels (channels first or last)."""
    if maps.ndim == 4 and maps.shape[1] in (2, 3) and maps.shape[2:] == PANEL:
        maps = np.moveaxis(maps, 1, -1)
    if maps.ndim != 4 or maps.shape[1:3] != PANEL or maps.shape[3] not in (2, 3):
        raise DatasetError(f"{where}: map panels must be [T, 112, 224, 2|3] or [T, 2|3, 112, 224], got {maps.shape}")
    out = np.zeros((*maps.shape[:3], 3), np.uint8)
    out[..., : maps.shape[3]] = _unit_to_uint8(maps)
    return out


def _poses(a: np.ndarray, where: str) -> np.ndarray:
    """[N, 3] x, y, yaw from [N, 4] x, y, qz, qw or [N, 3]."""
    a = np.asarray(a, np.float64)
    if a.ndim != 2 or a.shape[1] not in (3, 4) or not np.isfinite(a).all():
        raise DatasetError(f"{where}: must be finite [N, 4] (x, y, qz, qw) or [N, 3] (x, y, yaw), got {a.shape}")
    if a.shape[1] == 3:
        return a
    return np.stack([a[:, 0], a[:, 1], 2 * np.arctan2(a[:, 2], a[:, 3])], -1)


def _episode(f: Any, i: int, prompt: str, entries, config: Hdf5ImportConfig, path: str):
    """One episode and its unmatched goals."""
    where = f"{path}: episode data_{i}"
    states = np.asarray(f["states"][f"data_{i}"])
    maps = np.asarray(f["maps"][f"data_{i}"])
    pose = _poses(f["pose"][f"data_{i}"], f"{where} pose")
    actions = np.asarray(f["actions"][f"data_{i}"])
    t = len(states)
    if states.ndim != 4 or states.shape[-1] != 3 or states.dtype != np.uint8:
        raise DatasetError(
            f"{where}: states must be uint8 [T, H, W, 3] camera frames, got {states.dtype} {states.shape}"
        )
    panels = _panel(maps, f"{where} maps")
    if len(panels) != t or len(pose) != t:
        raise DatasetError(f"{where}: {t} states, {len(panels)} map panels and {len(pose)} poses should be equal")
    eos = len(entries)
    bad: list[str] = []
    if np.issubdtype(actions.dtype, np.integer):
        ids = actions.reshape(-1).tolist()
        if len(ids) != t or ids[-1] != eos or not all(0 <= a < eos for a in ids[:-1]):
            raise DatasetError(f"{where}: integer actions must be {t} option ids in 0..{eos - 1} ending in EOS = {eos}")
        keep = list(range(t))
    else:
        if len(actions) not in (t - 1, t):
            raise DatasetError(f"{where}: {len(actions)} goal poses for {t} states (need {t - 1}, or {t})")
        goals = _poses(actions[: t - 1], f"{where} actions") if t > 1 else np.zeros((0, 3))
        ids, keep = [], []
        for k, goal in enumerate(goals):
            action = match_waypoint(goal, entries, config.match)
            if action is None:
                bad.append(f"step {k}: goal {[round(float(v), 3) for v in goal]} matches no waypoint")
                continue
            ids.append(action)
            keep.append(k)
        ids.append(eos)
        keep.append(t - 1)
    images = [stack_state_image(states[k], panels[k]) for k in keep]
    poses = [[float(v) for v in pose[k]] for k in keep]
    return ImportedEpisode(prompt, ids, poses, images, {"file": os.path.basename(path), "episode": i}), bad


def import_hdf5(path: str, waypoints: str, out: str, config: Hdf5ImportConfig = Hdf5ImportConfig()) -> ImportReport:
    """Read the seed's HDF5 file (and tasks.txt, mapinfo.json beside it), write the dataset to out."""
    import h5py

    if not os.path.isfile(path):
        raise DatasetError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise DatasetError(f"{path}: not an HDF5 file (the paper's recordings are HDF5: data_<i> groups)")
    tasks = config.tasks or os.path.join(os.path.dirname(os.path.abspath(path)), "tasks.txt")
    if not os.path.isfile(tasks):
        raise DatasetError(f"{tasks}: missing (one prompt per line, line i for episode data_i)")
    with open(tasks) as fh:
        prompts = [line.strip() for line in fh if line.strip()]
    scene, entries = read_vocabulary(waypoints)
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DatasetError(f"{path}: not a readable HDF5 file ({e})") from e
    with f:
        ids = _episode_ids(f, path)
        if max(ids) >= len(prompts):
            raise DatasetError(f"{tasks}: {len(prompts)} prompts, but the file has episode data_{max(ids)}")
        candidates = [_episode(f, i, prompts[i], entries, config, path) for i in ids]
    files = [path, tasks]
    mapinfo = config.mapinfo or os.path.join(os.path.dirname(os.path.abspath(path)), "mapinfo.json")
    if os.path.isfile(mapinfo):
        with open(mapinfo) as fh:
            info = json.load(fh)
        if not math.isfinite(float(info.get("resolution", math.nan))):
            raise DatasetError(f"{mapinfo}: field 'resolution' must be a number, got {info.get('resolution')!r}")
        files.append(mapinfo)
    return finish_import(
        out, waypoints, scene, entries, candidates, [], config.match, config.keep_unmatched, files, "hdf5",
        dataclasses.asdict(config),
    )  # fmt: skip
