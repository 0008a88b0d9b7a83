"""What every importer of recorded demonstrations shares: the waypoint vocabulary, matching a sent
goal to a waypoint, and writing the episodes in our dataset format (atomic per episode, resumable).

A vocabulary file is the scene file's waypoint list; a scene.yaml itself is accepted:

    waypoints:
      - {name: fridge, description: position facing the fridge, pose: [1.3, 6.6, 1.92], label: the fridge,
         image: fridge.png}          # optional: the option's state image; else the first state taken there
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from PIL import Image

from jaxnav.atomic import read_yaml, write_json
from jaxnav.data.episodes import (
    FORMAT,
    VERSION,
    Dataset,
    DatasetError,
    _read_json,
    read_dataset,
    write_episode,
    write_vocabulary,
)
from jaxnav.settings import check_number
from jaxnav.sim.env import Option


@dataclasses.dataclass(frozen=True)
class VocabularyEntry:
    """One annotated waypoint of a vocabulary file; `image` is a path or "" (taken from the recording)."""

    name: str
    description: str
    pose: tuple[float, float, float]
    label: str = ""
    image: str = ""


@dataclasses.dataclass(frozen=True)
class MatchConfig:
    """When a sent goal (or a state's pose) counts as a waypoint: both tolerances must hold."""

    position_tolerance: float = 0.3  # metres
    yaw_tolerance: float = 0.5  # radians

    def __post_init__(self) -> None:
        check_number(self, "position_tolerance", above=0)
        check_number(self, "yaw_tolerance", above=0)


# The short flags of MatchConfig's fields inside an import's config (--position-tolerance, ...).
MATCH_ALIASES = {"position_tolerance": "match.position_tolerance", "yaw_tolerance": "match.yaw_tolerance"}


@dataclasses.dataclass
class ImportedEpisode:
    """An episode read from a recording: a state image before each action, the last action EOS."""

    prompt: str
    actions: list[int]
    poses: list[list[float]]  # [T, 3] where each state was taken
    images: list[np.ndarray]  # T x uint8 [224, 224, 3]
    source: dict[str, Any]  # where in the recording it came from (file, times)


@dataclasses.dataclass
class ImportReport:
    """What an import found: the episodes written and everything it skipped or merged, with times."""

    dataset: Dataset
    episodes: int
    skipped: list[str]  # one line per skipped episode, naming why
    unmatched_goals: list[str]  # time and pose of each goal that matched no waypoint
    merged_goals: int = 0  # a goal repeated for the waypoint just sent (a double click) is one decision
    ignored_goals: int = 0  # goals before the first prompt

    def summary(self) -> str:
        lines = [f"{self.episodes} episodes written to {self.dataset.root}"]
        if self.skipped:
            lines.append(f"{len(self.skipped)} episodes skipped:")
            lines += [f"  {s}" for s in self.skipped]
        if self.unmatched_goals:
            lines.append(f"{len(self.unmatched_goals)} goals matched no waypoint:")
            lines += [f"  {s}" for s in self.unmatched_goals]
        if self.merged_goals:
            lines.append(f"{self.merged_goals} repeated goals merged into the one before")
        if self.ignored_goals:
            lines.append(f"{self.ignored_goals} goals before the first prompt ignored")
        return "\n".join(lines)


def read_vocabulary(path: str) -> tuple[str, list[VocabularyEntry]]:
    """(name, entries) from a WAYPOINTS.yaml or scene.yaml (or a scene folder); errors name the entry."""
    doc, path = read_yaml(path, DatasetError, "waypoints file", "scene.yaml")
    if not isinstance(doc, dict) or not isinstance(doc.get("waypoints"), list) or not doc["waypoints"]:
        raise DatasetError(f"{path}: needs a non-empty list 'waypoints'")
    folder = os.path.dirname(os.path.abspath(path))
    entries = []
    for i, w in enumerate(doc["waypoints"]):
        where = f"{path}: waypoints[{i}]"
        if not isinstance(w, dict):
            raise DatasetError(f"{where}: should be a mapping, got {w!r}")
        for key in ("name", "description"):
            if not isinstance(w.get(key), str) or not w[key]:
                raise DatasetError(f"{where}: field {key!r} must be a non-empty string, got {w.get(key)!r}")
        pose = w.get("pose")
        if not (isinstance(pose, list) and len(pose) == 3 and all(_finite_number(v) for v in pose)):
            raise DatasetError(f"{where}: field 'pose' must be finite [x, y, yaw], got {pose!r}")
        image = w.get("image", "")
        if image:
            image = os.path.join(folder, image)
            if not os.path.isfile(image):
                raise DatasetError(f"{where}: field 'image' names a missing file {image}")
        entries.append(VocabularyEntry(w["name"], w["description"], tuple(map(float, pose)), w.get("label", ""), image))
    names = [e.name for e in entries]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise DatasetError(f"{path}: waypoint names must be unique, repeated: {repeated}")
    return str(doc.get("name") or os.path.splitext(os.path.basename(path))[0]), entries


def _finite_number(v: Any) -> bool:
    return type(v) in (int, float) and math.isfinite(v)


def angle_difference(a: float, b: float) -> float:
    """|a - b| wrapped to [0, pi]."""
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def match_waypoint(pose: Sequence[float], entries: Sequence[VocabularyEntry], config: MatchConfig) -> int | None:
    """The nearest waypoint within both tolerances of pose (x, y, yaw), or None."""
    best, best_d = None, math.inf
    for i, e in enumerate(entries):
        d = math.hypot(pose[0] - e.pose[0], pose[1] - e.pose[1])
        if (
            d <= config.position_tolerance
            and angle_difference(pose[2], e.pose[2]) <= config.yaw_tolerance
            and d < best_d
        ):
            best, best_d = i, d
    return best


def option_images(
    entries: Sequence[VocabularyEntry], episodes: Sequence[ImportedEpisode], config: MatchConfig
) -> list[np.ndarray]:
    """Each waypoint's state image: the file its entry names, else the first state taken at its pose."""
    images = []
    for i, e in enumerate(entries):
        if e.image:
            images.append(np.asarray(Image.open(e.image).convert("RGB").resize((224, 224), Image.BILINEAR)))
            continue
        found = next(
            (ep.images[t] for ep in episodes for t, p in enumerate(ep.poses) if match_waypoint(p, [e], config) == 0),
            None,
        )
        if found is None:
            raise DatasetError(
                f"waypoint {e.name!r} (index {i}): no state of the recording was taken at its pose "
                f"{list(e.pose)} and its entry names no 'image' (add one, or record a visit there)"
            )
        images.append(found)
    return images


def source_fingerprint(paths: Sequence[str], settings: dict[str, Any] | None = None) -> str:
    """Names, sizes and modification times of the source files, and the import's settings: a resumed
    import must read the same files the same way."""
    h = hashlib.sha256(json.dumps(settings or {}, sort_keys=True, default=str).encode())
    for p in paths:
        st = os.stat(p) if os.path.isfile(p) else None
        files = [p] if st else sorted(os.path.join(r, f) for r, _, fs in os.walk(p) for f in fs)
        for f in files:
            s = os.stat(f)
            h.update(f"{os.path.abspath(f)}:{s.st_size}:{int(s.st_mtime)};".encode())
    return h.hexdigest()[:16]


def write_imported(
    out: str,
    scene: str,
    entries: Sequence[VocabularyEntry],
    images: Sequence[np.ndarray],
    episodes: Sequence[ImportedEpisode],
    source: dict[str, Any],
) -> Dataset:
    """Write a dataset: the vocabulary, then each episode atomically, then the manifest. Episodes
    already written by an earlier (killed) run over the same source are kept, not rewritten."""
    manifest_path = os.path.join(out, "manifest.json")
    if os.path.isfile(manifest_path):
        old = _read_json(manifest_path).get("source", {})
        if old.get("fingerprint") != source.get("fingerprint"):
            raise DatasetError(
                f"{manifest_path}: holds an import of other files or settings ({old.get('files')}, "
                f"settings {old.get('settings')}); use another folder"
            )
    elif os.path.isdir(os.path.join(out, "episodes")) and any(
        name[:6].isdigit() for name in os.listdir(os.path.join(out, "episodes"))
    ):  # a folder is one dataset of one origin, even one a killed collection left without a manifest
        raise DatasetError(f"{out}: holds episodes of another dataset (no manifest.json); use another folder")
    os.makedirs(os.path.join(out, "episodes"), exist_ok=True)
    for name in os.listdir(os.path.join(out, "episodes")):
        if name.endswith(".partial"):  # left by a killed run
            shutil.rmtree(os.path.join(out, "episodes", name))
    manifest = {"format": FORMAT, "version": VERSION, "scene": scene, "episodes": 0, "source": source}
    write_json(manifest_path, manifest)  # claims the folder for this source before any episode is written
    write_vocabulary(out, [Option(e.name, e.description, e.pose, im) for e, im in zip(entries, images, strict=True)])
    for i, ep in enumerate(episodes):
        if os.path.isfile(os.path.join(out, "episodes", f"{i:06d}", "episode.json")):
            continue
        record = {
            "id": i,
            "seed": -1,  # recorded, not simulated
            "prompt": ep.prompt,
            "template": "recorded",
            "actions": ep.actions,
            "poses": ep.poses,
            "hidden": {"source": ep.source},
            "success": True,  # a demonstration, taken as the operator's intent
        }
        write_episode(out, record, ep.images)
    write_json(manifest_path, {**manifest, "episodes": len(episodes)})
    return read_dataset(out)


def finish_import(
    out: str,
    vocabulary: str,
    scene: str,
    entries: Sequence[VocabularyEntry],
    candidates: Sequence[tuple[ImportedEpisode, list[str]]],
    skipped: list[str],
    match: MatchConfig,
    keep_unmatched: bool,
    source_files: Sequence[str],
    kind: str,
    settings: dict[str, Any] | None = None,
) -> ImportReport:
    """Keep or skip the episodes with unmatched goals, take the option images, write the dataset.

    vocabulary: the file `scene, entries` were read from (`read_vocabulary`); candidates: each episode
    with its unmatched goals (already left out of its actions); settings: the import's configuration
    (topics, tolerances, ...), part of the fingerprint a rerun into the same folder must match."""
    episodes, unmatched = [], []
    for episode, bad in candidates:
        unmatched += [f"{episode.prompt!r}: {b}" for b in bad]
        if bad and not keep_unmatched:
            skipped.append(f"{episode.prompt!r} ({episode.source}): {len(bad)} goals matched no waypoint")
        else:
            episodes.append(episode)
    if not episodes:
        raise DatasetError(f"{', '.join(source_files)}: every episode was skipped:\n" + "\n".join(skipped))
    for line in skipped:
        warnings.warn(f"import: skipped {line}", stacklevel=3)
    images = option_images(entries, episodes, match)
    source = {
        "kind": kind,
        "files": [os.path.abspath(f) for f in source_files],
        "settings": json.loads(json.dumps(settings or {}, default=str)),
        "fingerprint": source_fingerprint([*source_files, vocabulary], settings),
    }
    dataset = write_imported(out, scene, entries, images, episodes, source)
    return ImportReport(dataset, len(episodes), skipped, unmatched)
