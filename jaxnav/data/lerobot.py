"""Export a dataset in the LeRobot dataset layout (codebase v2.1: parquet per episode, images inside
it, meta/*.json[l]) to share it with that ecosystem; the optional extra `jaxnav[lerobot]` (pyarrow).

    OUT/meta/info.json               fps, features, counts, data_path
    OUT/meta/tasks.jsonl             {"task_index", "task"}: the distinct prompts
    OUT/meta/episodes.jsonl          {"episode_index", "tasks", "length"}
    OUT/meta/episodes_stats.jsonl    per-episode min / max / mean / std / count of each feature
    OUT/meta/options.json            our vocabulary (name, description, pose, image), which `action` indexes
    OUT/meta/options/option_00.png   each option's state image
    OUT/data/chunk-000/episode_000000.parquet
        observation.image  {bytes: PNG, path}   the state image before the decision
        observation.state  float32 [3]          the pose (x, y, yaw) where it was taken
        action             int64 [1]            the option chosen (len(options) = EOS)
        timestamp, frame_index, episode_index, index, task_index, next.done

A frame is a decision, not a clock tick: the timestamps count decisions at the stated fps (1).
LeRobot converts v2.1 to its newer v3.0 layout with its own script.
"""

from __future__ import annotations

import io
import json
import os
import shutil
from typing import Any

import numpy as np
from PIL import Image

from jaxnav.atomic import write_json, write_text
from jaxnav.data.episodes import read_dataset
from jaxnav.errors import positive_int

CHUNK = 1000  # episodes per chunk folder, LeRobot's default


def _png(image: Image.Image) -> bytes:
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return buf.getvalue()


def _stats(values: np.ndarray, axis: tuple[int, ...], keepdims: bool = False) -> dict[str, list]:
    v = values.astype(np.float64)
    return {
        "min": np.min(v, axis=axis, keepdims=keepdims).tolist(),
        "max": np.max(v, axis=axis, keepdims=keepdims).tolist(),
        "mean": np.mean(v, axis=axis, keepdims=keepdims).tolist(),
        "std": np.std(v, axis=axis, keepdims=keepdims).tolist(),
        "count": [int(values.shape[0])],
    }


def export_lerobot(data: str, out: str, fps: int = 1, robot_type: str = "differential_drive") -> str:
    """Write the dataset at `data` to a new folder `out` (built beside it, renamed when complete)."""
    import pyarrow.parquet as pq

    positive_int("--fps", fps)
    if os.path.exists(out):
        raise FileExistsError(f"{out} exists; export writes a new folder")
    dataset = read_dataset(data)
    tmp = f"{out}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(os.path.join(tmp, "meta", "options"))
    tasks = list(dict.fromkeys(ep.prompt for ep in dataset.episodes))
    task_index = {t: i for i, t in enumerate(tasks)}
    schema = _schema()
    episodes_meta, stats_lines, index = [], [], 0
    for e, ep in enumerate(dataset.episodes):
        table, stats = _episode_table(ep, e, index, task_index[ep.prompt], fps, schema)
        path = os.path.join(tmp, "data", f"chunk-{e // CHUNK:03d}", f"episode_{e:06d}.parquet")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        pq.write_table(table, path)
        episodes_meta.append({"episode_index": e, "tasks": [ep.prompt], "length": table.num_rows})
        stats_lines.append({"episode_index": e, "stats": stats})
        index += table.num_rows

    options = []
    for k, o in enumerate(dataset.options):
        name = f"option_{k:02d}.png"
        o.image().save(os.path.join(tmp, "meta", "options", name))
        options.append({"index": k, "name": o.name, "description": o.description, "pose": list(o.pose),
                        "image": f"options/{name}"})  # fmt: skip
    write_json(os.path.join(tmp, "meta", "options.json"), {"options": options, "eos": len(options)})
    jsonl = {
        "tasks.jsonl": [{"task_index": i, "task": t} for i, t in enumerate(tasks)],
        "episodes.jsonl": episodes_meta,
        "episodes_stats.jsonl": stats_lines,
    }
    for name, rows in jsonl.items():
        write_text(os.path.join(tmp, "meta", name), "".join(json.dumps(r) + "\n" for r in rows))
    info = _info(len(dataset.episodes), index, len(tasks), fps, robot_type)
    info["source"] = {"dataset": os.path.abspath(data), "scene": dataset.scene}
    write_json(os.path.join(tmp, "meta", "info.json"), info)
    os.replace(tmp, out)
    return out


def _schema():
    """The parquet schema of an episode file, with the metadata Hugging Face `datasets` decodes the
    columns by (the image struct as an Image feature)."""
    import pyarrow as pa

    image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    return pa.schema(
        [
            ("observation.image", image_type),
            ("observation.state", pa.list_(pa.float32(), 3)),
            ("action", pa.list_(pa.int64(), 1)),
            ("timestamp", pa.float32()),
            ("frame_index", pa.int64()),
            ("episode_index", pa.int64()),
            ("index", pa.int64()),
            ("task_index", pa.int64()),
            ("next.done", pa.bool_()),
        ],
        metadata={
            "huggingface": json.dumps(
                {
                    "info": {
                        "features": {
                            "observation.image": {"_type": "Image"},
                            "observation.state": {"feature": {"dtype": "float32", "_type": "Value"}, "length": 3,
                                                  "_type": "Sequence"},
                            "action": {"feature": {"dtype": "int64", "_type": "Value"}, "length": 1,
                                       "_type": "Sequence"},
                            **{k: {"dtype": d, "_type": "Value"} for k, d in [
                                ("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                                ("index", "int64"), ("task_index", "int64"), ("next.done", "bool")]},
                        }
                    }
                }
            )
        },
    )  # fmt: skip


def _episode_table(ep: Any, e: int, index: int, task: int, fps: int, schema: Any) -> tuple[Any, dict[str, Any]]:
    """Episode `e`'s rows (frames numbered from the dataset-wide `index`) and LeRobot's per-episode stats."""
    import pyarrow as pa

    images = ep.images()
    n = len(images)
    pixels = np.stack([np.asarray(im) for im in images]).astype(np.float32) / 255.0  # [T, H, W, 3]
    columns = {
        "observation.image": [{"bytes": _png(im), "path": None} for im in images],
        "observation.state": ep.poses.astype(np.float32).tolist(),
        "action": [[int(a)] for a in ep.actions],
        "timestamp": (np.arange(n) / fps).astype(np.float32),
        "frame_index": np.arange(n),
        "episode_index": np.full(n, e),
        "index": index + np.arange(n),
        "task_index": np.full(n, task),
        "next.done": np.arange(n) == n - 1,
    }
    image_stats = _stats(np.moveaxis(pixels, -1, 1), axis=(0, 2, 3), keepdims=True)  # [3, 1, 1] per channel
    image_stats = {k: (v[0] if k != "count" else v) for k, v in image_stats.items()}
    frame = np.arange(n)[:, None]
    stats = {
        "observation.image": image_stats,
        "observation.state": _stats(ep.poses, axis=(0,)),
        "action": _stats(np.asarray(ep.actions)[:, None], axis=(0,)),
        "timestamp": _stats(frame / fps, axis=(0,)),
        "frame_index": _stats(frame, axis=(0,)),
        "episode_index": _stats(np.full((n, 1), e), axis=(0,)),
        "index": _stats(index + frame, axis=(0,)),
        "task_index": _stats(np.full((n, 1), task), axis=(0,)),
    }
    return pa.table(columns, schema=schema), stats


def _info(n_episodes: int, frames: int, tasks: int, fps: int, robot_type: str) -> dict[str, Any]:
    """meta/info.json of LeRobot's v2.1 layout (the source added by the caller)."""
    return {
        "codebase_version": "v2.1",
        "robot_type": robot_type,
        "total_episodes": n_episodes,
        "total_frames": frames,
        "total_tasks": tasks,
        "total_videos": 0,
        "total_chunks": (n_episodes + CHUNK - 1) // CHUNK,
        "chunks_size": CHUNK,
        "fps": fps,
        "splits": {"train": f"0:{n_episodes}"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": None,
        "features": {
            "observation.image": {
                "dtype": "image",
                "shape": [224, 224, 3],
                "names": ["height", "width", "channel"],
            },
            "observation.state": {"dtype": "float32", "shape": [3], "names": ["x", "y", "yaw"]},
            "action": {"dtype": "int64", "shape": [1], "names": ["option"]},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
            "next.done": {"dtype": "bool", "shape": [1], "names": None},
        },
    }
