"""The epoch loop: bucketed batches -> train_step, validation, checkpoints, a JSONL log.

Data order is a function of (seed, epoch) and dropout noise of (seed, step), so a run stopped at any
step and resumed from its checkpoint continues exactly as if it had never stopped.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import time
from collections.abc import Iterator, Sequence
from typing import Any, Literal

import jax
import numpy as np
from flax import traverse_util
from tqdm.auto import tqdm

from jaxnav.atomic import read_jsonl, write_json, write_text
from jaxnav.data.batching import (
    DEFAULT_OPTION_BUCKETS,
    DEFAULT_STEP_BUCKETS,
    batch_shape,
    epoch_order,
    num_batches,
)
from jaxnav.errors import ResumeError
from jaxnav.policy import Policy, PolicyConfig
from jaxnav.settings import check_choice, check_int, refuse
from jaxnav.tracking import LOGGERS, Logger, Tracker, open_tracker, system_stats
from jaxnav.train.checkpoint import Checkpointer, checkpoint_steps, stored_run_record
from jaxnav.train.optim import OptimizerConfig, make_optimizer
from jaxnav.train.schedule import lr_schedule
from jaxnav.train.sharding import data_mesh, local_rows, replicate, round_to_devices, shard_batch
from jaxnav.train.steps import TokenPolicy, TrainState, summarize, train_step
from jaxnav.train.teacher_forced import evaluate


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    batch_size: int = 32  # episodes per optimizer step (the global batch, over all micro-batches and devices)
    grad_accum: int = 1  # micro-batches the global batch is split into; their gradients are summed
    devices: int | None = None  # data-parallel over the first N visible devices (default: all)
    epochs: int | None = None  # epochs to train; None: as long as the schedule (warmup + cosine, every round)
    max_train_steps: int | None = None  # stop early at this global step (the run stays resumable)
    seed: int | None = 0  # the policy's init, dropout and data order (and a RunConfig's split)
    optimizer: OptimizerConfig = OptimizerConfig()
    loss_average: Literal["episode", "step"] = "episode"  # what the loss averages over; see TrainState
    checkpoint_every: int = 500  # steps between checkpoints (and one at the end of every epoch)
    keep_checkpoints: int = 3  # the newest checkpoints kept
    eval_every: int = 1  # epochs between validation passes
    step_buckets: tuple[int, ...] = DEFAULT_STEP_BUCKETS  # episode lengths batches are padded to
    option_buckets: tuple[int, ...] = DEFAULT_OPTION_BUCKETS  # option counts batches are padded to
    progress: bool = True  # show a progress bar
    logger: Logger = "none"  # also mirror metrics.jsonl to "tensorboard" or "wandb" (jaxnav.tracking)

    def __post_init__(self) -> None:
        for name in ("batch_size", "grad_accum", "checkpoint_every", "keep_checkpoints", "eval_every"):
            check_int(self, name)
        for name in ("devices", "epochs", "max_train_steps"):
            check_int(self, name, optional=True)
        check_int(self, "seed", low=0, optional=True)  # None: batches in their order (memory analysis)
        check_choice(self, "loss_average", ("episode", "step"))
        check_choice(self, "logger", LOGGERS)
        if self.batch_size % self.grad_accum:
            why = "(each optimizer step splits its batch into that many micro-batches)"
            text = f"{{batch_size}} {self.batch_size} must be a multiple of {{grad_accum}} {self.grad_accum} {why}"
            refuse(self, text, "batch_size", "grad_accum")
        if self.devices is not None and self.devices > jax.device_count():
            refuse(self, f"{{devices}} {self.devices}: only {jax.device_count()} devices are visible", "devices")
        warmup, cosine = self.optimizer.schedule.warmup, self.optimizer.schedule.cosine
        if cosine is None and self.epochs is not None and self.epochs <= warmup:  # the cosine would be empty
            text = f"{{epochs}} {self.epochs} must exceed {{optimizer.schedule.warmup}} {warmup}"
            refuse(self, text, "epochs", "optimizer.schedule.warmup")
        if self.epochs is None and cosine is None:
            text = "{optimizer.schedule.cosine} None (the rest of the run) needs {epochs}"
            refuse(self, text, "optimizer.schedule.cosine", "epochs")

    def resolved(self) -> TrainConfig:
        """The schedule's cosine None made the rest of the run: what fit trains with and records."""
        schedule = self.optimizer.schedule.resolved(self.epochs)
        if schedule is self.optimizer.schedule:
            return self
        return dataclasses.replace(self, optimizer=dataclasses.replace(self.optimizer, schedule=schedule))

    @property
    def total_epochs(self) -> int:
        if self.epochs is not None:
            return self.epochs
        s = self.optimizer.schedule
        return int(math.ceil(s.rounds * (s.warmup + s.cosine) + (s.rounds - 1) * s.constant))


# The one list of what a resumed run may change: TrainConfig fields that do not alter what the finished
# run computes. A run moved to another number of devices computes the same (to float rounding).
RESUMABLE_FIELDS = ("max_train_steps", "progress", "devices", "logger")
RESUMABLE_CHANGES = tuple(f"train_config.{name}" for name in RESUMABLE_FIELDS)


@dataclasses.dataclass
class FitResult:
    state: TrainState
    history: list[dict[str, Any]]
    run_dir: str


def capped_buckets(buckets: Sequence[int], max_steps: int) -> tuple[int, ...]:
    """Step buckets below max_steps, then max_steps itself, so no batch outgrows the policy's positions."""
    return tuple(sorted({b for b in buckets if b < max_steps} | {max_steps}))


def fit(
    policy_config: PolicyConfig,
    config: TrainConfig,
    train: Sequence[Any],
    val: Sequence[Any],
    run_dir: str,
    resume: bool = True,
    run_meta: dict[str, Any] | None = None,
    model: Any = None,
    initial_params: Any = None,
    run_meta_defaults: dict[str, Any] | None = None,
    path_fields: Sequence[str] = (),
) -> FitResult:
    """Behaviour cloning of the policy on episodes; resumes from run_dir/last when it can.

    `model` is what the steps train (default `TokenPolicy`, the policy on TokenEpisodes; `jaxnav.train.finetune`
    trains the encoder too); `initial_params` replace the init (same shapes). `run_meta` (JSON: the data, token
    statistics, ...) is stored with every checkpoint and compared with the configs on resume, as
    `check_resumable` does (`run_meta_defaults` for fields a stored run predates, `path_fields` as paths)."""
    config = config.resolved()
    _check_fit_inputs(policy_config, config, train, val)
    model = model or TokenPolicy(Policy(policy_config))
    mesh = data_mesh(config.devices)
    step_buckets = capped_buckets(config.step_buckets, policy_config.max_steps)
    buckets = (step_buckets, config.option_buckets)
    os.makedirs(run_dir, exist_ok=True)
    steps_per_epoch = num_batches(len(train), config.batch_size)
    total_steps = min(config.total_epochs * steps_per_epoch, config.max_train_steps or math.inf)

    init_key, dropout_key = jax.random.split(jax.random.key(config.seed))
    state = _initial_state(model, config, train, buckets, initial_params, steps_per_epoch, init_key)
    schedule = lr_schedule(config.optimizer.schedule, steps_per_epoch)

    check_run_folder(run_dir, policy_config, config, run_meta, resume, run_meta_defaults, path_fields)
    meta = run_record(policy_config, config, run_meta)
    ckpt = Checkpointer(run_dir, config.checkpoint_every, config.keep_checkpoints)
    epoch_sums: dict[str, float] = {}  # metric sums of the current epoch's steps before the restored step
    if ckpt.latest_step() is not None:
        state, restored = ckpt.restore(state)
        epoch_sums = restored.get("epoch_sums", {})
    state = replicate(state, mesh)
    primary = jax.process_index() == 0  # with several hosts, one writes the run's files
    if primary:
        write_json(os.path.join(run_dir, "config.json"), meta)
    step = int(state.step)
    log = MetricsLog(os.path.join(run_dir, "metrics.jsonl"), step // steps_per_epoch, write=primary)
    tracker = open_tracker(config.logger, run_dir, "train", meta, log.rows) if primary else Tracker()

    bar = tqdm(total=total_steps, initial=step, disable=not config.progress, desc="train")
    while step < total_steps:
        epoch, first = divmod(step, steps_per_epoch)
        started, first_step = time.perf_counter(), step
        batches = step_batches(model, train, config, epoch, buckets, mesh)
        sums: list[dict[str, Any]] = [epoch_sums] if epoch_sums else []
        epoch_sums = {}
        stop = min(steps_per_epoch, first + total_steps - step)
        for batch in itertools.islice(batches, first, stop):
            state, metrics = train_step(state, batch, dropout_key)
            sums.append(metrics)
            step += 1
            bar.update(1)
            if ckpt.due(step) and step % steps_per_epoch:
                ckpt.save(state, {**meta, "epoch_sums": _host_sums(sums)}, step)
        if step % steps_per_epoch:  # stopped inside an epoch (max_train_steps): no epoch row yet
            ckpt.save(state, {**meta, "epoch_sums": _host_sums(sums)}, step, force=True)
            break
        # The first epoch of a process includes compiling the step.
        seconds = (time.perf_counter() - started) / max(step - first_step, 1)
        record = _epoch_record(state, sums, val, config, buckets, epoch, step, float(schedule(step - 1)), seconds)
        if "val" in record:
            ckpt.save_best(state, meta, record["val"]["loss"], step)
        bar.set_postfix(loss=f"{record['train']['loss']:.3f}", acc=f"{record['train']['step_accuracy']:.3f}")
        log.append(record)  # before the checkpoint: a row whose checkpoint is lost is dropped on resume
        tracker.log_row(record)
        ckpt.save(state, meta, step, force=step == total_steps)
    bar.close()
    ckpt.close()
    tracker.close()
    return FitResult(state, log.rows, run_dir)


def _epoch_record(
    state: TrainState,
    sums: list[dict[str, Any]],
    val: Sequence[Any],
    config: TrainConfig,
    buckets: tuple[tuple[int, ...], tuple[int, ...]],
    epoch: int,
    step: int,
    lr: float,
    step_seconds: float,
) -> dict[str, Any]:
    """The metrics.jsonl row of a finished epoch (pulls the metrics to the host: its steps are done)."""
    record: dict[str, Any] = {"epoch": epoch, "step": step, "lr": lr}
    record["train"] = summarize(sums, config.loss_average)
    record["system"] = system_stats(step_seconds)
    if val and (epoch + 1) % config.eval_every == 0:
        record["val"] = evaluate(state, val, config.batch_size, *buckets)
    return record


def _check_fit_inputs(
    policy_config: PolicyConfig, config: TrainConfig, train: Sequence[Any], val: Sequence[Any]
) -> None:
    if not train:
        raise ValueError("fit needs at least one training episode")
    too_long = [(i, e.num_steps) for i, e in enumerate([*train, *val]) if e.num_steps > policy_config.max_steps]
    if too_long:
        raise ValueError(
            f"episodes longer than PolicyConfig.max_steps={policy_config.max_steps} (index, steps): {too_long[:5]}"
        )
    if config.grad_accum < 1 or config.batch_size % config.grad_accum:
        raise ValueError(
            f"batch_size {config.batch_size} must be a positive multiple of grad_accum {config.grad_accum}"
        )


def _initial_state(
    model: Any,
    config: TrainConfig,
    train: Sequence[Any],
    buckets: tuple[tuple[int, ...], tuple[int, ...]],
    initial_params: Any,
    steps_per_epoch: int,
    init_key: jax.Array,
) -> TrainState:
    """A fresh TrainState: the model initialised on the first batch's shape (or `initial_params`)."""
    first_batch = train[: config.batch_size]
    example = model.pad(first_batch, config.batch_size, *batch_shape(first_batch, *buckets))
    params = model.init(example, init_key)
    if initial_params is not None:
        check_same_shapes(initial_params, params)
        params = initial_params
    tx = make_optimizer(config.optimizer, params, steps_per_epoch)
    return TrainState.create(
        apply_fn=model,
        params=params,
        tx=tx,
        model_state=model.init_state(params),
        loss_average=config.loss_average,
        frozen=config.optimizer.frozen,
    )


def step_batches(
    model: Any, episodes: Sequence[Any], config: TrainConfig, epoch: int, buckets: tuple, mesh
) -> Iterator[dict[str, jax.Array]]:
    """An epoch's optimizer-step batches [A, B/A, ...], sharded over the mesh on B.

    Each global batch of config.batch_size episodes is padded with empty rows to a multiple of
    A x devices; micro-batch a holds rows a*B/A..(a+1)*B/A. A process pads only the rows its devices
    hold (every process draws the same order), so with several hosts each reads its own episodes."""
    order = epoch_order(len(episodes), config.seed, epoch)
    accum = config.grad_accum
    rows = round_to_devices(-(-config.batch_size // accum), mesh)  # per micro-batch
    mine = local_rows(rows, mesh)
    for start in range(0, len(order), config.batch_size):
        chunk = [episodes[i] for i in order[start : start + config.batch_size]]
        shape = batch_shape(chunk, *buckets)
        micro = []
        for a in range(accum):
            part = chunk[a * rows + mine.start : a * rows + mine.stop]
            micro.append(model.pad(part or chunk[:1], mine.stop - mine.start, *shape))
            if not part:  # an all-padding micro-batch: every mask False
                micro[-1] = {k: np.zeros_like(v) for k, v in micro[-1].items()}
        stacked = {k: np.stack([m[k] for m in micro]) for k in micro[0]}
        yield shard_batch(stacked, mesh, rows, mine.stop - mine.start)


def check_same_shapes(given: Any, expected: Any) -> None:
    """Refuse initial parameters whose tree or shapes differ from the model's, naming the first few."""
    flat_given = {k: v.shape for k, v in traverse_util.flatten_dict(given, sep="/").items()}
    flat_expected = {k: v.shape for k, v in traverse_util.flatten_dict(expected, sep="/").items()}
    differ = sorted(k for k in set(flat_given) | set(flat_expected) if flat_given.get(k) != flat_expected.get(k))
    if differ:
        shown = ", ".join(f"{k}: {flat_given.get(k)} for {flat_expected.get(k)}" for k in differ[:5])
        raise ValueError(f"initial parameters do not fit the model ({len(differ)} differ): {shown}")


class MetricsLog:
    """metrics.jsonl with one row per finished epoch; on resume, rows of epochs the checkpoint had not
    finished are dropped (they are trained again), so each epoch appears once."""

    def __init__(self, path: str, keep_epochs_before: int, write: bool = True):
        self.path = path
        self.write = write
        self.rows: list[dict[str, Any]] = []
        self.rows = [r for r in read_jsonl(path) if r["epoch"] < keep_epochs_before]
        if write:
            write_text(path, "".join(json.dumps(r) + "\n" for r in self.rows))

    def append(self, record: dict[str, Any]) -> None:
        self.rows.append(record)
        if not self.write:
            return
        with open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")


def run_record(policy_config: PolicyConfig, config: TrainConfig, run_meta: dict[str, Any] | None) -> dict[str, Any]:
    """What a run's config.json holds, and what a resume is compared against."""
    return {"policy_config": policy_config.to_dict(), "train_config": _jsonable(config), "run": run_meta or {}}


def check_run_folder(
    run_dir: str,
    policy_config: PolicyConfig,
    config: TrainConfig,
    run_meta: dict[str, Any] | None,
    resume: bool,
    run_meta_defaults: dict[str, Any] | None = None,
    path_fields: Sequence[str] = (),
) -> None:
    """Refuse a folder that holds a run, unless resuming it with the same configs and data (see fit and
    `check_resumable`); cheap, so callers check before they compile or train anything.

    Reads the folder only: an orbax manager made here would join a cross-host barrier that the other
    hosts, which may not see the folder yet, never reach."""
    last = os.path.join(run_dir, "last")
    if not checkpoint_steps(last):
        return
    if not resume:
        raise ResumeError(f"--out {run_dir} already holds a run: continue it with --resume, or choose another --out")
    stored = stored_run_record(run_dir)
    if stored is None:
        raise ResumeError(
            f"cannot resume {run_dir}: neither its checkpoints nor config.json hold a readable record of the run"
        )
    defaults = run_record(PolicyConfig(), TrainConfig(), run_meta_defaults)
    check_resumable(*stored, run_record(policy_config, config, run_meta), defaults, path_fields)


def check_resumable(
    stored_record: dict[str, Any],
    where: str,
    meta: dict[str, Any],
    defaults: dict[str, Any] | None = None,
    path_fields: Sequence[str] = (),
) -> None:
    """Refuse to resume a run whose stored configs or data (`stored_record`, read from `where`) differ
    from this command's (`meta`).

    defaults: meta as the default configs would make it. A field the stored run lacks (one added to
    jaxnav after the run was stored) is accepted at its default value, so older runs stay resumable.
    path_fields: "a.b" keys holding a path or a list of paths, compared as absolute paths, so "data",
    "./data/" and /abs/data are one folder."""
    stored = _flatten(stored_record)
    new = _flatten(json.loads(json.dumps(meta)))
    default = _flatten(json.loads(json.dumps(defaults or {})))
    for flat in (stored, new, default):
        for k in set(path_fields) & set(flat):
            flat[k] = _absolute(flat[k])

    def same(k: str) -> bool:
        if k not in stored and k in default:
            return new.get(k) == default[k]
        if k not in new and k not in default:  # a field jaxnav records no more (compared where it moved)
            return True
        return stored.get(k) == new.get(k)

    differ = sorted(k for k in set(stored) | set(new) if not same(k) and k not in RESUMABLE_CHANGES)
    if differ:
        shown = ", ".join(f"{k}: {_difference(stored.get(k), new.get(k))}" for k in differ[:8])
        raise ResumeError(f"cannot resume: the command differs from the run stored in {where} in {shown}")


def _absolute(value: Any) -> Any:
    if isinstance(value, str):
        return os.path.abspath(value)
    return [_absolute(v) for v in value] if isinstance(value, list) else value


def _difference(stored: Any, new: Any, width: int = 60) -> str:
    """'stored -> new', each cut to `width` characters around where the two first differ."""
    a, b = repr(stored), repr(new)
    if len(a) <= width and len(b) <= width:
        return f"{a} -> {b}"
    start = max(0, len(os.path.commonprefix([a, b])) - width // 3)

    def clip(text: str) -> str:
        return ("..." if start else "") + text[start : start + width] + ("..." if len(text) > start + width else "")

    return f"{clip(a)} -> {clip(b)}"


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def _host_sums(sums: list[dict[str, Any]]) -> dict[str, float]:
    return {k: float(sum(float(m[k]) for m in sums)) for k in sums[0]} if sums else {}


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [_jsonable(x) for x in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
