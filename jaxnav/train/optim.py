"""AdamW with the paper's schedule, gradient clipping, and optionally frozen parameter subtrees."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import optax
from flax import traverse_util

from jaxnav.settings import check_number, refuse
from jaxnav.train.schedule import ScheduleConfig, lr_schedule


@dataclasses.dataclass(frozen=True)
class OptimizerConfig:
    schedule: ScheduleConfig = ScheduleConfig()
    weight_decay: float = 0.01  # AdamW's decoupled weight decay
    clip_norm: float | None = 1.0  # clip the gradient's global norm to this (None: no clipping)
    b1: float = 0.9  # Adam's first-moment decay
    b2: float = 0.999  # Adam's second-moment decay
    # Top-level parameter names (or "/"-joined path prefixes) that are not trained, e.g. ("encoder",):
    # the train step computes no gradient for them and the optimizer keeps no moments.
    frozen: tuple[str, ...] = ()
    # (prefix, peak learning rate) pairs: parameters under a prefix follow the same schedule shape at
    # their own peak, e.g. (("encoder", 1e-4),) beside a policy at schedule.peak_lr.
    group_lr: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        check_number(self, "weight_decay", 0.0)
        if self.clip_norm is not None:
            check_number(self, "clip_norm", above=0.0)
        for name in ("b1", "b2"):
            check_number(self, name, 0.0, 1.0)
        for prefix, lr in self.group_lr:
            if not (isinstance(lr, int | float) and math.isfinite(lr) and lr > 0):
                refuse(self, f"{{group_lr}} {prefix!r}: the learning rate must be above 0, got {lr!r}", "group_lr")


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
