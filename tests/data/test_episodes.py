import json
import os
import shutil

import numpy as np
import pytest
from PIL import Image

from jaxnav.data.episodes import DatasetError, collect, read_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("data") / "virtual")
    return collect("office-virtual", 3, root, seed=10, progress=False)


@pytest.mark.slow
def test_round_trip(dataset):
    again = read_dataset(dataset.root)
    assert again.scene == "office-virtual" and len(again.episodes) == 3
    assert [o.name for o in again.options] == ["fridge", "outside"]
    for e in again.episodes:
        assert e.actions[-1] == 2 and e.success
        assert len(e.state_paths) == len(e.actions) == len(e.poses)
        images = e.images()
        assert images[0].size == (224, 224)
    assert again.options[0].image().size == (224, 224)


def test_corrupted_files_name_file_and_field(dataset, tmp_path):
    root = str(tmp_path / "copy")
    shutil.copytree(dataset.root, root)
    path = os.path.join(root, "episodes", "000001", "episode.json")
    doc = json.load(open(path))

    def expect(mutated, message):
        json.dump(mutated, open(path, "w"))
        with pytest.raises(DatasetError, match=message) as err:
            read_dataset(root)
        assert "000001" in str(err.value)

    expect({**doc, "actions": [0, 7]}, "field 'actions' must be option ids in 0..2")
    expect({**doc, "actions": [2, *doc["actions"]][: len(doc["actions"])]}, "EOS")
    expect({k: v for k, v in doc.items() if k != "prompt"}, "missing field 'prompt'")
    expect({**doc, "states": doc["states"][:-1]}, "states and")
    # Exactly at the boundaries: one pose short or long, one past EOS, one below the first option.
    expect({**doc, "poses": doc["poses"][:-1]}, "poses for")
    expect({**doc, "poses": [*doc["poses"], doc["poses"][-1]]}, "poses for")
    expect({**doc, "actions": [*doc["actions"][:-1], 3]}, "field 'actions' must be option ids in 0..2")
    expect({**doc, "actions": [-1, *doc["actions"][1:]]}, "field 'actions' must be option ids in 0..2")
    expect({**doc, "captions": doc["captions"][:-1]}, "field 'captions' must be one string per state")
    expect({**doc, "captions": [1] * len(doc["states"])}, "field 'captions' must be one string per state")
    open(path, "w").write("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        read_dataset(root)
    json.dump(doc, open(path, "w"))
    os.remove(os.path.join(root, "episodes", "000001", doc["states"][0]))
    with pytest.raises(DatasetError, match="missing files"):
        read_dataset(root)
    manifest = os.path.join(root, "manifest.json")
    json.dump({"format": "other"}, open(manifest, "w"))
    with pytest.raises(DatasetError, match="manifest.json: field 'format'"):
        read_dataset(root)


def test_each_state_keeps_the_caption_of_what_the_simulator_saw_there(dataset):
    """The caption stored with a state is the one the scene gives at its stored pose; the corpus pairs
    each non-empty one with its image."""
    from jaxnav.data.pretrain_corpus import pretrain_pairs
    from jaxnav.sim import make_env
    from jaxnav.sim.captions import caption

    env = make_env("office-virtual")
    for e in dataset.episodes:
        env.reset(seed=e.seed)
        assert len(e.captions) == len(e.state_paths)
        assert list(e.captions) == [caption(env._world, pose) for pose in e.poses]
    assert any("In view: " in c for e in dataset.episodes for c in e.captions)
    captioned = [p for p in pretrain_pairs([dataset]) if p.kind == "caption"]
    assert len(captioned) == sum(bool(c) for e in dataset.episodes for c in e.captions)
    assert captioned[0].text == next(c for c in dataset.episodes[0].captions if c)


def test_a_folder_collected_before_captions_reads_and_resumes(dataset, tmp_path):
    root = str(tmp_path / "old")
    shutil.copytree(dataset.root, root)
    for i in range(3):
        path = os.path.join(root, "episodes", f"{i:06d}", "episode.json")
        doc = json.load(open(path))
        del doc["captions"]
        json.dump(doc, open(path, "w"))
    assert all(e.captions == () for e in read_dataset(root).episodes)
    grown = collect("office-virtual", 4, root, seed=10, progress=False)  # not refused as another version's
    assert [len(e.captions) > 0 for e in grown.episodes] == [False, False, False, True]


@pytest.mark.slow
def test_a_killed_collection_resumes_without_duplicates(dataset, tmp_path):
    root = str(tmp_path / "resume")
    collect("office-virtual", 2, root, seed=10, progress=False)
    before = os.path.getmtime(os.path.join(root, "episodes", "000000", "episode.json"))
    # What a kill leaves: a half-written episode folder and a manifest that does not count it.
    os.makedirs(os.path.join(root, "episodes", "000002.partial"))
    resumed = collect("office-virtual", 3, root, seed=10, progress=False)
    assert len(resumed.episodes) == 3
    assert sorted(os.listdir(os.path.join(root, "episodes"))) == ["000000", "000001", "000002"]
    assert os.path.getmtime(os.path.join(root, "episodes", "000000", "episode.json")) == before
    # The same seeds give the same episodes as an uninterrupted run.
    assert [e.actions for e in resumed.episodes] == [e.actions for e in dataset.episodes]
    with pytest.raises(DatasetError, match="another folder"):
        collect("office-real", 1, root, seed=10, progress=False)


@pytest.mark.slow
def test_parallel_collection_writes_the_same_dataset_as_a_serial_one(dataset, tmp_path, forbid_worker_processes):
    root = str(tmp_path / "parallel")
    parallel = collect("office-virtual", 3, root, seed=10, progress=False, workers=2)
    for a, b in zip(parallel.episodes, dataset.episodes, strict=True):
        assert (a.seed, a.prompt, a.actions, a.success) == (b.seed, b.prompt, b.actions, b.success)
        np.testing.assert_array_equal(a.poses, b.poses)
        for pa, pb in zip(a.state_paths, b.state_paths, strict=True):
            assert open(pa, "rb").read() == open(pb, "rb").read()
    # One episode left is collected in this process, whatever --workers asks.
    forbid_worker_processes()
    assert [e.seed for e in collect("office-virtual", 4, root, seed=10, progress=False, workers=2).episodes][-1] == 13


@pytest.mark.slow
@pytest.mark.parametrize("tamper", ["poses", "state image"])
def test_resuming_a_folder_that_another_version_collected_is_an_error(dataset, tmp_path, tamper):
    """A folder whose stored episodes this version would not drive the same (new navigation code, a
    changed scene) is not extended: its first episode is driven again and compared."""
    root = str(tmp_path / "old")
    shutil.copytree(dataset.root, root)
    folder = os.path.join(root, "episodes", "000000")
    if tamper == "poses":
        with open(os.path.join(folder, "episode.json")) as f:
            record = json.load(f)
        record["poses"][-1][1] += 2e-4  # the size of the drift a DWA change left in a demo's data
        with open(os.path.join(folder, "episode.json"), "w") as f:
            json.dump(record, f)
    else:
        path = os.path.join(folder, "state_00.png")
        image = np.asarray(Image.open(path)).copy()
        image[0, 0] ^= 1
        Image.fromarray(image).save(path)
    with pytest.raises(DatasetError, match=r"episode 0 as stored differs .*" + tamper.split()[-1]):
        collect("office-virtual", 4, root, seed=10, progress=False)
    assert sorted(os.listdir(os.path.join(root, "episodes"))) == ["000000", "000001", "000002"]


@pytest.mark.slow
def test_a_killed_parallel_collection_leaves_no_worker_running(tmp_path):
    """SIGKILL of `jaxnav collect --workers 2`: its workers end with it, and nothing more is written."""
    import signal
    import subprocess
    import sys
    import time

    psutil = pytest.importorskip("psutil")
    out = tmp_path / "data"
    cmd = [sys.executable, "-m", "jaxnav.cli", "collect", "--scene", "office-virtual", "--episodes", "40"]
    proc = subprocess.Popen(
        [*cmd, "--workers", "2", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 240
    folder = out / "episodes"
    while not (folder.is_dir() and any(n.isdigit() for n in os.listdir(folder))):
        assert time.time() < deadline, "no episode was written"
        time.sleep(0.2)
    workers = psutil.Process(proc.pid).children(recursive=True)
    assert len(workers) >= 2
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    written = sorted(n for n in os.listdir(folder) if n.isdigit())  # at once: the workers were mid-episode
    _, alive = psutil.wait_procs(workers, timeout=5)
    assert not alive, f"workers still running after their parent was killed: {[p.pid for p in alive]}"
    time.sleep(3)
    assert sorted(n for n in os.listdir(folder) if n.isdigit()) == written  # nothing more was written


@pytest.mark.slow
def test_a_collection_too_large_for_the_disk_is_refused_after_one_episode(tmp_path, monkeypatch):
    """--episodes 10**12 builds no to-do list; the first episode's size times the rest, against the free
    space (made small here), refuses it naming the flag; the folder resumes with a sane count."""
    import collections

    from jaxnav.data import episodes as module
    from jaxnav.data.episodes import DatasetError, collect

    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(module.shutil, "disk_usage", lambda path: usage(2**40, 0, 2**30))  # 1 GiB free
    out = tmp_path / "data"
    with pytest.raises(DatasetError, match=r"^--episodes 1000000000000: 999999999999 more episodes .* 1.0 GiB is free"):
        collect("office-virtual", 10**12, str(out), progress=False)
    assert os.listdir(out / "episodes") == ["000000"]
    assert len(collect("office-virtual", 2, str(out), progress=False).episodes) == 2
