"""The paper's learning-rate schedule as an optax schedule.

One round: linear warmup to the peak, cosine annealing down to peak / decay_factor, then constant.
Rounds repeat, each with a peak decay_factor times lower than the last. Lengths are in epochs and
scaled by steps_per_epoch; pass steps_per_epoch=1 to give them in steps.
"""

from __future__ import annotations

import dataclasses

import optax

from jaxnav.settings import check_int, check_number, refuse


@dataclasses.dataclass(frozen=True)
class ScheduleConfig:
    peak_lr: float = 1e-4  # the peak learning rate
    warmup: float = 10  # epochs of linear warmup (or steps with steps_per_epoch=1)
    cosine: float | None = 100  # epochs of cosine decay to peak / decay_factor; None: the rest of the run
    constant: float = 0  # length of the constant tail of each round but the last, which runs on
    rounds: int = 1  # warmup-cosine rounds, each peaking decay_factor times lower than the last
    decay_factor: float = 10.0  # how far each cosine decays (and each round's peak falls)
    warmup_init: float = 0.0  # fraction of the peak the warmup starts from

    def __post_init__(self) -> None:
        check_number(self, "peak_lr", 0.0, above=0.0)
        for name in ("warmup", "constant"):
            check_number(self, name, 0.0)
        if self.cosine is not None:
            check_number(self, "cosine", 0.0)
        check_int(self, "rounds")
        check_number(self, "decay_factor", above=0.0)
        check_number(self, "warmup_init", 0.0, 1.0)

    def resolved(self, epochs: int | None) -> ScheduleConfig:
        """cosine None made the rest of a run of `epochs` after its warmup."""
        if self.cosine is not None:
            return self
        if epochs is None:
            refuse(self, "{cosine} None (the rest of the run) needs the run's epochs", "cosine")
        return dataclasses.replace(self, cosine=epochs - self.warmup)


def lr_schedule(cfg: ScheduleConfig, steps_per_epoch: int = 1) -> optax.Schedule:
    """An optax schedule: step -> learning rate."""
    if cfg.cosine is None:
        raise ValueError("ScheduleConfig.cosine is None: resolve it against the run's epochs first (resolved)")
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
