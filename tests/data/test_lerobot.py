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


def test_export_matches_the_dataset(virtual_dataset_folder, tmp_path):
    out = export_lerobot(virtual_dataset_folder, str(tmp_path / "lerobot"))
    dataset = read_dataset(virtual_dataset_folder)
    info = json.load(open(os.path.join(out, "meta", "info.json")))
    frames = sum(len(ep.actions) for ep in dataset.episodes)
    assert info["codebase_version"] == "v2.1" and info["total_episodes"] == len(dataset.episodes)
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
        np.testing.assert_allclose(np.ravel(stats[e]["stats"]["observation.image"]["mean"]), pixels.mean((0, 1, 2)))
        np.testing.assert_allclose(stats[e]["stats"]["observation.state"]["max"], ep.poses.max(0))
        index += len(rows)
    options = json.load(open(os.path.join(out, "meta", "options.json")))
    assert [o["name"] for o in options["options"]] == [o.name for o in dataset.options]
    assert options["eos"] == len(dataset.options)
    first = os.path.join(out, "meta", options["options"][0]["image"])
    np.testing.assert_array_equal(np.asarray(Image.open(first)), np.asarray(dataset.options[0].image()))
    with pytest.raises(FileExistsError):
        export_lerobot(virtual_dataset_folder, out)
    assert not os.path.exists(out + ".partial")
