"""Run tracking: the rows a run writes to metrics.jsonl, mirrored to TensorBoard or Weights & Biases.

    tracker = open_tracker("tensorboard", run_dir, "train", config, kept_rows)
    tracker.log_row({"step": 40, "epoch": 4, "lr": 1e-3, "train": {"loss": 0.7}})  # -> train/loss @ 40
    tracker.close()

metrics.jsonl stays the record of a run (resume, the curves and the tables read it); a tracker shows the
same rows where users already look. A row becomes scalars by flattening its nested keys with "/"
("train/loss", "val/step_accuracy", "lr", "system/step_time_s"), logged at the row's "step".

A resumed run drops the rows of steps its checkpoint had not reached and trains them again, so a tracker
is opened with the rows metrics.jsonl kept: TensorBoard's folder for the job is written afresh from them
(each step appears once, as in the log), and W&B resumes its run by the id stored in the run folder,
logging only the steps it has not seen. W&B cannot resume offline; an offline resume starts a new
offline run of the same id holding every kept row, which `wandb sync` merges into the one run.

This module is at the bottom of jaxnav (train and encoders both use it) and imports neither writer
until a tracker of that kind is opened: both are optional extras (`pip install 'jaxnav[track]'`).
"""

from __future__ import annotations

import json
import math
import os
import resource
import secrets
import shutil
from collections.abc import Iterable, Mapping
from typing import Any, Literal, get_args

from jaxnav.atomic import write_text
from jaxnav.errors import ArgumentError

Logger = Literal["none", "tensorboard", "wandb"]
LOGGERS: tuple[str, ...] = get_args(Logger)


class TrackingError(ArgumentError):
    """A logger that is unknown or whose package is missing (the message names the flag)."""


def check_logger(kind: str) -> str:
    """kind itself, or TrackingError naming --logger and the choices."""
    if kind not in LOGGERS:
        raise TrackingError(f"--logger {kind!r}: expected one of {', '.join(LOGGERS)}")
    return kind


def row_scalars(row: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """A metrics.jsonl row's numbers under "/"-joined keys; "step" is the x axis, not a scalar."""
    out: dict[str, float] = {}
    for key, value in row.items():
        name = f"{prefix}/{key}" if prefix else str(key)
        if not prefix and key == "step":
            continue
        if isinstance(value, Mapping):
            out.update(row_scalars(value, name))
        elif isinstance(value, int | float) and not isinstance(value, bool):
            out[name] = float(value)
    return out


def flat_config(config: Mapping[str, Any], prefix: str = "") -> dict[str, bool | int | float | str]:
    """A nested config as TensorBoard's hyperparameters take it: scalars kept, lists and None as JSON."""
    out: dict[str, bool | int | float | str] = {}
    for key, value in config.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(flat_config(value, name))
        elif isinstance(value, bool | int | float | str):
            out[name] = value
        else:
            out[name] = json.dumps(value)
    return out


def system_stats(step_time_s: float) -> dict[str, float]:
    """What a row records of the machine: wall time per step, the process's peak resident memory and,
    where the backend reports it (GPU, TPU; not the CPU), the first device's peak memory in use."""
    import jax

    stats = {
        "step_time_s": float(step_time_s),
        "host_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,  # Linux: kB
    }
    device = jax.local_devices()[0].memory_stats() or {}
    if "peak_bytes_in_use" in device:
        stats["device_peak_mb"] = device["peak_bytes_in_use"] / 2**20
    return stats


class Tracker:
    """The "none" logger, and the interface of the others."""

    def log_row(self, row: Mapping[str, Any]) -> None:
        """Log a metrics.jsonl row (it has a "step")."""

    def log_summary(self, scalars: Mapping[str, float], step: int) -> None:
        """Log a run's closing numbers (a closed-loop evaluation's report) at the run's step."""

    def close(self) -> None:
        """Flush and finish."""


class TensorBoardTracker(Tracker):
    """Event files in `folder` (tensorboardX: no TensorFlow), written afresh from the kept rows."""

    def __init__(self, folder: str, config: Mapping[str, Any], rows: Iterable[Mapping[str, Any]]):
        try:
            from tensorboardX import SummaryWriter
            from tensorboardX.summary import hparams
        except ImportError as e:
            raise TrackingError("--logger tensorboard needs tensorboardX: pip install 'jaxnav[track]'") from e
        shutil.rmtree(folder, ignore_errors=True)  # the kept rows are logged again below
        self.writer = SummaryWriter(folder, flush_secs=10)
        for summary in hparams(flat_config(config), {}):  # experiment, session start, session end
            self.writer.file_writer.add_summary(summary)
        self.writer.add_text("config", "```\n" + json.dumps(config, indent=1, default=str) + "\n```", 0)
        for row in rows:
            self._scalars(row_scalars(row), int(row["step"]))
        self.writer.flush()

    def _scalars(self, scalars: Mapping[str, float], step: int) -> None:
        for tag, value in scalars.items():
            self.writer.add_scalar(tag, value, step)

    def log_row(self, row: Mapping[str, Any]) -> None:
        self._scalars(row_scalars(row), int(row["step"]))
        self.writer.flush()

    def log_summary(self, scalars: Mapping[str, float], step: int) -> None:
        self._scalars(scalars, step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class WandbTracker(Tracker):
    """A W&B run (its own client; WANDB_MODE=offline needs no network) whose id lives in the run folder,
    so a resume, and `jaxnav eval` of the run, continue the same run."""

    def __init__(self, run_dir: str, job: str, config: Mapping[str, Any], rows: Iterable[Mapping[str, Any]]):
        try:
            import wandb
        except ImportError as e:
            raise TrackingError("--logger wandb needs wandb: pip install 'jaxnav[track]'") from e
        id_path = os.path.join(run_dir, f"wandb-{job}.id")
        run_id = (
            open(id_path).read().strip() if os.path.isfile(id_path) else secrets.token_hex(4)
        )  # an identifier, not a computation
        self.run = wandb.init(
            project=os.environ.get("WANDB_PROJECT", "jaxnav"),
            dir=run_dir,
            id=run_id,
            name=f"{os.path.basename(os.path.abspath(run_dir))}-{job}",
            job_type=job,
            resume="allow",
            config=dict(config),
            settings=wandb.Settings(console="off", silent=True),
        )
        write_text(id_path, run_id + "\n")
        seen = self.run.step  # the next step of a resumed run; 0 for a new (or offline) one
        for row in rows:
            if int(row["step"]) >= seen:
                self.run.log(row_scalars(row), step=int(row["step"]))

    def log_row(self, row: Mapping[str, Any]) -> None:
        self.run.log(row_scalars(row), step=int(row["step"]))

    def log_summary(self, scalars: Mapping[str, float], step: int) -> None:
        # The run's history may already be past `step`, and W&B drops steps it has passed: a summary.
        self.run.summary.update({k: v for k, v in scalars.items() if math.isfinite(v)})

    def close(self) -> None:
        self.run.finish()


def open_eval_tracker(kind: str, run_dir: str, name: str, config: Mapping[str, Any]) -> Tracker:
    """Where an evaluation of a run is logged: TensorBoard's <run_dir>/tensorboard/<name>/ (written
    afresh on a rerun), or the summary of the run's own W&B training run."""
    return open_tracker(kind, run_dir, "train" if kind == "wandb" else name, config)


def open_tracker(
    kind: str, run_dir: str, job: str, config: Mapping[str, Any], rows: Iterable[Mapping[str, Any]] = ()
) -> Tracker:
    """A tracker of kind (LOGGERS) for one job of a run ("train", "pretrain", "eval-<scene>"), holding
    the rows given (the ones metrics.jsonl kept) before any new one. TensorBoard writes
    <run_dir>/tensorboard/<job>/; W&B writes <run_dir>/wandb/ and keeps its run id in the run folder."""
    check_logger(kind)
    if kind == "tensorboard":
        return TensorBoardTracker(os.path.join(run_dir, "tensorboard", job), config, rows)
    if kind == "wandb":
        return WandbTracker(run_dir, job, config, rows)
    return Tracker()
