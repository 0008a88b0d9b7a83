"""A run folder written before the config tree (tests/fixtures/run-before-config-tree, its record flat:
`layers`, `epochs`, `lr`, ...) loads, evaluates and resumes with today's code."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from jaxnav.cli import main
from jaxnav.data.episodes import collect
from jaxnav.train.checkpoint import checkpoint_steps, load_run

FIXTURE = os.path.join(os.path.dirname(__file__), "..", "fixtures", "run-before-config-tree")
# The command the run was trained with (the fixture's README), less --max-train-steps: resuming it
# trains on to the end of its epochs.
COMMAND = ["--data", "data", "--encoder", "random:vilt-tiny", "--out", "run", "--epochs", "3", "--warmup", "1",
           "--layers", "1", "--d-model", "16", "--heads", "2", "--batch-size", "2"]  # fmt: skip


@pytest.fixture
def old_run(tmp_path, monkeypatch):
    """The fixture's run moved into tmp_path beside its dataset, collected again from the same seeds."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("JAXNAV_CACHE", str(tmp_path / "cache"))
    collect("office-virtual", 3, "data", seed=5, progress=False)
    shutil.copytree(FIXTURE, "run", ignore=shutil.ignore_patterns("README.md"))
    moved = 0
    for folder, _, files in os.walk("run"):
        for name in files:
            path = os.path.join(folder, name)
            try:
                text = open(path).read()
            except UnicodeDecodeError:
                continue  # orbax's array files hold no paths
            if "@ROOT@" in text:
                open(path, "w").write(text.replace("@ROOT@", str(tmp_path)))
                moved += 1
    assert moved >= 3  # config.json and both checkpoints' metadata
    return tmp_path


def _stored_command() -> dict:
    return json.load(open("run/config.json"))["run"]["command"]


@pytest.mark.slow
def test_an_old_run_loads_evaluates_and_resumes(old_run, capsys):
    assert "layers" in _stored_command()  # the old, flat record
    policy, _, meta, encoder_params = load_run("run", "last")
    assert (policy.config.n_layers, policy.config.d_model, encoder_params) == (1, 16, None)
    assert meta["run"]["encoder"] == "random:vilt-tiny"
    assert main(["eval", "--run", "run", "--episodes", "1", "--agents", "policy", "--no-pictures",
                 "--out", "eval.json"]) == 0  # fmt: skip
    report = json.load(open("eval.json"))
    assert report["policy"]["episodes"] == 1 and report["run"]["step"] == 2
    assert checkpoint_steps("run/last")[-1] == 2  # it stopped at --max-train-steps 2
    refused = main(["train", *COMMAND, "--resume", "--layers", "2"])
    assert refused == 1 and "policy_config.n_layers: 1 -> 2" in capsys.readouterr().err
    assert main(["train", *COMMAND, "--resume"]) == 0
    assert checkpoint_steps("run/last")[-1] == 3  # 2 train episodes, batch 2: one step an epoch, 3 epochs
    rows = [json.loads(line) for line in open("run/metrics.jsonl")]
    assert [r["epoch"] for r in rows] == [0, 1, 2]
    assert "n_layers" in json.load(open("run/config.json"))["policy_config"]
    assert "layers" not in _stored_command()  # the resumed run records today's layout
