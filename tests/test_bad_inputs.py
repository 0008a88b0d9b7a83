"""The bad-input suite: what a user gets wrong, through the `jaxnav` command as they type it.

Each case runs `jaxnav.cli.main` in process and asserts the exit code (2: a bad argument, 1: a bad
file, dataset or state), that no traceback is printed, that the error names the flag, file or field
(and what was expected), and that nothing the earlier commands wrote has changed. The library-level
cases at the end assert the same exception types a Python caller gets.
"""

import hashlib
import json
import os
import shutil

import pytest

from jaxnav.cli import main

MAPS = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "maps")
HOUSE = os.path.join(MAPS, "aws_small_house", "map.yaml")


def snapshot(*roots) -> dict[str, str]:
    """sha256 of every file under the given folders and files."""
    found = {}
    for root in roots:
        paths = [root] if os.path.isfile(root) else [os.path.join(d, f) for d, _, fs in os.walk(root) for f in fs]
        for path in paths:
            with open(path, "rb") as f:
                found[path] = hashlib.sha256(f.read()).hexdigest()
    return found


def refuse(capsys, argv, code, *named, kept=()):
    """`jaxnav ARGV` exits `code` with one error line naming each of `named`; the files under `kept` do
    not change. Returns the error line."""
    before = snapshot(*kept)
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:  # argparse's own refusals
        rc = e.code
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err, err
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert rc == code, (rc, err)
    assert len(errors) == 1, err
    command = argv[0] if argv[0] not in ("scene", "encoder") else f"{argv[0]} {argv[1]}"
    assert errors[0].startswith(f"jaxnav {command}: error: "), errors[0]
    for name in named:
        assert name in errors[0], (name, errors[0])
    assert snapshot(*kept) == before
    return errors[0]


@pytest.fixture(scope="module")
def world(tmp_path_factory, virtual_dataset_folder, tiny_encoder_folder):
    """What earlier commands left: a dataset, an encoder, a tiny trained run, a bag, a scene, a file."""
    pytest.importorskip("transformers")
    root = tmp_path_factory.mktemp("world")
    with pytest.MonkeyPatch.context() as env:
        env.setenv("JAXNAV_CACHE", str(root / "cache"))  # the random encoders built here, for this module
        yield _world(root, virtual_dataset_folder, tiny_encoder_folder)


def _world(root, virtual_dataset_folder, tiny_encoder_folder):
    data = str(root / "data")
    shutil.copytree(virtual_dataset_folder, data)
    run = str(root / "run")
    small = ["--epochs", "2", "--warmup", "1", "--layers", "1", "--d-model", "16", "--heads", "2"]
    assert main(["train", "--data", data, "--encoder", tiny_encoder_folder, "--out", run, *small]) == 0
    bag = str(root / "demo.bag")
    assert main(["record-bag", "--scene", "office-virtual", "--episodes", "1", "--out", bag]) == 0
    text = root / "notes.txt"
    text.write_text("not what was asked for\n")
    bad_yaml = root / "bad.yaml"
    bad_yaml.write_text("a: [1, 2\n")
    return {
        "root": root, "data": data, "encoder": tiny_encoder_folder, "run": run, "bag": bag, "text": str(text),
        "bad_yaml": str(bad_yaml), "small": small,
    }  # fmt: skip


# --- collect ---------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    ("flags", "code", "named"),
    [
        (["--episodes", "0"], 2, ["--episodes", "positive integer"]),
        (["--episodes", "-3"], 2, ["--episodes"]),
        (["--episodes", "many"], 2, ["--episodes", "positive integer"]),
        (["--episodes", "2", "--workers", "0"], 2, ["--workers"]),
        (["--episodes", "2", "--seed", "-1"], 2, ["--seed"]),
        (["--episodes", "2", "--scene", "office-moon"], 1, ["office-moon"]),
    ],
)
def test_collect_refuses_bad_flags(capsys, world, flags, code, named):
    refuse(capsys, ["collect", "--out", world["root"] / "new", *flags], code, *named)
    assert not os.path.exists(world["root"] / "new")


def test_collect_refuses_a_folder_of_another_dataset_or_a_file(capsys, world):
    refuse(capsys, ["collect", "--scene", "office-real", "--episodes", "2", "--out", world["data"]], 1,
           "manifest.json", "office-virtual", kept=[world["data"]])  # fmt: skip
    refuse(capsys, ["collect", "--episodes", "2", "--out", world["text"]], 1, world["text"], kept=[world["text"]])


def test_collect_refuses_a_scene_folder_without_a_scene(capsys, world):
    empty = world["root"] / "no-scene"
    empty.mkdir(exist_ok=True)
    refuse(capsys, ["collect", "--scene", empty, "--episodes", "1", "--out", world["root"] / "x"], 1, "scene")


# --- encode / encoder ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "code", "named"),
    [
        (["--data", "{root}/nowhere"], 1, ["nowhere"]),
        (["--data", "{text}"], 1, ["notes.txt"]),
        (["--data", "{root}"], 1, ["manifest.json"]),
        (["--encoder", "random:vilt-huge"], 1, ["vilt-huge"]),
        (["--encoder", "{root}/no-encoder"], 1, ["no-encoder"]),
        (["--batch-size", "0"], 2, ["--batch-size"]),
        (["--cache", "{text}"], 1, ["notes.txt"]),
    ],
)
def test_encode_refuses(capsys, world, flags, code, named):
    given = {"--data": world["data"], "--encoder": "random:vilt-tiny"}
    flags = [f.format(**world) for f in flags]
    for k, v in zip(flags[::2], flags[1::2], strict=True):
        given[k] = v
    argv = ["encode", *[x for kv in given.items() for x in kv]]
    refuse(capsys, argv, code, *[n.format(**world) for n in named], kept=[world["data"] + "/manifest.json"])


@pytest.mark.parametrize(
    ("argv", "code", "named"),
    [
        (["encoder", "init", "--preset", "vilt-huge", "--out", "{root}/enc"], 1, ["vilt-huge", "vilt-tiny"]),
        (["encoder", "init", "--preset", "vilt-tiny", "--out", "{text}"], 1, ["notes.txt"]),
        (["encoder", "init", "--preset", "vilt-tiny", "--out", "{root}/enc", "--seed", "-2"], 2, ["--seed"]),
        (["encoder", "probe", "--data", "{data}", "--encoder", "random:vilt-tiny", "--images", "0"], 2,
         ["--images"]),
        (["encoder", "probe", "--data", "{root}/nowhere", "--encoder", "random:vilt-tiny"], 1, ["nowhere"]),
        (["encoder", "pretrain", "--data", "{data}", "--out", "{root}/pre", "--steps", "0"], 2, ["--steps"]),
        (["encoder", "pretrain", "--data", "{data}", "--out", "{root}/pre", "--lr", "nan"], 2, ["--lr"]),
        (["encoder", "pretrain", "--data", "{data}", "--out", "{root}/pre", "--mask-prob", "1.5"], 2,
         ["--mask-prob"]),
        (["encoder", "pretrain", "--data", "{data}", "--out", "{root}/pre", "--objectives", "mlm,magic"], 2,
         ["--objectives", "magic"]),
        (["encoder", "pretrain", "--data", "{data}", "--out", "{root}/pre", "--encoder", "random:vilt-tiny",
          "--batch-size", "100000"], 1, ["--batch-size"]),
        (["encoder", "pretrain", "--data", "{data}", "--out", "{run}", "--encoder", "random:vilt-tiny"], 1,
         ["run"]),
    ],
)  # fmt: skip
def test_encoder_tools_refuse(capsys, world, argv, code, named):
    argv = [a.format(**world) for a in argv]
    refuse(capsys, argv, code, *named, kept=[world["run"], world["data"] + "/manifest.json"])
    assert not os.path.exists(world["root"] / "pre") and not os.path.exists(world["root"] / "enc")


# --- train -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "code", "named"),
    [
        ([], 2, ["--data"]),
        (["--data", "{root}/nowhere"], 1, ["nowhere"]),
        (["--data", "{data}", "--epochs", "0"], 2, ["--epochs"]),
        (["--data", "{data}", "--lr", "nan"], 2, ["--lr"]),
        (["--data", "{data}", "--lr", "-1"], 2, ["--lr"]),
        (["--data", "{data}", "--dropout", "1.5"], 2, ["--dropout"]),
        (["--data", "{data}", "--batch-size", "0"], 2, ["--batch-size"]),
        (["--data", "{data}", "--dtype", "float16"], 2, ["--dtype"]),
        (["--data", "{data}", "--head", "magic"], 2, ["--head", "magic"]),
        (["--data", "{data}", "--loss-average", "mean"], 2, ["--loss-average"]),
        (["--data", "{data}", "--val-fraction", "1"], 2, ["--val-fraction"]),
        (["--data", "{data}", "--grad-accum", "3", "--batch-size", "4"], 2, ["--grad-accum", "--batch-size"]),
        (["--data", "{data}", "--devices", "99"], 2, ["--devices", "99"]),
        (["--data", "{data}", "--logger", "paper"], 2, ["--logger"]),
        (["--data", "{data}", "--max-episodes", "0"], 2, ["--max-episodes"]),
        (["--data", "{data}", "--layers", "two"], 2, ["--layers", "invalid int value"]),
        (["--data", "{data}", "--config", "{root}/none.yaml"], 1, ["none.yaml"]),
        (["--data", "{data}", "--config", "{bad_yaml}"], 1, ["bad.yaml"]),
        (["--data", "{data}", "--config", "{text}"], 1, ["notes.txt"]),
        (["--data", "{data}", "--init-from", "{root}/no-run"], 1, ["no-run"]),
        (["--data", "{data}", "--init-from", "{data}"], 1, ["data"]),
        (["--data", "{data}", "--encoder", "random:vilt-huge"], 1, ["vilt-huge"]),
    ],
)
def test_train_refuses_bad_flags_and_files(capsys, world, flags, code, named):
    out = world["root"] / "new-run"
    argv = ["train", "--out", out, "--encoder", world["encoder"], *[f.format(**world) for f in flags]]
    refuse(capsys, argv, code, *[n.format(**world) for n in named], kept=[world["run"]])
    assert not os.path.exists(out)


def test_train_config_file_with_an_unknown_field_names_it(capsys, world):
    config = world["root"] / "typo.yaml"
    config.write_text("epoch: 3\n")
    refuse(capsys, ["train", "--data", world["data"], "--out", world["root"] / "r", "--config", config], 1,
           "--config", "unknown fields ['epoch']", "typo.yaml")  # fmt: skip


def test_train_into_a_run_without_resume_or_with_other_settings(capsys, world):
    base = ["train", "--data", world["data"], "--encoder", world["encoder"], "--out", world["run"], *world["small"]]
    refuse(capsys, base, 1, world["run"], "--resume", kept=[world["run"]])
    line = refuse(capsys, [*base, "--resume", "--d-model", "32"], 1, "d_model: 16 -> 32", kept=[world["run"]])
    assert "meta/metadata" in line  # compared with the record inside the checkpoint


# --- eval ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "code", "named"),
    [
        (["--run", "{root}/no-run"], 1, ["no-run"]),
        (["--run", "{data}"], 1, ["data"]),
        (["--run", "{run}", "--episodes", "0"], 2, ["--episodes"]),
        (["--run", "{run}", "--workers", "0"], 2, ["--workers"]),
        (["--run", "{run}", "--which", "middle"], 2, ["--which"]),
        (["--run", "{run}", "--agents", "policy,oracle"], 2, ["--agents", "oracle"]),
        (["--run", "{run}", "--scene", "office-moon"], 1, ["office-moon"]),
        (["--run", "{run}", "--out", "{root}"], 2, ["--out"]),
        (["--run", "{run}", "--encoder", "random:vilt-tiny:7"], 1, ["random:vilt-tiny:7"]),
        (["--run", "{run}", "--logger", "paper"], 2, ["--logger"]),
        (["--agents", "policy"], 2, ["--run"]),
        (["--run", "{run}", "--episodes", "1000000000000"], 2, ["--episodes 1000000000000", "GiB"]),
    ],
)
def test_eval_refuses_before_driving(capsys, world, flags, code, named):
    argv = ["eval", *[f.format(**world) for f in flags], "--no-pictures"]
    refuse(capsys, argv, code, *[n.format(**world) for n in named], kept=[world["run"]])


# --- import-bag / import-hdf5 / export / record-bag ------------------------------------------------


def _waypoints(world):
    return os.path.join(os.path.dirname(__file__), "..", "jaxnav", "sim", "scenes", "office-virtual", "scene.yaml")


@pytest.mark.parametrize(
    ("change", "code", "named"),
    [
        ({"bags": ["{root}/none.bag"]}, 1, ["none.bag"]),
        ({"bags": ["{text}"]}, 1, ["notes.txt"]),
        ({"--map": "{root}/none.yaml"}, 1, ["none.yaml"]),
        ({"--map": "{bad_yaml}"}, 1, ["bad.yaml"]),
        ({"--waypoints": "{root}/none.yaml"}, 1, ["none.yaml"]),
        ({"--waypoints": "{bad_yaml}"}, 1, ["bad.yaml"]),
        ({"--position-tolerance": "-1"}, 2, ["--position-tolerance"]),
        ({"--yaw-tolerance": "nan"}, 2, ["--yaw-tolerance"]),
        ({"--sensor-tolerance": "inf"}, 2, ["--sensor-tolerance"]),
        ({"--image-topic": "/no/camera"}, 1, ["/no/camera"]),
        ({"--pose-topic": "/odom"}, 1, ["no pose topic '/odom'"]),
        ({"--out": "{data}"}, 1, ["data"]),
    ],
)
def test_import_bag_refuses(capsys, world, change, code, named):
    scene_map = os.path.join(os.path.dirname(_waypoints(world)), "map.yaml")
    given = {"bags": [world["bag"]], "--map": scene_map, "--waypoints": _waypoints(world),
             "--out": str(world["root"] / "imported")}  # fmt: skip
    given.update(change)
    bags = [b.format(**world) for b in given.pop("bags")]
    argv = ["import-bag", *bags, *[x.format(**world) for kv in given.items() for x in kv]]
    refuse(capsys, argv, code, *[n.format(**world) for n in named], kept=[world["bag"], world["data"]])
    assert not os.path.exists(world["root"] / "imported" / "manifest.json")


@pytest.mark.parametrize(
    ("argv", "code", "named"),
    [
        (["import-hdf5", "{root}/none.h5", "--waypoints", "W", "--out", "{root}/h5"], 1, ["none.h5"]),
        (["import-hdf5", "{text}", "--waypoints", "W", "--out", "{root}/h5"], 1, ["notes.txt"]),
        (["export", "--format", "lerobot", "--data", "{data}", "--out", "{root}/lr", "--fps", "0"], 2, ["--fps"]),
        (["export", "--format", "lerobot", "--data", "{root}/nowhere", "--out", "{root}/lr"], 1, ["nowhere"]),
        (["export", "--format", "rlds", "--data", "{data}", "--out", "{root}/lr"], 2, ["--format"]),
        (["export", "--format", "lerobot", "--data", "{data}", "--out", "{run}"], 1, ["run"]),
        (["record-bag", "--episodes", "0", "--out", "{root}/b.bag"], 2, ["--episodes"]),
        (["record-bag", "--episodes", "1", "--out", "{root}/b.bag", "--camera-size", "big"], 2, ["--camera-size"]),
        (["record-bag", "--episodes", "1", "--out", "{root}/b.bag", "--camera-size", "0x10"], 2, ["--camera-size"]),
        (["record-bag", "--episodes", "1", "--out", "{bag}"], 1, ["demo.bag"]),
        (["record-bag", "--episodes", "1", "--out", "{root}/b.bag", "--scene", "office-moon"], 1, ["office-moon"]),
    ],
)
def test_import_export_and_record_refuse(capsys, world, argv, code, named):
    argv = [a.format(**world) if a != "W" else _waypoints(world) for a in argv]
    refuse(capsys, argv, code, *[n.format(**world) for n in named], kept=[world["bag"], world["run"]])
    for made in ("h5", "lr", "b.bag"):
        assert not os.path.exists(world["root"] / made)


# --- scene / view / demo ---------------------------------------------------------------------------


def test_scene_commands_refuse(capsys, world):
    root = world["root"]
    refuse(capsys, ["scene", "init", "--map", root / "none.yaml", "--out", root / "s"], 1, "none.yaml")
    refuse(capsys, ["scene", "init", "--map", world["bad_yaml"], "--out", root / "s"], 1, "bad.yaml")
    if os.path.isfile(HOUSE):
        refuse(capsys, ["scene", "init", "--map", HOUSE, "--out", world["data"]], 1, "data", kept=[world["data"]])
    refuse(capsys, ["scene", "check", root / "nowhere"], 1, "nowhere")
    refuse(capsys, ["scene", "check", world["bad_yaml"]], 1, "bad.yaml")
    assert not os.path.exists(root / "s")


def test_a_scene_file_with_a_field_of_the_wrong_kind_names_it(capsys, world):
    folder = world["root"] / "scene-typo"
    shutil.copytree(os.path.dirname(_waypoints(world)), folder, dirs_exist_ok=True)
    text = (folder / "scene.yaml").read_text().replace("start_jitter: 0.25", "start_jitter: lots")
    (folder / "scene.yaml").write_text(text)
    refuse(capsys, ["scene", "check", folder], 1, "start_jitter")
    (folder / "scene.yaml").write_text(text.replace("start_jitter: lots", "start_jitter: 0.25").replace(
        "  - 1.3\n  - 6.6\n", "  - 1.3\n"))  # fmt: skip
    refuse(capsys, ["scene", "check", folder], 1, "pose")


@pytest.mark.parametrize(
    ("argv", "code", "named"),
    [
        (["view", "{root}/nowhere", "--out", "{root}/v.rrd"], 1, ["nowhere"]),
        (["view", "{data}", "--out", "{root}/v.rrd", "--episodes", "0"], 2, ["--episodes"]),
        (["view", "{data}", "--out", "{root}"], 2, ["--out"]),
        (["view", "{text}", "--out", "{root}/v.rrd"], 1, ["notes.txt"]),
        (["demo", "--workers", "0", "--out", "{root}/demo"], 2, ["--workers"]),
        (["demo", "--pretrain-steps", "-1", "--out", "{root}/demo"], 2, ["--pretrain-steps"]),
        (["demo", "--encoder", "random:vilt-huge", "--out", "{root}/demo"], 1, ["vilt-huge"]),
    ],
)
def test_view_and_demo_refuse(capsys, world, argv, code, named):
    pytest.importorskip("rerun")
    argv = [a.format(**world) for a in argv]
    refuse(capsys, argv, code, *[n.format(**world) for n in named], kept=[world["data"]])
    assert not os.path.exists(world["root"] / "v.rrd") and not os.path.exists(world["root"] / "demo")


@pytest.mark.parametrize(
    "flags, code, named",
    [
        (["--run", "{root}/nowhere"], 1, ["nowhere"]),
        (["--run", "{run}", "--port", "70000"], 2, ["--port"]),
        (["--run", "{run}", "--port", "-1"], 2, ["--port"]),
        (["--run", "{run}", "--max-batch", "0"], 2, ["--max-batch"]),
        (["--run", "{run}", "--max-message-mb", "nan"], 2, ["--max-message-mb"]),
        (["--run", "{run}", "--session-timeout-s", "0"], 2, ["--session-timeout-s"]),
        (["--run", "{run}", "--which", "first"], 2, ["--which"]),
        (["--run", "{run}", "--host", "10.0.0.2"], 2, ["--host 10.0.0.2", "--token-file"]),
        (["--run", "{run}", "--token-file", "{root}/no-token"], 1, ["--token-file", "no-token"]),
        (["--run", "{run}", "--token-file", "{root}/short-token"], 1, ["--token-file", "at least 16 characters"]),
        (["--run", "{data}"], 1, ["no last/ checkpoints in {data}"]),
    ],
)
def test_serve_refuses_before_listening(capsys, world, flags, code, named):
    (world["root"] / "short-token").write_text("secret\n")
    refuse(capsys, ["serve", *[f.format(**world) for f in flags]], code, *[n.format(**world) for n in named],
           kept=[world["run"]])  # fmt: skip


# --- damaged files the commands read ---------------------------------------------------------------


def _damaged_copy(world, name, damage):
    folder = world["root"] / name
    if not folder.exists():
        shutil.copytree(world["data"], folder)
        damage(folder)
    return folder


@pytest.mark.parametrize(
    ("damage", "named"),
    [
        (lambda f: (f / "manifest.json").write_text("{"), ["manifest.json"]),
        (lambda f: shutil.rmtree(f / "vocabulary"), ["vocabulary"]),
        (lambda f: (f / "episodes" / "000001" / "episode.json").write_text("[]"), ["000001", "episode.json"]),
        (lambda f: json.dump({**json.load(open(f / "episodes" / "000000" / "episode.json")), "actions": [99]},
                             open(f / "episodes" / "000000" / "episode.json", "w")), ["000000", "actions"]),
        (lambda f: next((f / "episodes" / "000002").glob("*.png")).write_bytes(b"not a png"), ["000002"]),
    ],
)  # fmt: skip
def test_a_damaged_dataset_is_named_file_and_field(capsys, world, damage, named):
    folder = _damaged_copy(world, f"damaged-{named[-1].replace('.', '-')}", damage)
    refuse(capsys, ["encode", "--data", folder, "--encoder", "random:vilt-tiny"], 1, *named, kept=[folder])


# --- the library, as a Python caller gets it ---------------------------------------------------------


def test_env_options_are_checked_by_name():
    from jaxnav.errors import ArgumentError
    from jaxnav.sim import make_env

    env = make_env("office-virtual")
    for options, named in (
        ({"cone_present": "yes"}, "cone_present"),
        ({"door": False}, "door"),
        ({"task": "Fly to the moon."}, "task"),
    ):
        with pytest.raises(ArgumentError, match=named):
            env.reset(seed=0, options=options)
    with pytest.raises(ArgumentError, match="action"):
        env.reset(seed=0)
        env.step(99)
