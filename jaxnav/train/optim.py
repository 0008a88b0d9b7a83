"""AdamW with the paper's schedule, gradient clipping, and optionally frozen parameter subtrees."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import optax
from flax import traverse_util

from jaxnav.train.schedule import ScheduleConfig, lr_schedule


@dataclasses.dataclass(frozen=True)
class OptimizerConfig:
    schedule: ScheduleConfig = ScheduleConfig()
    weight_decay: float = 0.01
    clip_norm: float | None = 1.0
    b1: float = 0.9
    b2: float = 0.999
    # Top-level parameter names (or "/"-joined path prefixes) whose updates are zeroed, e.g. ("encoder",).
    frozen: tuple[str, ...] = ()


def trainable_labels(params, frozen: Sequence[str]):
    """A tree like params with 'frozen' on leaves under a frozen prefix and 'train' elsewhere."""
    flat = traverse_util.flatten_dict(params, sep="/")
    unknown = [p for p in frozen if not any(k == p or k.startswith(p + "/") for k in flat)]
    if unknown:
        raise ValueError(f"frozen prefixes match no parameter: {unknown}")
    labels = {k: "frozen" if any(k == p or k.startswith(p + "/") for p in frozen) else "train" for k in flat}
    return traverse_util.unflatten_dict(labels, sep="/")


def make_optimizer(cfg: OptimizerConfig, params, steps_per_epoch: int = 1) -> optax.GradientTransformation:
    """clip -> AdamW(schedule); frozen subtrees get zero updates and carry no Adam moments."""
    chain = []
    if cfg.clip_norm:
        chain.append(optax.clip_by_global_norm(cfg.clip_norm))
    chain.append(optax.adamw(lr_schedule(cfg.schedule, steps_per_epoch), cfg.b1, cfg.b2, weight_decay=cfg.weight_decay))
    tx = optax.chain(*chain)
    if not cfg.frozen:
        return tx
    labels = trainable_labels(params, cfg.frozen)
    return optax.multi_transform({"train": tx, "frozen": optax.set_to_zero()}, labels)
