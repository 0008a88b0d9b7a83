import io
import json
import os

import numpy as np
import pytest
from PIL import Image

pq = pytest.importorskip("pyarrow.parquet")

from jaxnav.data.episodes import read_dataset  # noqa: E402
from jaxnav.data.lerobot import export_lerobot  # noqa: E402


def read_jsonl(path):
    return [json.loads(line) for line in open(path)]


def check_stats(stats, table, pixels):
    """LeRobot's per-episode statistics, recomputed with NumPy from the written columns: per feature
    dimension, and per colour channel ([3, 1, 1]) for the images on 0..1."""
    assert set(stats) == set(table.column_names) - {"next.done"}
    for name, got in stats.items():
        if name == "observation.image":
            values, axes, keep = pixels, (0, 1, 2), (3, 1, 1)
        else:
            values = np.asarray(table.column(name).to_pylist(), np.float64).reshape(table.num_rows, -1)
            axes, keep = 0, None
        for stat, reference in (("min", np.min), ("max", np.max), ("mean", np.mean), ("std", np.std)):
            expected = reference(values, axis=axes)
            expected = expected if keep is None else expected.reshape(keep)
            assert np.shape(got[stat]) == expected.shape, (name, stat)  # per dimension, never one number
            np.testing.assert_allclose(got[stat], expected, atol=1e-6)
        assert got["count"] == [table.num_rows]


def test_export_matches_the_dataset(virtual_dataset_folder, tmp_path):
    leftover = tmp_path / "lerobot.partial"  # an export that was interrupted
    leftover.mkdir()
    (leftover / "stale.parquet").write_bytes(b"")
    out = export_lerobot(virtual_dataset_folder, str(tmp_path / "lerobot"))
    assert not os.path.exists(os.path.join(out, "stale.parquet"))
    dataset = read_dataset(virtual_dataset_folder)
    info = json.load(open(os.path.join(out, "meta", "info.json")))
    frames = sum(len(ep.actions) for ep in dataset.episodes)
    assert info["codebase_version"] == "v2.1" and info["total_episodes"] == len(dataset.episodes)
    assert info["fps"] == 1 and info["robot_type"] == "differential_drive"  # one frame per decision
    assert info["total_frames"] == frames and info["splits"] == {"train": f"0:{len(dataset.episodes)}"}
    tasks = read_jsonl(os.path.join(out, "meta", "tasks.jsonl"))
    assert sorted(t["task"] for t in tasks) == sorted({ep.prompt for ep in dataset.episodes})
    episodes = read_jsonl(os.path.join(out, "meta", "episodes.jsonl"))
    assert [e["length"] for e in episodes] == [len(ep.actions) for ep in dataset.episodes]
    stats = read_jsonl(os.path.join(out, "meta", "episodes_stats.jsonl"))
    index = 0
    for e, ep in enumerate(dataset.episodes):
        path = os.path.join(out, info["data_path"].format(episode_chunk=0, episode_index=e))
        table = pq.read_table(path)
        assert set(table.column_names) == set(info["features"])
        rows = table.to_pylist()
        assert [r["action"][0] for r in rows] == list(ep.actions)
        assert [r["index"] for r in rows] == list(range(index, index + len(rows)))
        assert [r["next.done"] for r in rows] == [False] * (len(rows) - 1) + [True]
        assert tasks[rows[0]["task_index"]]["task"] == ep.prompt
        np.testing.assert_allclose([r["observation.state"] for r in rows], ep.poses, atol=1e-6)
        for t, r in enumerate(rows):
            decoded = np.asarray(Image.open(io.BytesIO(r["observation.image"]["bytes"])))
            np.testing.assert_array_equal(decoded, np.asarray(ep.image(t)))
        pixels = np.stack([np.asarray(im) for im in ep.images()]) / 255.0
        check_stats(stats[e]["stats"], table, pixels)
        index += len(rows)
    options = json.load(open(os.path.join(out, "meta", "options.json")))
    assert [o["name"] for o in options["options"]] == [o.name for o in dataset.options]
    assert options["eos"] == len(dataset.options)
    first = os.path.join(out, "meta", options["options"][0]["image"])
    np.testing.assert_array_equal(np.asarray(Image.open(first)), np.asarray(dataset.options[0].image()))
    with pytest.raises(FileExistsError, match="exists; export writes a new folder"):
        export_lerobot(virtual_dataset_folder, out)
    assert not os.path.exists(out + ".partial")


def hf_feature(arrow_type):
    """The `datasets` feature of an arrow column type (its Image, Sequence and Value rules)."""
    import pyarrow as pa

    if pa.types.is_struct(arrow_type) and {f.name for f in arrow_type} == {"bytes", "path"}:
        return {"_type": "Image"}
    if pa.types.is_fixed_size_list(arrow_type):
        return {"_type": "Sequence", "length": arrow_type.list_size, "feature": hf_feature(arrow_type.value_type)}
    return {"_type": "Value", "dtype": np.dtype(arrow_type.to_pandas_dtype()).name}


def test_feature_metadata_describes_every_column(virtual_dataset_folder, tmp_path):
    """info.json (LeRobot) and the parquet's `huggingface` metadata (datasets) against the written columns."""
    out = export_lerobot(virtual_dataset_folder, str(tmp_path / "lerobot"))
    dataset = read_dataset(virtual_dataset_folder)
    info = json.load(open(os.path.join(out, "meta", "info.json")))
    table = pq.read_table(os.path.join(out, info["data_path"].format(episode_chunk=0, episode_index=0)))
    hf = json.loads(table.schema.metadata[b"huggingface"])["info"]["features"]
    assert set(hf) == set(info["features"]) == set(table.column_names)
    first = table.slice(0, 1).to_pylist()[0]
    for field in table.schema:
        assert hf[field.name] == hf_feature(field.type), field.name
        feature = info["features"][field.name]
        if field.name == "observation.image":
            image = np.asarray(Image.open(io.BytesIO(first[field.name]["bytes"])))
            assert feature["dtype"] == "image" and feature["shape"] == list(image.shape)
        else:
            value = hf[field.name].get("feature", hf[field.name])
            assert feature["dtype"] == value["dtype"], field.name
            assert feature["shape"] == [np.size(first[field.name])], field.name
        assert feature["names"] is None or len(feature["names"]) == feature["shape"][-1], field.name
    episodes = read_jsonl(os.path.join(out, "meta", "episodes.jsonl"))
    assert episodes == [
        {"episode_index": e, "tasks": [ep.prompt], "length": len(ep.actions)} for e, ep in enumerate(dataset.episodes)
    ]
    options = json.load(open(os.path.join(out, "meta", "options.json")))["options"]
    assert [o["index"] for o in options] == list(range(len(dataset.options)))
    for o, ref in zip(options, dataset.options, strict=True):
        assert o["description"] == ref.description and o["pose"] == pytest.approx(list(ref.pose))
