"""Every `jaxnav` command the README and the docs show parses as written with today's flags, and the
README's mission (its five commands) runs end to end, at a tiny size."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil

import pytest
from doc_blocks import bash_lines

from jaxnav.cli import build_parser, main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def shell_lines(page: str, section: str | None = None) -> list[list[str]]:
    """The words of each line bash_lines gives (comments cut), blank lines left out."""
    return [w for w in (shlex.split(x, comments=True) for x in bash_lines(page, section)) if w]


def write_waypoints(path: str, waypoints: list[dict]) -> None:
    """The user's edit of a scene.yaml the guides show as `$EDITOR`: its waypoints set."""
    import yaml

    doc = yaml.safe_load(open(path))
    doc["waypoints"] = waypoints
    yaml.safe_dump(doc, open(path, "w"), sort_keys=False)


def shown_commands() -> list[tuple[str, list[str]]]:
    """(page, argv) of each `jaxnav ...` line in a ```bash block of README.md and docs/ (continuations
    joined, comments cut); lines with placeholders (<RUN>, ...) are left out."""
    pages = [os.path.join(ROOT, "README.md")]
    for folder, _, files in os.walk(os.path.join(ROOT, "docs")):
        if os.path.basename(folder) != "results":
            pages += sorted(os.path.join(folder, f) for f in files if f.endswith(".md"))
    found = []
    for page in pages:
        for words in shell_lines(os.path.relpath(page, ROOT)):
            if words[0] != "jaxnav" or any("<" in w or w in ("...", "[...]") for w in words):
                continue
            found.append((os.path.relpath(page, ROOT), words[1:]))
    return found


def test_every_shown_command_parses(capsys):
    commands = shown_commands()
    assert len(commands) >= 30  # the README and the guides show this many
    parser = build_parser()
    refused = []
    for page, argv in commands:
        try:
            parser.parse_args(argv)
        except SystemExit:
            refused.append(f"{page}: jaxnav {' '.join(argv)}: {capsys.readouterr().err.strip().splitlines()[-1]}")
    assert not refused, "\n".join(refused)


def test_a_stale_flag_would_be_caught(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--data", "d", "--out", "r", "--n-layers", "3"])
    assert "--n-layers" in capsys.readouterr().err


TINY = {  # the README's sizes, made tiny: flag -> value
    "--episodes": "3",
    "--encoder": "random:vilt-tiny",
    "--workers": "1",
}


TINY_TRAIN = ["--epochs", "2", "--warmup", "1", "--layers", "1", "--d-model", "16", "--heads", "2"]


def guide_commands(page: str) -> list[tuple[dict[str, str], list[str]]]:
    """(environment, argv) of each `jaxnav` line in the page's bash blocks, in order: `VAR=value`
    before the command is its environment."""
    found = []
    for words in shell_lines(page):
        env = {}
        while words and re.fullmatch(r"[A-Z_]+=\S*", words[0]):
            key, _, value = words.pop(0).partition("=")
            env[key] = value
        if words[:1] == ["jaxnav"]:
            found.append((env, words[1:]))
    return found


def tiny(argv: list[str], swaps: dict[str, str]) -> list[str]:
    """The command at a tiny size: a word swapped (`swaps`) or a flag's value (TINY), a repository path
    made absolute, a short policy for training, no pictures for evaluation."""
    out = []
    for prev, word in zip(["", *argv[:-1]], argv, strict=True):
        word = swaps.get(word, TINY.get(prev, word))
        out.append(os.path.join(ROOT, word) if word.startswith("jaxnav/") else word)
    if out[0] == "train":
        out += TINY_TRAIN + ([] if "--encoder" in out else ["--encoder", "random:vilt-tiny"])
    if out[0] == "eval":
        out += ["--no-pictures"] + ([] if "--episodes" in out else ["--episodes", "2"])
    return out


@pytest.mark.slow
def test_the_readmes_mission_runs(tmp_path, monkeypatch):
    """The five commands as the README writes them, in a fresh folder, with tiny sizes swapped in (and a
    short training); each exits 0 and leaves what the next one reads."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("JAXNAV_CACHE", str(tmp_path / "cache"))
    commands = [w[1:] for w in shell_lines("README.md", "## The mission in five commands") if w[0] == "jaxnav"]
    assert [c[0] for c in commands] == ["collect", "encode", "train", "eval", "view"]
    for argv in commands:
        assert main(tiny(argv, {})) == 0, argv
    assert os.path.getsize("episodes.rrd") > 0


@pytest.mark.slow
def test_the_your_building_guide_runs(tmp_path, monkeypatch, shared_map):
    """docs/guides/your-building.md's commands on a real map, with two waypoints written where the
    guide has the user edit scene.yaml, and a tiny collection."""
    house = shared_map("aws_small_house")
    import yaml

    monkeypatch.chdir(tmp_path)
    for words in shell_lines("docs/guides/your-building.md"):
        if words[0] == "$EDITOR":  # the user's edit: two waypoints beside the start init chose
            x, y, _ = yaml.safe_load(open(words[1]))["start"]
            write_waypoints(words[1], [
                {"name": f"spot{i}", "description": f"the spot {i}", "pose": [x + dx, y, 0.0], "label": f"spot {i}"}
                for i, dx in enumerate((0.3, -0.3))
            ])  # fmt: skip
            continue
        argv = [{"my_floor.yaml": house, "100": "2"}.get(w, w) for w in words[1:]]
        assert main(argv) == 0, argv
    assert os.path.isfile("scenes/lab/check.png")
    assert len(os.listdir("data/lab/episodes")) == 2


# --- the guides' commands, at a tiny size --------------------------------------------------------


def collect_real(episodes: int = 3) -> None:
    """What the getting-started page leaves for the guides: data/real, collected in office-real."""
    assert main(["collect", "--scene", "office-real", "--episodes", str(episodes), "--out", "data/real"]) == 0


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("JAXNAV_CACHE", str(tmp_path / "cache"))
    return tmp_path


@pytest.mark.slow
def test_the_robot_recordings_guide_runs(in_tmp):
    """A bag recorded from the simulator, imported, encoded, trained, evaluated and exported as the
    guide writes it; the paper's HDF5 file is written from the imported episodes (tests/seed_files.py)."""
    pytest.importorskip("rosbags"), pytest.importorskip("h5py"), pytest.importorskip("pyarrow")
    from seed_files import write_seed_file

    from jaxnav.data.episodes import read_dataset

    commands = guide_commands("docs/guides/robot-recordings.md")
    assert [argv[0] for _, argv in commands] == [
        "record-bag", "import-bag", "encode", "train", "eval", "export", "import-hdf5"]  # fmt: skip
    for _, argv in commands:
        if argv[0] == "import-hdf5":
            os.rename(write_seed_file(str(in_tmp), read_dataset("data/bag")), "recordings.h5")
        swaps = {"waypoints.yaml": "jaxnav/sim/scenes/office-real/scene.yaml"}
        assert main(tiny(argv, swaps)) == 0, argv
    bag, seed = read_dataset("data/bag"), read_dataset("data/seed")
    assert len(bag.episodes) == len(seed.episodes) == 3
    assert [e.actions for e in seed.episodes] == [e.actions for e in bag.episodes]
    assert os.path.isfile("runs/bag/eval/office-real-last.json")
    assert json.load(open("lerobot/bag/meta/info.json"))["total_episodes"] == 3


@pytest.mark.slow
def test_the_training_at_scale_guide_runs(in_tmp):
    """Fine-tuning (options re-encoded inside the step and every 15 steps), micro-batches, four devices
    in bf16 (in a process with four CPU devices) and the memory analysis (which writes no run)."""
    import subprocess
    import sys

    collect_real()
    commands = guide_commands("docs/guides/training-at-scale.md")
    assert len(commands) == 5 and all(argv[0] == "train" for _, argv in commands)
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "PYTHONPATH": ROOT}
    for _, argv in commands:
        if "--devices" not in argv:
            assert main(tiny(argv, {})) == 0, argv
            continue
        cmd = [sys.executable, "-m", "jaxnav.cli", *tiny(argv, {})]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, (argv, done.stderr[-3000:])
    assert not os.path.exists("runs/x")  # --memory compiles the step and trains nothing
    for run in ("runs/tuned", "runs/tuned-15", "runs/big", "runs/dp"):
        assert os.path.isdir(os.path.join(run, "last")), run


@pytest.mark.slow
def test_the_around_a_run_guide_runs(in_tmp, monkeypatch):
    """Training to TensorBoard, pretraining to an offline W&B run, evaluation into the run's tracker, and
    both `jaxnav view` commands (without --spawn, which opens the viewer)."""
    pytest.importorskip("tensorboardX"), pytest.importorskip("wandb"), pytest.importorskip("rerun")
    pytest.importorskip("transformers")
    from tracking_readers import tensorboard_scalars

    collect_real()
    commands = guide_commands("docs/guides/around-a-run.md")
    assert [argv[0] for _, argv in commands] == ["train", "encoder", "eval", "view", "view"]
    for env, argv in commands:
        for key, value in env.items():
            monkeypatch.setenv(key, value)
        argv = tiny([w for w in argv if w != "--spawn"], {})
        if argv[0] == "encoder":  # a tiny pretraining: a small encoder, two steps
            argv += ["--encoder", "random:vilt-tiny", "--steps", "2", "--warmup", "1", "--batch-size", "4"]
        assert main(argv) == 0, argv
    assert tensorboard_scalars("runs/real/tensorboard/train")
    assert os.listdir("encoders/office/pretrain/wandb")  # the offline W&B run, beside the pretraining's files
    assert os.path.getsize("real.rrd") > 0 and os.path.getsize("eval.rrd") > 0


@pytest.mark.slow
def test_the_getting_started_page_runs(in_tmp):
    """Collect, a random encoder written as HF writes one, encode, train and evaluate with pictures, as
    docs/getting-started.md writes them (tiny sizes)."""
    pytest.importorskip("transformers")
    commands = guide_commands("docs/getting-started.md")
    assert [argv[0] for _, argv in commands] == ["collect", "encoder", "encode", "train", "eval"]
    for _, argv in commands:
        argv = tiny(argv, {"vilt-small": "vilt-tiny", "random:vilt-small": "random:vilt-tiny"})
        if argv[0] == "eval":
            argv.remove("--no-pictures")  # the page draws them
        assert main(argv) == 0, argv
    assert os.path.isfile("encoders/vilt-small/config.json")  # the folder keeps the page's name
    assert json.load(open("runs/real/eval.json"))["episodes"] == 3
    assert any(f.endswith(".png") for _, _, fs in os.walk("runs/real/pictures") for f in fs)


@pytest.mark.slow
def test_the_readmes_robot_and_building_block_runs(in_tmp):
    """README's "Your robot, your building": the robot's bags stand in as simulated office-real
    recordings on office-real's map (floor.yaml), the edit writes office-real's waypoints into the new
    scene, the shell expands the glob; then the block as written, tiny."""
    pytest.importorskip("rosbags"), pytest.importorskip("transformers")
    import glob

    import yaml

    from jaxnav.sim.scene import BUILTIN

    real = os.path.join(BUILTIN, "office-real")
    shutil.copy(os.path.join(real, "map.yaml"), "floor.yaml")
    image = yaml.safe_load(open("floor.yaml"))["image"]
    shutil.copy(os.path.join(real, image), image)
    # three seeded episodes visit every office-real waypoint, so each gets its image from the recording
    assert main(["record-bag", "--scene", "office-real", "--episodes", "3", "--out", "robot_runs/a.bag"]) == 0
    for words in shell_lines("README.md", "## Your robot, your building"):
        if words[0] == "$EDITOR":
            write_waypoints(words[1], yaml.safe_load(open(os.path.join(real, "scene.yaml")))["waypoints"])
            continue
        argv = [x for w in words[1:] for x in (sorted(glob.glob(w)) if "*" in w else [w])]
        assert main(tiny(argv, {"200": "2"})) == 0, argv
    assert len(os.listdir("data/robot/episodes")) == 3 and len(os.listdir("data/floor/episodes")) == 2
    assert os.path.isdir("runs/floor/last")
