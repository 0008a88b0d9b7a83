"""--logger tensorboard|wandb: the event files and the offline W&B run hold what metrics.jsonl holds."""

import dataclasses
import glob
import json
import os

import pytest
from tiny_fit import POLICY, TRAIN, episodes
from tracking_readers import (
    tensorboard_hparams,
    tensorboard_scalars,
    wandb_config,
    wandb_history,
    wandb_summary,
)

from jaxnav.settings import ConfigError
from jaxnav.tracking import TrackingError, check_logger, flat_config, open_tracker, row_scalars
from jaxnav.train import fit


def metrics_rows(run):
    return [json.loads(line) for line in open(os.path.join(run, "metrics.jsonl"))]


def expected_scalars(rows):
    return {(tag, r["step"]): v for r in rows for tag, v in row_scalars(r).items()}


def test_rows_flatten_to_slash_tags_and_configs_to_hyperparameters():
    row = {"epoch": 2, "step": 40, "lr": 1e-3, "train": {"loss": 0.5, "n": 3}, "val": {"ok": True}, "note": "x"}
    assert row_scalars(row) == {"epoch": 2.0, "lr": 1e-3, "train/loss": 0.5, "train/n": 3.0}
    flat = flat_config({"a": {"b": 1, "c": [1, 2], "d": None}, "e": "s"})
    assert flat == {"a.b": 1, "a.c": "[1, 2]", "a.d": "null", "e": "s"}
    with pytest.raises(TrackingError, match="--logger 'tb': expected one of none, tensorboard, wandb"):
        check_logger("tb")
    with pytest.raises(ConfigError, match="TrainConfig.logger 'tb': expected one of"):
        dataclasses.replace(TRAIN, logger="tb")


@pytest.mark.slow
def test_tensorboard_holds_every_metrics_row_once_across_a_resume(tmp_path):
    train, val = episodes(40, 0), episodes(8, 1)
    cfg = dataclasses.replace(TRAIN, logger="tensorboard")
    run = str(tmp_path / "run")
    fit(POLICY, dataclasses.replace(cfg, max_train_steps=7), train, val, run)  # stops inside epoch 1
    first = tensorboard_scalars(os.path.join(run, "tensorboard", "train"))
    assert {s for _, s in first} == {5}  # epoch 0's row only
    fit(POLICY, cfg, train, val, run)
    rows = metrics_rows(run)
    assert [r["step"] for r in rows] == [5, 10, 15]
    logged = tensorboard_scalars(os.path.join(run, "tensorboard", "train"))
    assert logged == pytest.approx(expected_scalars(rows))
    tags = {t for t, _ in logged}
    assert {"lr", "train/loss", "val/step_accuracy", "system/step_time_s", "system/host_peak_rss_mb"} <= tags
    hparams = tensorboard_hparams(os.path.join(run, "tensorboard", "train"))
    assert hparams["policy_config.d_model"] == 32 and hparams["train_config.batch_size"] == 8
    assert hparams["train_config.optimizer.schedule.peak_lr"] == pytest.approx(3e-3)


# Run in a fresh process, as `jaxnav train --logger wandb` is: W&B keeps a per-process singleton (its
# settings and service connection), and a suite process that earlier tests have used can leave it in a
# state where an offline run's records never reach its file.
WANDB_RUN = """
import dataclasses, sys
sys.path.insert(0, {tests!r})
from tiny_fit import POLICY, TRAIN, episodes
from jaxnav.tracking import open_tracker
from jaxnav.train import fit

fit(POLICY, dataclasses.replace(TRAIN, logger="wandb"), episodes(40, 0), episodes(8, 1), {run!r})
# An evaluation's report goes to the summary of the same run (offline: a new folder of that id).
tracker = open_tracker("wandb", {run!r}, "train", {{}})
tracker.log_summary({{"eval/office-real/policy/success_rate": 0.75}}, step=15)
tracker.close()
"""


@pytest.mark.slow
def test_wandb_offline_run_holds_the_config_and_the_same_scalars(tmp_path):
    import subprocess
    import sys

    pytest.importorskip("wandb")
    run = str(tmp_path / "run")
    env = {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true"}
    code = WANDB_RUN.format(tests=os.path.dirname(os.path.abspath(__file__)), run=run)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_id = open(os.path.join(run, "wandb-train.id")).read().strip()
    folders = sorted(glob.glob(os.path.join(run, "wandb", f"offline-run-*-{run_id}")))
    assert len(folders) == 2  # the training run, and the evaluation's summary in a new folder of that id
    with_history = [f for f in folders if wandb_history(f)]
    (folder,) = with_history
    (evaluation,) = set(folders) - {folder}
    history = wandb_history(folder)
    rows = metrics_rows(run)
    assert sorted(history) == [r["step"] for r in rows]
    for r in rows:
        assert history[r["step"]] == pytest.approx(row_scalars(r))
    config = wandb_config(folder)
    assert config["policy_config"]["d_model"] == 32
    assert config["train_config"]["optimizer"]["schedule"]["peak_lr"] == pytest.approx(3e-3)
    assert wandb_summary(evaluation)["eval/office-real/policy/success_rate"] == 0.75


def test_a_missing_tracker_package_is_one_clear_line(tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_tensorboardx(name, *args, **kwargs):
        if name.startswith("tensorboardX"):
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tensorboardx)
    with pytest.raises(TrackingError, match=r"--logger tensorboard needs tensorboardX: pip install 'jaxnav\[track\]'"):
        open_tracker("tensorboard", str(tmp_path), "train", {})
