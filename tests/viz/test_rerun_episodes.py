"""`jaxnav view`: the .rrd read back with Rerun's own dataframe API holds the dataset's and the replayed
evaluation's values."""

import json
import os

import numpy as np
import pytest

pytest.importorskip("rerun")
pytest.importorskip("datafusion")

from rerun.chunk import RrdReader  # noqa: E402

from jaxnav.errors import ArgumentError  # noqa: E402
from jaxnav.sim.lidar import beam_angles  # noqa: E402
from jaxnav.viz import ViewError, view  # noqa: E402


def table(path, entity, index="decision"):
    """{column: values} of one entity, rows ordered along the timeline (Rerun's dataframe API)."""
    store = RrdReader(path).stream().collect()
    rows = store.reader(index, contents=entity).to_arrow_table().to_pylist()
    return sorted(rows, key=lambda r: r[index]) if index else rows


def entities(path):
    """{entity: rows logged}, summed over the entity's chunks (a large image gets a chunk of its own)."""
    counts = {}
    for line in RrdReader(path).stream().collect().summary().splitlines():
        entity, rows = line.split()[0], int(line.split("rows=")[1].split()[0])
        counts[entity] = counts.get(entity, 0) + rows
    return counts


def image_of(row, column):
    fmt = row[f"{column}:Image:format"][0]
    return np.asarray(row[f"{column}:Image:buffer"][0], np.uint8).reshape(fmt["height"], fmt["width"], -1)


@pytest.mark.slow
def test_a_dataset_becomes_entities_per_episode_with_its_values(virtual_dataset_folder, tmp_path):
    from PIL import Image

    from jaxnav.data.episodes import read_dataset
    from jaxnav.sim import make_env

    out = str(tmp_path / "data.rrd")
    assert view(virtual_dataset_folder, out, max_episodes=2) == 2
    assert not os.path.exists(out + ".partial")
    dataset = read_dataset(virtual_dataset_folder)
    names = [o.name for o in dataset.options] + ["EOS"]
    counts = entities(out)
    assert counts["/world/map"] == 1 and counts["/world/waypoints"] == 1
    waypoints = table(out, "/world/waypoints", index=None)[0]
    assert waypoints["/world/waypoints:Points3D:labels"] == [o.name for o in dataset.options]
    np.testing.assert_allclose(
        np.asarray(waypoints["/world/waypoints:Points3D:positions"])[:, :2],
        [o.pose[:2] for o in dataset.options],
        atol=1e-5,
    )
    env = make_env("office-virtual")
    res = env.scene.grid.resolution
    for episode in dataset.episodes[:2]:
        base = f"/episodes/{episode.id:06d}"
        T = len(episode.state_paths)
        for part in ("robot", "path", "scan", "camera", "state_image", "prompt", "choice"):
            assert counts[f"{base}/{part}"] == T, part
        assert f"{base}/probabilities" not in counts  # demonstrations hold no probabilities
        robot = table(out, f"{base}/robot")
        np.testing.assert_allclose(
            [r[f"{base}/robot:Points3D:positions"][0][:2] for r in robot], episode.poses[:, :2], atol=1e-5
        )
        choices = [r[f"{base}/choice:TextLog:text"][0] for r in table(out, f"{base}/choice")]
        assert choices == [f"choice: {names[a]}" for a in episode.actions]
        frames = table(out, f"{base}/state_image")
        for t, row in enumerate(frames):
            np.testing.assert_array_equal(
                image_of(row, f"{base}/state_image"), np.asarray(Image.open(episode.state_paths[t]))
            )
        # The scan: each point the panel gives is the centre of the cell of one of the simulator's beam
        # hits at that pose (the episode replayed from its seed with its actions).
        obs, info = env.reset(seed=episode.seed)
        scans = table(out, f"{base}/scan")
        for t, action in enumerate(episode.actions):
            np.testing.assert_allclose(info["pose"], episode.poses[t], atol=1e-6)
            pose = info["pose"]
            ranges = env.world.scan(pose)
            a = beam_angles(float(pose[2]), len(ranges))
            ok = np.isfinite(ranges)
            hits = np.stack([pose[0] + ranges[ok] * np.cos(a[ok]), pose[1] + ranges[ok] * np.sin(a[ok])], -1)
            points = np.asarray(scans[t][f"{base}/scan:Points3D:positions"])[:, :2]
            assert len(points) > 10
            nearest = np.min(np.linalg.norm(points[:, None] - hits[None], axis=-1), axis=1)
            assert nearest.max() <= res * np.sqrt(2) / 2 + 1e-6
            if action < len(dataset.options):
                obs, _, _, _, info = env.step(action)


@pytest.mark.slow
def test_evaluation_episodes_replay_with_their_probabilities_and_the_expert(tmp_path):
    from jaxnav.eval.closed_loop import EvalConfig, evaluate_closed_loop, make_agent, run_episode, save_report
    from jaxnav.sim import make_env

    cfg = EvalConfig(scene="office-virtual", episodes=2, seed=50, agents=("random", "expert"), progress=False)
    report = evaluate_closed_loop(cfg)
    save_report(report, str(tmp_path / "eval.json"))
    out = str(tmp_path / "eval.rrd")
    assert view(str(tmp_path / "eval.episodes.jsonl"), out, agent="random") == 2
    env = make_env("office-virtual")
    grid = env.scene.grid
    for record in report["records"]["random"]:
        base = f"/episodes/random-seed{record['seed']}"
        T = len(record["choices"])
        assert entities(out)[f"{base}/probabilities"] == T
        bars = table(out, f"{base}/probabilities")
        for row, choice in zip(bars, record["choices"], strict=True):
            np.testing.assert_allclose(
                row[f"{base}/probabilities:BarChart:values"][0]["buffer"], choice["probabilities"]
            )
        # The replay sees what the evaluation saw: the same state images, decision by decision.
        kept = run_episode(env, make_agent("random", cfg), record["seed"], keep_frames=True)
        frames = table(out, f"{base}/state_image")
        assert len(frames) == len(kept["frames"]) == T
        for row, frame in zip(frames, kept["frames"], strict=True):
            np.testing.assert_array_equal(image_of(row, f"{base}/state_image"), frame)
        expert_plan = record["expert_plan"]
        said = [r[f"{base}/choice:TextLog:text"][0] for r in table(out, f"{base}/choice")]
        assert said[0] == f"choice: {record['choices'][0]['option']} (expert: {(expert_plan or ['EOS'])[0]})"
        assert all(
            s.startswith(f"choice: {c['option']} (expert: ") for s, c in zip(said, record["choices"], strict=True)
        )
        # Every scan point lies in or beside an occupied cell of the episode's world (a brute-force look).
        occupied = env.world.grid.occupied
        for row in table(out, f"{base}/scan"):
            cells = grid.world_to_cell(np.asarray(row[f"{base}/scan:Points3D:positions"])[:, :2])
            assert len(cells) > 10
            near = [occupied[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2].any() for r, c in cells]
            assert all(near)


def test_bad_sources_are_one_clear_line(tmp_path, virtual_dataset_folder):
    with pytest.raises(ViewError, match="no such dataset folder or evaluation file"):
        view(str(tmp_path / "nothing"), str(tmp_path / "a.rrd"))
    with pytest.raises(ArgumentError, match=r"--out .*\.rrd"):
        view(virtual_dataset_folder, str(tmp_path / "a.png"))
    with pytest.raises(ArgumentError, match="--episodes must be a positive integer"):
        view(virtual_dataset_folder, str(tmp_path / "a.rrd"), max_episodes=0)
    lines = tmp_path / "x.episodes.jsonl"
    lines.write_text(json.dumps({"agent": "expert", "seed": 1}) + "\n")
    with pytest.raises(ViewError, match=r"x.episodes.jsonl:1: not an evaluation episode"):
        view(str(lines), str(tmp_path / "a.rrd"))
    lines.write_text(json.dumps({"agent": "expert", "seed": 1, "prompt": "p", "choices": [], "success": True}) + "\n")
    with pytest.raises(ViewError, match="no report beside it names the scene; pass --scene"):
        view(str(lines), str(tmp_path / "a.rrd"), agent="expert")
    with pytest.raises(ViewError, match="no episode of --agent policy"):
        view(str(lines), str(tmp_path / "a.rrd"))
