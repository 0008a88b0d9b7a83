import os

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")

from seed_files import write_seed_file  # noqa: E402

from jaxnav.data.episodes import DatasetError, read_dataset  # noqa: E402
from jaxnav.data.hdf5 import Hdf5ImportConfig, import_hdf5  # noqa: E402
from jaxnav.sim.scene import BUILTIN  # noqa: E402

VIRTUAL = os.path.join(BUILTIN, "office-virtual")


@pytest.fixture(scope="module")
def virtual(virtual_dataset_folder):
    return read_dataset(virtual_dataset_folder)


@pytest.mark.parametrize("channels_first, goal_rows", [(True, "T-1"), (False, "T")])
def test_seed_layout_round_trip(virtual, tmp_path, channels_first, goal_rows):
    path = write_seed_file(str(tmp_path), virtual, channels_first, goal_rows)
    report = import_hdf5(path, VIRTUAL, str(tmp_path / "out"))
    assert report.episodes == len(virtual.episodes) and not report.skipped
    imported = read_dataset(str(tmp_path / "out"))
    for i, (a, b) in enumerate(zip(imported.episodes, virtual.episodes, strict=True)):
        assert a.prompt == b.prompt and a.actions == b.actions
        assert a.hidden["source"] == {"file": os.path.basename(path), "episode": i}  # where it came from
        np.testing.assert_allclose(a.poses, b.poses, atol=1e-12)
        for t in range(len(a.actions)):
            x, y = np.asarray(a.image(t)), np.asarray(b.image(t))
            np.testing.assert_array_equal(x[..., :2], y[..., :2])  # camera, map and arrow as recorded
            np.testing.assert_array_equal(x[:112], y[:112])
            assert not x[112:, :, 2].any()  # the seed's panel has no scan channel


def test_integer_actions_and_unmatched_goals(virtual, tmp_path):
    path = write_seed_file(str(tmp_path), virtual)
    with h5py.File(path, "a") as f:
        del f["actions/data_0"]
        f["actions/data_0"] = np.array(virtual.episodes[0].actions, np.int64)
        goals = np.array(f["actions/data_1"])
        goals[0, :2] += 2.0  # two metres from every waypoint
        f["actions/data_1"][...] = goals
    with pytest.warns(UserWarning, match="1 goals matched no waypoint"):
        report = import_hdf5(path, VIRTUAL, str(tmp_path / "skip"))
    assert report.episodes == len(virtual.episodes) - 1
    goal = [round(float(v), 3) for v in goals[0, :3]]  # the message names the pose, rounded to the mm
    assert f"step 0: goal {goal} matches no waypoint" in report.unmatched_goals[0]
    assert read_dataset(str(tmp_path / "skip")).episodes[0].actions == virtual.episodes[0].actions
    kept = import_hdf5(path, VIRTUAL, str(tmp_path / "keep"), Hdf5ImportConfig(keep_unmatched=True))
    assert kept.dataset.episodes[1].actions == virtual.episodes[1].actions[1:]


@pytest.mark.slow
def test_bad_files_name_what_is_wrong(virtual, tmp_path):
    path = write_seed_file(str(tmp_path), virtual)
    out = str(tmp_path / "out")

    def expect(message, edit):
        with h5py.File(path, "a") as f:
            undo = edit(f)
        with pytest.raises(DatasetError, match=message):
            import_hdf5(path, VIRTUAL, out)
        with h5py.File(path, "a") as f:
            undo(f)

    def drop(name):
        def edit(f):
            data = np.array(f[name])
            del f[name]
            return lambda f: f.create_dataset(name, data=data)

        return edit

    def replace(name, value):
        def edit(f):
            data = np.array(f[name])
            del f[name]
            f[name] = value

            def undo(f):
                del f[name]
                f[name] = data

            return undo

        return edit

    expect("group 'maps' has episodes", drop("maps/data_2"))
    expect("3 states, 2 map panels", replace("maps/data_0", np.zeros((2, 2, 112, 224), np.float32)))
    expect("map panels must be", replace("maps/data_0", np.zeros((3, 2, 100, 224), np.float32)))
    expect("data_0 pose: must be finite", replace("pose/data_0", np.full((3, 4), np.nan)))
    expect("goal poses for", replace("actions/data_0", np.zeros((7, 4))))
    expect("integer actions must be", replace("actions/data_0", np.array([0, 0, 0])))
    expect("states must be uint8", replace("states/data_0", np.zeros((3, 112, 224, 3), np.float32)))
    assert len(virtual.episodes[0].actions) == 3  # the shapes above are for this episode
    for count in (1, 5):  # data_0 .. data_5 need six prompts; five is one short
        with open(os.path.join(tmp_path, "tasks.txt"), "w") as fh:
            fh.write("a prompt\n" * count)
        with pytest.raises(DatasetError, match=f"{count} prompts, but the file has episode data_5"):
            import_hdf5(path, VIRTUAL, out)
    os.remove(os.path.join(tmp_path, "tasks.txt"))
    with pytest.raises(DatasetError, match="tasks.txt: missing"):
        import_hdf5(path, VIRTUAL, out)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"no hdf5 here")
    (tmp_path / "t.txt").write_text("a prompt\n")
    with pytest.raises(DatasetError, match="not an HDF5 file"):
        import_hdf5(str(junk), VIRTUAL, out, Hdf5ImportConfig(tasks=str(tmp_path / "t.txt")))
