"""The epoch loop: bucketed batches -> train_step, validation, checkpoints, a JSONL log.

Data order is a function of (seed, epoch) and dropout noise of (seed, step), so a run stopped at any
step and resumed from its checkpoint continues exactly as if it had never stopped.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np
from tqdm.auto import tqdm

from jaxnav.atomic import write_json
from jaxnav.data.batching import (
    DEFAULT_OPTION_BUCKETS,
    DEFAULT_STEP_BUCKETS,
    TokenEpisode,
    iterate_batches,
    num_batches,
    pad_batch,
)
from jaxnav.eval.teacher_forced import evaluate
from jaxnav.policy import Policy, PolicyConfig
from jaxnav.train.checkpoint import Checkpointer
from jaxnav.train.optim import OptimizerConfig, make_optimizer
from jaxnav.train.schedule import lr_schedule
from jaxnav.train.steps import TrainState, init_params, summarize, train_step


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    batch_size: int = 32
    epochs: int = 100
    max_train_steps: int | None = None  # stop early at this global step (the run stays resumable)
    seed: int = 0
    optimizer: OptimizerConfig = OptimizerConfig()
    checkpoint_every: int = 500  # steps
    keep_checkpoints: int = 3
    eval_every: int = 1  # epochs
    step_buckets: tuple[int, ...] = DEFAULT_STEP_BUCKETS
    option_buckets: tuple[int, ...] = DEFAULT_OPTION_BUCKETS
    progress: bool = True


@dataclasses.dataclass
class FitResult:
    state: TrainState
    history: list[dict[str, Any]]
    run_dir: str


def fit(
    policy_config: PolicyConfig,
    config: TrainConfig,
    train: Sequence[TokenEpisode],
    val: Sequence[TokenEpisode],
    run_dir: str,
    resume: bool = True,
) -> FitResult:
    """Behaviour cloning of the policy on token episodes; resumes from run_dir/last when it can."""
    if not train:
        raise ValueError("fit needs at least one training episode")
    os.makedirs(run_dir, exist_ok=True)
    steps_per_epoch = num_batches(len(train), config.batch_size)
    total_steps = config.epochs * steps_per_epoch
    if config.max_train_steps is not None:
        total_steps = min(total_steps, config.max_train_steps)

    init_key, dropout_key = jax.random.split(jax.random.key(config.seed))
    policy = Policy(policy_config)
    example = pad_batch(train[: config.batch_size], config.step_buckets, config.option_buckets, config.batch_size)
    params = init_params(policy, example, init_key)
    tx = make_optimizer(config.optimizer, params, steps_per_epoch)
    state = TrainState.create(apply_fn=policy.apply, params=params, tx=tx)
    schedule = lr_schedule(config.optimizer.schedule, steps_per_epoch)

    meta = {"policy_config": policy_config.to_dict(), "train_config": _jsonable(config)}
    write_json(os.path.join(run_dir, "config.json"), meta)
    ckpt = Checkpointer(run_dir, config.checkpoint_every, config.keep_checkpoints)
    if resume and ckpt.latest_step() is not None:
        state, _ = ckpt.restore(state)

    history: list[dict[str, Any]] = []
    step = int(state.step)
    bar = tqdm(total=total_steps, initial=step, disable=not config.progress, desc="train")
    while step < total_steps:
        epoch, first = divmod(step, steps_per_epoch)
        batches = iterate_batches(
            train, config.batch_size, config.seed, epoch, config.step_buckets, config.option_buckets
        )
        sums = []
        stop = min(steps_per_epoch, first + total_steps - step)
        for batch in itertools.islice(batches, first, stop):
            state, metrics = train_step(state, batch, dropout_key)
            sums.append(metrics)
            step += 1
            bar.update(1)
            ckpt.save(state, meta)
        record: dict[str, Any] = {"epoch": epoch, "step": step, "lr": float(schedule(step - 1))}
        record["train"] = summarize(sums)
        epoch_done = step % steps_per_epoch == 0
        if val and epoch_done and (epoch + 1) % config.eval_every == 0:
            record["val"] = evaluate(state, val, config.batch_size, config.step_buckets, config.option_buckets)
            ckpt.save_best(state, meta, record["val"]["loss"])
        bar.set_postfix(loss=f"{record['train']['loss']:.3f}", acc=f"{record['train']['step_accuracy']:.3f}")
        history.append(record)
        with open(os.path.join(run_dir, "metrics.jsonl"), "a") as f:
            f.write(json.dumps(record) + "\n")
    bar.close()
    ckpt.save(state, meta, force=True)
    ckpt.close()
    return FitResult(state, history, run_dir)


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [_jsonable(x) for x in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
