import json
import math
import os
import shutil
import types
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import ndimage

pytest.importorskip("rosbags")

from jaxnav.data.bag_recorder import _Messages, record_bag  # noqa: E402
from jaxnav.data.episodes import DatasetError, read_dataset  # noqa: E402
from jaxnav.data.importing import MatchConfig  # noqa: E402
from jaxnav.data.rosbag import (  # noqa: E402
    BagImportConfig,
    BagImportError,
    BagTopics,
    PoseTrack,
    decode_image,
    import_bags,
)
from jaxnav.sim.scene import BUILTIN  # noqa: E402

REAL = os.path.join(BUILTIN, "office-real")
VIRTUAL = os.path.join(BUILTIN, "office-virtual")


def scene_map(scene: str) -> str:
    return os.path.join(scene, "map.yaml")


def assert_same_state(imported: np.ndarray, truth: np.ndarray, camera_exact: bool = True) -> None:
    """Camera half equal (or close after a resize); map and pose arrow equal; scan points within one
    pixel (a LIDAR hit lies on a cell boundary, and LaserScan carries float32 ranges)."""
    imported, truth = imported.astype(int), truth.astype(int)
    if camera_exact:
        np.testing.assert_array_equal(imported[:112], truth[:112])
    else:
        assert np.abs(imported[:112] - truth[:112]).mean() < 6.0
    np.testing.assert_array_equal(imported[112:, :, :2], truth[112:, :, :2])
    a, b = imported[112:, :, 2] > 0, truth[112:, :, 2] > 0
    near = np.ones((3, 3), bool)
    assert not (a & ~ndimage.binary_dilation(b, near)).any() and not (b & ~ndimage.binary_dilation(a, near)).any()
    assert b.any()


def assert_matches(dataset, truth, camera_exact=True):
    assert len(dataset.episodes) == len(truth)
    for ep, tr in zip(dataset.episodes, truth, strict=True):
        assert ep.prompt == tr.prompt
        assert list(ep.actions) == tr.actions
        np.testing.assert_allclose(ep.poses, tr.poses, atol=1e-9)
        for t in range(len(tr.actions)):
            assert_same_state(np.asarray(ep.image(t)), tr.images[t], camera_exact)


@pytest.fixture(scope="module")
def real_bag(tmp_path_factory):
    """A ROS 1 bag of eight office-real expert episodes (raw rgb8 frames, AMCL poses); every waypoint is
    visited. The recorder's defaults: office-real, ROS 1, raw frames, AMCL."""
    path = str(tmp_path_factory.mktemp("bags") / "real.bag")
    return path, record_bag(path, episodes=8, seed=5)


@pytest.mark.slow
def test_ros1_bag_round_trip(real_bag, tmp_path):
    bag, truth = real_bag
    report = import_bags([bag], scene_map(REAL), REAL, str(tmp_path / "data"))
    assert report.episodes == 8 and not report.skipped and not report.unmatched_goals
    dataset = read_dataset(str(tmp_path / "data"))
    assert json.load(open(tmp_path / "data" / "manifest.json"))["source"]["kind"] == "rosbag"
    assert_matches(dataset, truth)
    names = [o.name for o in dataset.options]
    assert names == ["fridge", "outside", "hall_left", "hall_right", "start"]
    # Each option's image is the first state taken at its pose (within 0.3 m and 0.5 rad).
    for option in dataset.options:
        x, y, yaw = option.pose
        at = [
            tr.images[t]
            for tr in truth
            for t, p in enumerate(tr.poses)
            if np.hypot(p[0] - x, p[1] - y) <= 0.3 and abs(np.angle(np.exp(1j * (p[2] - yaw)))) <= 0.5
        ]
        assert_same_state(np.asarray(option.image()), at[0])


@pytest.mark.slow
@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_bags_with_compressed_frames_and_odometry(tmp_path, storage):
    bag = str(tmp_path / storage) + (".bag" if storage == "ros1" else "")
    truth = record_bag(
        bag, "office-virtual", episodes=3, seed=1, storage=storage, image="compressed", pose_source="odom"
    )
    import_bags([bag], scene_map(VIRTUAL), VIRTUAL, str(tmp_path / "data"))
    assert_matches(read_dataset(str(tmp_path / "data")), truth)
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)]) as reader:
        count = {c.topic: c.msgcount for c in reader.connections}
        last = {c.topic: max(t for _, t, _ in reader.messages([c])) for c in reader.connections}
    assert 0 < 3 * count["/tf"] < count["/amcl_pose"]  # the correction at 4 Hz, the odometry at 20 Hz
    assert last["/tf"] > last["/camera/image_raw"]  # no frame's pose is extrapolated past a correction


@pytest.mark.slow
def test_jpeg_frames_of_another_size_are_resized(tmp_path):
    bag = str(tmp_path / "jpeg.bag")
    truth = record_bag(bag, "office-virtual", episodes=2, seed=3, image="jpeg", camera_size=(448, 224))
    dataset = import_bags([bag], scene_map(VIRTUAL), VIRTUAL, str(tmp_path / "data")).dataset
    assert_matches(dataset, truth, camera_exact=False)


@pytest.mark.slow
def test_a_recording_split_over_two_bags(tmp_path):
    first, second = str(tmp_path / "a.bag"), str(tmp_path / "b.bag")
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    truth = record_bag(first, "office-virtual", episodes=2, seed=0)
    with AnyReader([Path(first)]) as reader:
        end = reader.end_time * 1e-9
    truth += record_bag(second, "office-virtual", episodes=2, seed=2, start_time=end + 0.1)  # the recorder split
    dataset = import_bags([second, first], scene_map(VIRTUAL), VIRTUAL, str(tmp_path / "data")).dataset
    assert_matches(dataset, truth)  # in time order, whatever the order given


def test_topics_by_flag(tmp_path):
    topics = BagTopics(image="/front/compressed", pose="/localization", goal="/goal_pose", task="/instruction")
    bag = str(tmp_path / "nav2")
    truth = record_bag(bag, "office-virtual", episodes=2, seed=0, storage="mcap", image="compressed", topics=topics)
    with pytest.raises(BagImportError, match=r"no image topic '/camera/image_raw'.*/front/compressed"):
        import_bags([bag], scene_map(VIRTUAL), VIRTUAL, str(tmp_path / "a"))
    dataset = import_bags([bag], scene_map(VIRTUAL), VIRTUAL, str(tmp_path / "b"), BagImportConfig(topics)).dataset
    assert_matches(dataset, truth)


def test_unmatched_goals_are_reported_and_skipped_or_kept(real_bag, tmp_path):
    bag, truth = real_bag
    doc = yaml.safe_load(open(os.path.join(REAL, "scene.yaml")))
    doc["waypoints"] = [w for w in doc["waypoints"] if w["name"] != "hall_left"]
    images = {}
    for tr in truth:  # images for the waypoints from the truth, since fewer states match now
        for t, a in enumerate(tr.actions[:-1]):
            images.setdefault(a, tr.images[t + 1])
    from PIL import Image

    for w in doc["waypoints"]:
        k = ["fridge", "outside", "hall_left", "hall_right", "start"].index(w["name"])
        Image.fromarray(images[k]).save(tmp_path / f"{w['name']}.png")
        w["image"] = f"{w['name']}.png"
    vocab = str(tmp_path / "waypoints.yaml")
    yaml.safe_dump({"waypoints": doc["waypoints"]}, open(vocab, "w"))
    uses_left = [i for i, tr in enumerate(truth) if 2 in tr.actions]
    assert uses_left and len(uses_left) < len(truth)

    with pytest.warns(UserWarning, match="1 goals matched no waypoint"):
        skipped = import_bags([bag], scene_map(REAL), vocab, str(tmp_path / "skip"))
    assert skipped.episodes == len(truth) - len(uses_left)
    assert len(skipped.skipped) == len(uses_left) and "matched no waypoint" in skipped.skipped[0]
    assert "[7.0, 7.0, 1.571]" in skipped.unmatched_goals[0]  # the goal's pose, with its time
    kept = import_bags([bag], scene_map(REAL), vocab, str(tmp_path / "keep"), BagImportConfig(keep_unmatched=True))
    assert kept.episodes == len(truth)
    ep = kept.dataset.episodes[uses_left[0]]
    remap = {0: 0, 1: 1, 3: 2, 4: 3, 5: 4}  # hall_left removed: later ids shift down, EOS is 4
    assert list(ep.actions) == [remap[a] for a in truth[uses_left[0]].actions if a != 2]


@pytest.mark.slow
def test_resume_keeps_finished_episodes_and_refuses_other_bags(real_bag, tmp_path):
    bag, truth = real_bag
    out = str(tmp_path / "data")
    import_bags([bag], scene_map(REAL), REAL, out)
    before = os.path.getmtime(os.path.join(out, "episodes", "000000", "episode.json"))
    shutil.rmtree(os.path.join(out, "episodes", "000003"))  # as if killed while writing it
    os.makedirs(os.path.join(out, "episodes", "000003.partial"))
    import_bags([bag], scene_map(REAL), REAL, out)
    assert_matches(read_dataset(out), truth)
    assert os.path.getmtime(os.path.join(out, "episodes", "000000", "episode.json")) == before
    assert not os.path.exists(os.path.join(out, "episodes", "000003.partial"))
    other = str(tmp_path / "other.bag")
    record_bag(other, "office-virtual", episodes=1, seed=0)
    with pytest.raises(DatasetError, match="other files"):
        import_bags([other], scene_map(VIRTUAL), VIRTUAL, out)
    # The same bag read with other matching settings would mix two imports in one folder: refused.
    looser = BagImportConfig(match=MatchConfig(position_tolerance=2.0))
    with pytest.raises(DatasetError, match="other files or settings"):
        import_bags([bag], scene_map(REAL), REAL, out, looser)
    # A folder holding another dataset's episodes without a manifest (a killed collection): refused.
    killed = tmp_path / "killed"
    os.makedirs(killed / "episodes" / "000000")
    with pytest.raises(DatasetError, match=r"holds episodes of another dataset \(no manifest.json\)"):
        import_bags([bag], scene_map(REAL), REAL, str(killed))
    assert os.listdir(killed / "episodes") == ["000000"]


def _hand_made_bag(path, events):
    """A ROS 1 bag from (time, kind, value) events: task text, pose / goal (x, y, yaw[, frame]), sensors."""
    from rosbags.rosbag1 import Writer

    m = _Messages(ros1=True)
    frame = np.full((112, 224, 3), 90, np.uint8)
    with Writer(path) as w:
        conns = {}

        def write(topic, t, msg):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=m.ts)
            w.write(conns[topic], int(t * 1e9), m.serialize(msg))

        for t, kind, value in sorted(events, key=lambda e: e[0]):
            if kind == "task":
                write("/task", t, m.t["std_msgs/msg/String"](data=value))
            elif kind == "pose":
                cov = m.t["geometry_msgs/msg/PoseWithCovariance"](pose=m.pose(np.array(value)), covariance=np.zeros(36))
                write("/amcl_pose", t, m.t["geometry_msgs/msg/PoseWithCovarianceStamped"](m.header(t, "map"), cov))
            elif kind == "odom":
                zero, cov = m.t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0), np.zeros(36)
                msg = m.t["nav_msgs/msg/Odometry"](
                    header=m.header(t, "odom"), child_frame_id="base_link",
                    pose=m.t["geometry_msgs/msg/PoseWithCovariance"](pose=m.pose(np.array(value)), covariance=cov),
                    twist=m.t["geometry_msgs/msg/TwistWithCovariance"](
                        twist=m.t["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)
                    ),
                )  # fmt: skip
                write("/odom", t, msg)
            elif kind == "tf":  # map -> odom
                tf = m.t["tf2_msgs/msg/TFMessage"](transforms=[m.transform(t, "map", "odom", np.array(value))])
                write("/tf", t, tf)
            elif kind == "goal":
                msg = m.t["geometry_msgs/msg/PoseStamped"](m.header(t, value[3]), m.pose(np.array(value[:3])))
                write("/move_base_simple/goal", t, msg)
            elif kind == "sensors":
                image = m.t["sensor_msgs/msg/Image"](
                    header=m.header(t, "camera"), height=112, width=224, encoding="bgr8", is_bigendian=0,
                    step=224 * 3, data=frame.reshape(-1),
                )  # fmt: skip
                write("/camera/image_raw", t, image)
                scan = m.t["sensor_msgs/msg/LaserScan"](
                    header=m.header(t, "laser"), angle_min=-1.0, angle_max=1.0, angle_increment=0.5,
                    time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=5.0,
                    ranges=np.array([1.0, np.nan, 9.0, 0.01, 2.0], np.float32), intensities=np.zeros(0, np.float32),
                )  # fmt: skip
                write("/scan", t, scan)


def test_hand_made_bag_repeated_goals_frames_and_stale_sensors(tmp_path):
    fridge, outside = (1.3, 6.6, 1.9198621771937625), (6.7, 4.0, 0.0)
    events = [
        (0.5, "goal", (*fridge, "map")),  # before any prompt: ignored
        (1.0, "pose", (3.0, 3.5, 0.0)),
        (1.0, "task", "Go to the fridge."),
        (1.1, "sensors", None),
        (1.25, "pose", (3.0, 3.5, 0.0)),
        (1.2, "goal", (1.25, 6.62, 1.8, "map")),  # within the tolerances of the fridge
        (1.3, "goal", (*fridge, "map")),  # a double click: one decision
        (3.0, "pose", (1.3, 6.6, 1.9)),
        (3.1, "sensors", None),
        (3.5, "task", "Go to the hall outside the lab."),
        (3.6, "sensors", None),
        (3.7, "goal", (*outside, "odom")),  # in the wrong frame: unmatched
        (4.0, "task", "Go to the fridge."),  # its sensors are all older than the tolerance
        (6.0, "goal", (*fridge, "map")),
    ]
    bag = str(tmp_path / "hand.bag")
    _hand_made_bag(bag, events)
    vocab = str(tmp_path / "waypoints.yaml")
    doc = yaml.safe_load(open(os.path.join(REAL, "scene.yaml")))
    from PIL import Image

    Image.new("RGB", (224, 224), (10, 20, 30)).save(tmp_path / "outside.png")  # never visited in this bag
    waypoints = doc["waypoints"][:2]
    waypoints[1]["image"] = "outside.png"
    yaml.safe_dump({"name": "lab", "waypoints": waypoints}, open(vocab, "w"))
    with pytest.warns(UserWarning, match="skipped"):
        report = import_bags([bag], scene_map(REAL), vocab, str(tmp_path / "data"), BagImportConfig())
    assert report.episodes == 1 and report.merged_goals == 1 and report.ignored_goals == 1
    assert len(report.skipped) == 2
    assert "frame 'odom'" in report.unmatched_goals[0]
    assert any("no camera frame within 0.5 s" in line for line in report.skipped)
    ep = report.dataset.episodes[0]
    assert report.dataset.scene == "lab" and list(ep.actions) == [0, 2]
    np.testing.assert_allclose(ep.poses[1], (1.3, 6.6, 1.9), atol=1e-12)  # the newest pose at the end
    np.testing.assert_allclose(ep.poses[0], (3.0, 3.5, 0.0), atol=1e-12)  # interpolated between equal samples
    np.testing.assert_array_equal(np.asarray(report.dataset.options[1].image()), np.full((224, 224, 3), (10, 20, 30)))
    image = np.asarray(ep.image(0))
    np.testing.assert_array_equal(image[:112], 90)  # bgr8 of a grey frame
    assert (image[112:, :, 2] > 0).sum() == 2  # only the in-range readings 1.0 and 2.0 are drawn


def test_hand_made_odometry_bag_goal_between_samples(tmp_path):
    """Odometry at 1 Hz and map -> odom corrections at 0.5 Hz, a goal between the samples: the pose at the
    goal is the odometry interpolated there composed with the correction interpolated there; the last
    state the newest odometry with the correction at its stamp. Worked by hand (yaw 0 corrections)."""
    fridge = (1.3, 6.6, 1.9198621771937625)
    events = [
        (0.5, "goal", (*fridge, "map")),  # before any prompt: ignored
        (1.0, "tf", (0.0, 0.0, 0.0)),
        (1.0, "odom", (3.0, 3.5, 0.0)),
        (1.0, "task", "Go to the fridge."),
        (1.1, "sensors", None),
        (1.5, "goal", (*fridge, "map")),
        (2.0, "odom", (1.0, 6.0, 0.0)),
        (3.0, "tf", (0.6, 0.0, 0.0)),
        (3.0, "odom", (0.7, 6.6, 1.9)),
        (3.1, "sensors", None),
        (3.2, "tf", (1.6, 0.0, 0.0)),  # the recording ends here
    ]
    bag = str(tmp_path / "odom.bag")
    _hand_made_bag(bag, events)
    vocab = str(tmp_path / "waypoints.yaml")
    doc = yaml.safe_load(open(os.path.join(REAL, "scene.yaml")))
    yaml.safe_dump({"name": "lab", "waypoints": doc["waypoints"][:1]}, open(vocab, "w"))  # the fridge
    config = BagImportConfig(topics=BagTopics(pose="/odom"))
    report = import_bags([bag], scene_map(REAL), vocab, str(tmp_path / "data"), config)
    assert report.episodes == 1 and report.ignored_goals == 1
    ep = report.dataset.episodes[0]
    assert list(ep.actions) == [0, len(report.dataset.options)]
    # at 1.5 s: odometry half way from (3, 3.5) to (1, 6) = (2, 4.75); correction a quarter of 0.6 = 0.15
    np.testing.assert_allclose(ep.poses[0], (2.15, 4.75, 0.0), atol=1e-12)
    # the end (3.2 s): the newest odometry (3.0 s) and the correction at 3.0 s, not at 3.2 s
    np.testing.assert_allclose(ep.poses[1], (1.3, 6.6, 1.9), atol=1e-12)


def test_bad_bags_are_clear_errors(tmp_path, real_bag):
    bag, _ = real_bag
    out = str(tmp_path / "out")
    with pytest.raises(BagImportError, match="no such bag"):
        import_bags([str(tmp_path / "missing.bag")], scene_map(REAL), REAL, out)
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(BagImportError, match="not a readable ROS bag"):
        import_bags([str(junk)], scene_map(REAL), REAL, out)
    from rosbags.rosbag1 import Writer

    empty = str(tmp_path / "empty.bag")
    with Writer(empty):
        pass
    with pytest.raises(BagImportError, match="holds no messages"):
        import_bags([empty], scene_map(REAL), REAL, out)
    wrong = BagImportConfig(BagTopics(task="/scan"))
    with pytest.raises(BagImportError, match="task topic /scan has type sensor_msgs/msg/LaserScan"):
        import_bags([bag], scene_map(REAL), REAL, out, wrong)
    with pytest.raises(DatasetError, match=r"every episode was skipped(.|\n)*within 0.0001 s \(the newest is"):
        import_bags([bag], scene_map(REAL), REAL, out, BagImportConfig(sensor_tolerance=1e-4))
    with pytest.raises(BagImportError, match="no bags given"):
        import_bags([], scene_map(REAL), REAL, out)
    with pytest.raises(ValueError, match="sensor_tolerance"):
        BagImportConfig(sensor_tolerance=float("nan"))
    assert not os.path.exists(os.path.join(out, "episodes"))


def test_vocabulary_errors_name_the_entry(tmp_path, real_bag):
    bag, _ = real_bag
    cases = {
        "needs a non-empty list 'waypoints'": {"waypoints": []},
        r"waypoints\[1\]: field 'pose'": {"waypoints": [
            {"name": "a", "description": "x", "pose": [0, 0, 0]},
            {"name": "b", "description": "y", "pose": [0, float("nan"), 0]},
        ]},
        "must be unique, repeated: \\['a'\\]": {"waypoints": [
            {"name": "a", "description": "x", "pose": [0, 0, 0]},
            {"name": "a", "description": "y", "pose": [1, 0, 0]},
        ]},
        "names a missing file": {"waypoints": [
            {"name": "a", "description": "x", "pose": [0, 0, 0], "image": "no.png"},
        ]},
    }  # fmt: skip
    for message, doc in cases.items():
        path = str(tmp_path / "w.yaml")
        yaml.safe_dump(doc, open(path, "w"))
        with pytest.raises(DatasetError, match=message):
            import_bags([bag], scene_map(REAL), path, str(tmp_path / "out"))


def test_pose_track_interpolates_in_time_and_yaw_the_short_way_round():
    """Against values worked by hand: linear in time between the samples around t, yaw across +-pi the
    short way, the newest sample when not interpolating, the last pose held after the end."""
    track = PoseTrack("/amcl_pose")
    for t, pose in ((1.0, (0.0, 0.0, 3.0)), (2.0, (1.0, -2.0, -3.0)), (4.0, (3.0, 2.0, -3.0))):
        track.add(t, pose)
    x, y, yaw = track.at(1.25)  # a quarter of the way; yaw 3.0 -> -3.0 is +0.283 rad through pi
    assert (x, y) == pytest.approx((0.25, -0.5))
    assert yaw == pytest.approx(3.0 + 0.25 * (2 * math.pi - 6.0))
    assert track.at(3.0) == pytest.approx((2.0, 0.0, -3.0))  # half way along the second, longer interval
    assert track.at(3.0, interpolate=False) == (1.0, -2.0, -3.0)
    assert (track.newest_time(3.0), track.newest_time(2.0), track.newest_time(9.0)) == (2.0, 2.0, 4.0)
    assert track.at(2.0) == (1.0, -2.0, -3.0) and track.at(9.0) == (3.0, 2.0, -3.0)
    track.add(4.0, (5.0, 5.0, 0.0))  # two samples at one time: the later one holds from then on
    assert track.at(4.0) == (5.0, 5.0, 0.0) and track.at(3.0) == pytest.approx((2.0, 0.0, -3.0))
    with pytest.raises(BagImportError, match=r"no pose at or before t = 0.500 s \(the first is at 1.000 s\)"):
        track.at(0.5)
    with pytest.raises(BagImportError, match="no pose at or before t = 0.999 s"):
        track.newest_time(0.999)
    with pytest.raises(BagImportError, match=r"/odom: no pose at or before t = 1.000 s \(there are none\)"):
        PoseTrack("/odom").at(1.0)
    with pytest.raises(BagImportError, match="non-finite pose"):
        track.add(5.0, (0.0, float("nan"), 0.0))


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "8UC3", "8UC4", "mono8", "8UC1"])
def test_every_8_bit_encoding_decodes_to_the_same_rgb(encoding):
    """sensor_msgs/Image rows with padding past width x channels (step), channels in the encoding's order
    (cv_bridge's 8UC3 / 8UC4 are BGR / BGRA), against the RGB written by hand."""
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3) * 7 + 1
    grey = encoding in ("mono8", "8UC1")
    if grey:
        rgb = np.repeat(rgb[..., :1], 3, axis=2)
    channels = {"rgb8": [0, 1, 2], "bgr8": [2, 1, 0], "rgba8": [0, 1, 2, 0], "bgra8": [2, 1, 0, 0],
                "8UC3": [2, 1, 0], "8UC4": [2, 1, 0, 0], "mono8": [0], "8UC1": [0]}[encoding]  # fmt: skip
    pixels = rgb[..., channels]
    if len(channels) == 4:
        pixels[..., 3] = 255  # alpha
    step = 3 * len(channels) + 5
    rows = np.zeros((2, step), np.uint8)
    rows[:, : 3 * len(channels)] = pixels.reshape(2, -1)
    msg = types.SimpleNamespace(encoding=encoding, width=3, height=2, step=step, data=rows.tobytes())
    np.testing.assert_array_equal(decode_image(msg, "sensor_msgs/msg/Image"), rgb)


@pytest.mark.parametrize("storage", ["ros1", "sqlite3"])
def test_a_recording_too_large_for_the_disk_is_refused_after_one_episode_and_leaves_nothing(
    tmp_path, monkeypatch, storage
):
    import collections

    from jaxnav.data import bag_recorder
    from jaxnav.data.episodes import DatasetError

    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(bag_recorder.shutil, "disk_usage", lambda path: usage(2**40, 0, 2**20))  # 1 MiB free
    path = tmp_path / ("big.bag" if storage == "ros1" else "big")
    with pytest.raises(
        DatasetError, match=r"^--episodes 1000000000: episodes of about [0-9.]+ MiB of messages each need"
    ):
        bag_recorder.record_bag(str(path), "office-virtual", 10**9, storage=storage)
    assert os.listdir(tmp_path) == []  # neither the bag nor its .partial
