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
    # Top-level parameter names (or "/"-joined path prefixes) that are not trained, e.g. ("encoder",):
    # the train step computes no gradient for them and the optimizer keeps no moments.
    frozen: tuple[str, ...] = ()
    # (prefix, peak learning rate) pairs: parameters under a prefix follow the same schedule shape at
    # their own peak, e.g. (("encoder", 1e-4),) beside a policy at schedule.peak_lr.
    group_lr: tuple[tuple[str, float], ...] = ()


def _matches(key: str, prefix: str) -> bool:
    return key == prefix or key.startswith(prefix + "/")


def param_labels(params, frozen: Sequence[str], groups: Sequence[str] = ()):
    """A tree like params labelling each leaf 'frozen', the first matching group prefix, or 'train'."""
    flat = traverse_util.flatten_dict(params, sep="/")
    unknown = [p for p in (*frozen, *groups) if not any(_matches(k, p) for k in flat)]
    if unknown:
        raise ValueError(f"frozen or group prefixes match no parameter: {unknown}")

    def label(k: str) -> str:
        if any(_matches(k, p) for p in frozen):
            return "frozen"
        return next((g for g in groups if _matches(k, g)), "train")

    return traverse_util.unflatten_dict({k: label(k) for k in flat}, sep="/")


def make_optimizer(cfg: OptimizerConfig, params, steps_per_epoch: int = 1) -> optax.GradientTransformation:
    """clip (over every trained parameter) -> AdamW(schedule) per learning-rate group; frozen subtrees
    get zero updates and carry no Adam moments."""

    def adamw(peak_lr: float) -> optax.GradientTransformation:
        schedule = lr_schedule(dataclasses.replace(cfg.schedule, peak_lr=peak_lr), steps_per_epoch)
        return optax.adamw(schedule, cfg.b1, cfg.b2, weight_decay=cfg.weight_decay)

    clip = [optax.clip_by_global_norm(cfg.clip_norm)] if cfg.clip_norm else []
    if not cfg.frozen and not cfg.group_lr:
        return optax.chain(*clip, adamw(cfg.schedule.peak_lr))
    groups = dict(cfg.group_lr)
    labels = param_labels(params, cfg.frozen, tuple(groups))
    transforms = {"train": adamw(cfg.schedule.peak_lr), "frozen": optax.set_to_zero()}
    transforms.update({g: adamw(lr) for g, lr in groups.items()})
    return optax.chain(*clip, optax.multi_transform(transforms, labels))
