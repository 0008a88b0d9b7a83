"""Input checks shared by the navigation stack: a bad number is an error naming the field, never a
silent NaN that a comparison lets through (NaN < 0 and NaN > 0 are both False)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np


def finite_pose(pose: Any, name: str, sizes: tuple[int, ...] = (2, 3)) -> np.ndarray:
    """float64 [2] or [3] from (x, y) / (x, y, yaw), or a ValueError naming `name` and the value."""
    try:
        p = np.asarray(pose, np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be numbers (x, y[, yaw]), got {pose!r}") from e
    if p.size not in sizes or not np.isfinite(p).all():
        raise ValueError(f"{name} must be {' or '.join(map(str, sizes))} finite numbers (x, y[, yaw]), got {pose!r}")
    return p


def check_fields(
    config: Any,
    positive: Iterable[str] = (),
    nonnegative: Iterable[str] = (),
    counts: Iterable[str] = (),
) -> None:
    """Finite positive / non-negative numbers and integer counts >= 1 of a config dataclass."""
    kind = type(config).__name__
    for name in counts:
        v = getattr(config, name)
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise ValueError(f"{kind}.{name} must be an integer >= 1, got {v!r}")
    for names, test, what in ((positive, lambda v: v > 0, "positive"), (nonnegative, lambda v: v >= 0, ">= 0")):
        for name in names:
            v = getattr(config, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.number) or not math.isfinite(v) or not test(v):
                raise ValueError(f"{kind}.{name} must be a finite number {what}, got {v!r}")
