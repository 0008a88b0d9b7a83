"""Teacher-forced metrics: the policy sees the demonstrated history and is scored at every step."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import optax

from jaxnav.data.batching import DEFAULT_OPTION_BUCKETS, DEFAULT_STEP_BUCKETS, TokenEpisode, iterate_batches
from jaxnav.train.steps import TrainState, eval_step, summarize


def evaluate(
    state: TrainState,
    episodes: Sequence[TokenEpisode],
    batch_size: int = 32,
    step_buckets: Sequence[int] = DEFAULT_STEP_BUCKETS,
    option_buckets: Sequence[int] = DEFAULT_OPTION_BUCKETS,
) -> dict[str, Any]:
    """Loss, step accuracy and episode accuracy over episodes, in order."""
    if not episodes:
        raise ValueError("evaluate needs at least one episode")
    sums = [eval_step(state, b) for b in iterate_batches(episodes, batch_size, None, 0, step_buckets, option_buckets)]
    return summarize(sums)


def evaluate_policy(
    policy, variables, episodes: Sequence[TokenEpisode], batch_size: int = 32, **buckets
) -> dict[str, Any]:
    """`evaluate` for a policy and its variables (e.g. from `load_policy`) rather than a TrainState."""
    state = TrainState.create(apply_fn=policy.apply, params=variables["params"], tx=optax.identity())
    return evaluate(state, episodes, batch_size, **buckets)
