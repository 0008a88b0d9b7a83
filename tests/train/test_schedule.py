import math

import numpy as np
import pytest

from jaxnav.train import ScheduleConfig, lr_schedule


def reference(step, peak, warmup, cosine, constant, rounds, factor):
    """The paper's schedule written out directly, one round after another."""
    t = step
    for r in range(rounds):
        p = peak / factor**r
        if t < warmup:
            return p * t / warmup
        t -= warmup
        if t < cosine:
            return p / factor + (p - p / factor) * 0.5 * (1 + math.cos(math.pi * t / cosine))
        t -= cosine
        if r == rounds - 1 or t < constant:
            return p / factor
        t -= constant
    raise AssertionError


@pytest.mark.slow
@pytest.mark.parametrize("rounds", [1, 3])
def test_schedule_matches_the_written_out_rounds(rounds):
    cfg = ScheduleConfig(peak_lr=1e-3, warmup=10, cosine=100, constant=20, rounds=rounds)
    sched = lr_schedule(cfg, steps_per_epoch=1)
    for step in range(0, 130 * rounds + 50):
        np.testing.assert_allclose(
            float(sched(step)), reference(step, 1e-3, 10, 100, 20, rounds, 10), rtol=1e-5, atol=1e-12
        )


def test_schedule_in_epochs_scales_by_steps_per_epoch():
    cfg = ScheduleConfig(peak_lr=2e-4, warmup=10, cosine=100)
    by_epoch = lr_schedule(cfg, steps_per_epoch=7)
    by_step = lr_schedule(ScheduleConfig(peak_lr=2e-4, warmup=70, cosine=700), steps_per_epoch=1)
    for step in (0, 35, 70, 400, 770, 5000):
        np.testing.assert_allclose(float(by_epoch(step)), float(by_step(step)), rtol=1e-6)
    assert float(by_epoch(70)) == pytest.approx(2e-4)
    assert float(by_epoch(10_000)) == pytest.approx(2e-5)


def test_bad_schedule_is_rejected():
    with pytest.raises(ValueError, match="ScheduleConfig"):
        lr_schedule(ScheduleConfig(peak_lr=0.0))
