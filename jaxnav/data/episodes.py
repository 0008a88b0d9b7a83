"""Demonstration datasets on disk: collected by the expert in closed loop, read back with validation.

    <root>/manifest.json                    {"format": "jaxnav-episodes", "version": 1, "scene": ..., "episodes": N}
    <root>/vocabulary/options.json          [{"name", "description", "pose": [x, y, yaw], "image": "option_00.png"}]
    <root>/vocabulary/option_00.png ...     the state image taken at each waypoint
    <root>/episodes/000000/episode.json     {"id", "seed", "prompt", "template", "actions": [...], "poses": [...],
                                             "captions": [...], "states": ["state_00.png", ...], "hidden": {...},
                                             "success": bool}
    <root>/episodes/000000/state_00.png ... one 224x224 RGB state image before each action

actions[t] is the option chosen at state t (len(options) = EOS, the last action); poses[t] is where
state t was taken; captions[t], optional (a folder collected before them, an imported bag), what the
simulator saw in it (jaxnav.sim.captions). Every episode folder is written under a temporary name
and renamed when complete, so a killed collection resumes where it stopped without duplicating or
half-written episodes.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import shutil
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from PIL import Image
from tqdm.auto import tqdm

from jaxnav.atomic import write_json
from jaxnav.errors import FileError, positive_int
from jaxnav.sim.authoring import scene_problems
from jaxnav.sim.env import make_env
from jaxnav.workers import die_with_parent

FORMAT, VERSION = "jaxnav-episodes", 1


class DatasetError(FileError):
    """A dataset file that is missing or malformed; the message names the file and the field."""


@dataclasses.dataclass(frozen=True)
class OptionRecord:
    name: str
    description: str
    pose: tuple[float, float, float]
    image_path: str

    def image(self) -> Image.Image:
        return Image.open(self.image_path).convert("RGB")


@dataclasses.dataclass(frozen=True)
class EpisodeRecord:
    id: int
    seed: int
    prompt: str
    template: str
    actions: tuple[int, ...]
    poses: np.ndarray  # [T, 3]
    state_paths: tuple[str, ...]
    hidden: dict[str, Any]
    success: bool
    captions: tuple[str, ...] = ()  # per state: what the simulator saw in it ("" none); a bag has none

    def image(self, t: int) -> Image.Image:
        """The state image before action t."""
        return Image.open(self.state_paths[t]).convert("RGB")

    def images(self) -> list[Image.Image]:
        return [self.image(t) for t in range(len(self.state_paths))]


@dataclasses.dataclass
class Dataset:
    root: str
    scene: str
    options: list[OptionRecord]
    episodes: list[EpisodeRecord]


def _read_json(path: str) -> Any:
    if not os.path.isfile(path):
        raise DatasetError(f"{path}: missing")
    try:
        with open(path) as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: not valid JSON ({e})") from e


def _field(doc: dict, key: str, kind, path: str):
    if not isinstance(doc, dict) or key not in doc:
        raise DatasetError(f"{path}: missing field {key!r}")
    value = doc[key]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise DatasetError(f"{path}: field {key!r} should be {getattr(kind, '__name__', kind)}, got {value!r}")
    return value


def _poses(value: list, key: str, path: str) -> np.ndarray:
    """[T, 3] finite float poses (x, y, yaw) from a JSON list of lists, or a DatasetError naming the field."""

    def is_pose(p: Any) -> bool:
        return isinstance(p, list) and len(p) == 3 and all(type(v) in (int, float) and np.isfinite(v) for v in p)

    if not all(is_pose(p) for p in value):
        raise DatasetError(f"{path}: field {key!r} must be finite [x, y, yaw] poses, got {value}")
    return np.asarray(value, np.float64).reshape(len(value), 3)


def _save_png(path: str, image: np.ndarray) -> None:
    Image.fromarray(image).save(path, format="PNG")


def write_vocabulary(root: str, options: Sequence[Any]) -> None:
    folder = os.path.join(root, "vocabulary")
    os.makedirs(folder, exist_ok=True)
    docs = []
    for i, o in enumerate(options):
        name = f"option_{i:02d}.png"
        _save_png(os.path.join(folder, name), o.image)
        docs.append({"name": o.name, "description": o.description, "pose": list(map(float, o.pose)), "image": name})
    write_json(os.path.join(folder, "options.json"), docs)


def write_episode(root: str, record: dict[str, Any], images: Sequence[np.ndarray]) -> None:
    """Write one episode folder atomically (a temporary folder renamed into place)."""
    final = os.path.join(root, "episodes", f"{record['id']:06d}")
    tmp = final + ".partial"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    states = []
    for t, image in enumerate(images):
        states.append(f"state_{t:02d}.png")
        _save_png(os.path.join(tmp, states[-1]), image)
    write_json(os.path.join(tmp, "episode.json"), {**record, "states": states})
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)


def refuse_unready_scene(scene: Any) -> None:
    """A DatasetError naming what `jaxnav scene check` finds wrong, before any episode is collected: a
    goal in an obstacle or out of reach would be moved or missed, and the episode still stored."""

    problems = scene_problems(scene)
    if problems:
        raise DatasetError(
            f"scene {scene.name!r} is not ready to collect in ({len(problems)} problems; `jaxnav scene check` "
            f"draws them): {'; '.join(problems[:3])}"
        )


def collect(scene: str, episodes: int, out: str, seed: int = 0, progress: bool = True, workers: int = 1) -> Dataset:
    """Run the expert in closed loop for `episodes` episodes (episode i has seed seed + i), in `workers`
    processes; resumes an interrupted collection (after driving its first stored episode again to check
    that this version collects the same data). The dataset is the same for any number of workers."""

    positive_int("--episodes", episodes)
    positive_int("--workers", workers)
    env = make_env(scene)
    refuse_unready_scene(env.scene)
    os.makedirs(os.path.join(out, "episodes"), exist_ok=True)
    manifest_path = os.path.join(out, "manifest.json")
    if os.path.isfile(manifest_path):
        manifest = _read_json(manifest_path)
        if manifest.get("scene") != env.scene.name or manifest.get("seed") != seed:
            raise DatasetError(
                f"{manifest_path}: holds scene {manifest.get('scene')!r} seed {manifest.get('seed')}, "
                f"not {env.scene.name!r} seed {seed}; use another folder"
            )
    write_vocabulary(out, env.options)
    for name in os.listdir(os.path.join(out, "episodes")):
        if name.endswith(".partial"):  # left by a killed run
            shutil.rmtree(os.path.join(out, "episodes", name))
    done = {int(n) for n in os.listdir(os.path.join(out, "episodes")) if n.isdigit()}
    if done:
        check_resumable(env, out, min(done), seed)
    # The to-do list is lazy and the workers get a few episodes at a time: a huge --episodes costs
    # nothing before the disk check below refuses it.
    remaining = episodes - len({i for i in done if i < episodes})
    todo = (i for i in range(episodes) if i not in done)
    bar = tqdm(total=episodes, initial=episodes - remaining, disable=not progress, desc=f"collect {env.scene.name}")
    checked = False

    def written(i: int) -> None:  # after each episode: the bar, and once, the disk check
        nonlocal checked
        bar.update(1)
        if not checked:
            refuse_unfit_collection(out, i, remaining - 1, episodes)
            checked = True

    workers = min(workers, remaining)  # no more workers than episodes left
    if workers <= 1:  # one episode left: a worker would only add its start
        for i in todo:
            write_expert_episode(env, out, i, seed)
            written(i)
    else:
        _collect_in_pool(scene, out, seed, workers, todo, written)
    bar.close()
    write_json(
        manifest_path,
        {
            "format": FORMAT,
            "version": VERSION,
            "scene": env.scene.name,
            "seed": seed,
            "episodes": max(episodes, len(done)),
        },
    )
    return read_dataset(out)


def _collect_in_pool(scene: str, out: str, seed: int, workers: int, todo: Iterable[int], written: Any) -> None:
    """The episodes of `todo` in `workers` spawned processes (JAX and fork do not mix), at most two a
    worker in flight; `written(i)` after each, in the order they finish."""
    import concurrent.futures
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(
        workers, mp_context=context, initializer=_init_collector, initargs=(scene,)
    ) as pool:
        pending: dict[concurrent.futures.Future, int] = {}
        for i in itertools.chain(todo, [None]):
            if i is not None:
                pending[pool.submit(_collect_in_worker, i, out, seed)] = i
            if len(pending) >= 2 * workers or (i is None and pending):
                finished, _ = concurrent.futures.wait(
                    pending, return_when="ALL_COMPLETED" if i is None else concurrent.futures.FIRST_COMPLETED
                )
                for future in finished:
                    future.result()  # a worker's error, raised here
                    written(pending.pop(future))


def refuse_unfit_collection(out: str, written: int, remaining: int, episodes: int) -> None:
    """A DatasetError naming --episodes when `remaining` more episodes the size of episode `written`
    (with a 1.5x margin: episodes differ in length) would not fit on the disk holding `out`."""
    folder = os.path.join(out, "episodes", f"{written:06d}")
    size = sum(os.path.getsize(os.path.join(folder, name)) for name in os.listdir(folder))
    need, free = 1.5 * size * remaining, shutil.disk_usage(out).free
    if need > free:
        raise DatasetError(
            f"--episodes {episodes}: {remaining} more episodes of about {size / 2**10:.0f} KiB each need "
            f"{need / 2**30:.1f} GiB, but {free / 2**30:.1f} GiB is free on {out}; collect fewer (the folder "
            "resumes where it stopped)"
        )


def expert_episode(env, i: int, seed: int) -> tuple[dict[str, Any], list[np.ndarray]]:
    """Drive episode i (seed + i) with the expert: its record and its state images [224, 224, 3] uint8."""
    obs, info = env.reset(seed=seed + i)
    images, actions, poses, captions = [obs["image"]], [], [info["pose"].tolist()], [info["caption"]]
    while True:
        action = info["expert_action"]
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(int(action))
        if terminated or truncated:
            break
        images.append(obs["image"])
        poses.append(info["pose"].tolist())
        captions.append(info["caption"])
    record = {
        "id": i,
        "seed": seed + i,
        "prompt": env.task.prompt,
        "template": env.task.template,
        "actions": actions,
        "poses": poses,
        "captions": captions,
        "hidden": info["hidden"],
        "success": bool(info["success"]),
    }
    return record, images


def write_expert_episode(env, out: str, i: int, seed: int) -> None:
    """Drive episode i (seed + i) with the expert and write its folder."""
    write_episode(out, *expert_episode(env, i, seed))


def check_resumable(env, out: str, i: int, seed: int) -> None:
    """Drive stored episode i again and raise DatasetError unless it comes out as stored: a folder
    collected by another version of the expert, simulator or scene must not be extended with this one."""
    folder = os.path.join(out, "episodes", f"{i:06d}")
    stored = _read_json(os.path.join(folder, "episode.json"))
    record, images = expert_episode(env, i, seed)
    # Captions are optional (a folder collected before them has none): compared only where stored.
    differ = [k for k, v in record.items() if stored.get(k) != v and (k != "captions" or k in stored)]
    names = stored.get("states", [])
    if len(names) != len(images) or any(
        not np.array_equal(np.asarray(Image.open(os.path.join(folder, n)).convert("RGB")), image)
        for n, image in zip(names, images, strict=True)
    ):
        differ.append("state images")
    if differ:
        raise DatasetError(
            f"{out}: episode {i} as stored differs from what the expert drives now ({', '.join(differ)}): the "
            "folder was collected by another version of jaxnav or of the scene; collect into a new folder"
        )


_COLLECTOR: dict[str, Any] = {}


def _init_collector(scene: str) -> None:

    die_with_parent()  # a killed collection must not leave workers writing into its folder

    _COLLECTOR["env"] = make_env(scene)


def _collect_in_worker(i: int, out: str, seed: int) -> None:
    write_expert_episode(_COLLECTOR["env"], out, i, seed)


def _captions(doc: dict, n: int, path: str) -> tuple[str, ...]:
    """The optional field 'captions': one string per state, or none at all."""
    captions = doc.get("captions", [])
    if captions and (len(captions) != n or any(not isinstance(c, str) for c in captions)):
        raise DatasetError(f"{path}: field 'captions' must be one string per state ({n}), got {captions!r}")
    return tuple(captions)


def read_dataset(root: str) -> Dataset:
    """Read and validate a dataset folder; a bad file raises DatasetError naming it and the field."""
    manifest_path = os.path.join(root, "manifest.json")
    manifest = _read_json(manifest_path)
    if _field(manifest, "format", str, manifest_path) != FORMAT:
        raise DatasetError(f"{manifest_path}: field 'format' should be {FORMAT!r}, got {manifest['format']!r}")
    if _field(manifest, "version", int, manifest_path) > VERSION:
        raise DatasetError(f"{manifest_path}: version {manifest['version']} is newer than this reader ({VERSION})")
    scene = _field(manifest, "scene", str, manifest_path)
    n = _field(manifest, "episodes", int, manifest_path)

    vocab_path = os.path.join(root, "vocabulary", "options.json")
    docs = _read_json(vocab_path)
    if not isinstance(docs, list) or not docs:
        raise DatasetError(f"{vocab_path}: should be a non-empty list of options")
    options = []
    for i, d in enumerate(docs):
        where = f"{vocab_path}[{i}]"
        pose = _poses([_field(d, "pose", list, where)], "pose", where)[0]
        image = os.path.join(root, "vocabulary", _field(d, "image", str, where))
        if not os.path.isfile(image):
            raise DatasetError(f"{where}: field 'image' names a missing file {image}")
        options.append(
            OptionRecord(_field(d, "name", str, where), _field(d, "description", str, where), tuple(pose), image)
        )
    eos = len(options)
    episodes = []
    for i in range(n):
        folder = os.path.join(root, "episodes", f"{i:06d}")
        path = os.path.join(folder, "episode.json")
        doc = _read_json(path)
        actions = _field(doc, "actions", list, path)
        states = _field(doc, "states", list, path)
        poses = _field(doc, "poses", list, path)
        if not actions or any(type(a) is not int or not 0 <= a <= eos for a in actions):
            raise DatasetError(f"{path}: field 'actions' must be option ids in 0..{eos} (EOS = {eos}), got {actions}")
        if eos in actions[:-1]:
            raise DatasetError(f"{path}: field 'actions' has EOS ({eos}) before the last step: {actions}")
        if len(states) != len(actions) or len(poses) != len(actions):
            raise DatasetError(f"{path}: {len(states)} states and {len(poses)} poses for {len(actions)} actions")
        if any(not isinstance(s, str) for s in states):
            raise DatasetError(f"{path}: field 'states' must be file names, got {states}")
        paths = tuple(os.path.join(folder, s) for s in states)
        missing = [p for p in paths if not os.path.isfile(p)]
        if missing:
            raise DatasetError(f"{path}: field 'states' names missing files {missing}")
        episodes.append(
            EpisodeRecord(
                _field(doc, "id", int, path),
                _field(doc, "seed", int, path),
                _field(doc, "prompt", str, path),
                _field(doc, "template", str, path),
                tuple(actions),
                _poses(poses, "poses", path),
                paths,
                _field(doc, "hidden", dict, path),
                _field(doc, "success", bool, path),
                _captions(doc, len(states), path),
            )
        )
    return Dataset(root, scene, options, episodes)
