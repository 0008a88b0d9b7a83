"""The paper's learning-rate schedule as an optax schedule.

One round: linear warmup to the peak, cosine annealing down to peak / decay_factor, then constant.
Rounds repeat, each with a peak decay_factor times lower than the last. Lengths are in epochs and
scaled by steps_per_epoch; pass steps_per_epoch=1 to give them in steps.
"""

from __future__ import annotations

import dataclasses

import optax


@dataclasses.dataclass(frozen=True)
class ScheduleConfig:
    peak_lr: float = 1e-4
    warmup: float = 10  # epochs (or steps with steps_per_epoch=1)
    cosine: float = 100
    constant: float = 0  # length of the constant tail of each round but the last, which runs on
    rounds: int = 1
    decay_factor: float = 10.0
    warmup_init: float = 0.0  # fraction of the peak the warmup starts from


def lr_schedule(cfg: ScheduleConfig, steps_per_epoch: int = 1) -> optax.Schedule:
    """An optax schedule: step -> learning rate."""
    if cfg.peak_lr <= 0 or cfg.rounds < 1 or cfg.decay_factor <= 0:
        raise ValueError(f"invalid ScheduleConfig: {cfg}")
    warmup, cosine, constant = (max(0, int(round(x * steps_per_epoch))) for x in (cfg.warmup, cfg.cosine, cfg.constant))
    pieces, boundaries, t = [], [], 0
    for r in range(cfg.rounds):
        peak = cfg.peak_lr / cfg.decay_factor**r
        if warmup:
            pieces.append(optax.linear_schedule(cfg.warmup_init * peak, peak, warmup))
            t += warmup
            boundaries.append(t)
        pieces.append(optax.cosine_decay_schedule(peak, max(cosine, 1), alpha=1.0 / cfg.decay_factor))
        t += cosine
        boundaries.append(t)
        pieces.append(optax.constant_schedule(peak / cfg.decay_factor))
        if r < cfg.rounds - 1:
            t += constant
            boundaries.append(t)
    return optax.join_schedules(pieces, boundaries[: len(pieces) - 1])
