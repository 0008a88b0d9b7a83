"""Teacher-forced metrics: the policy sees the demonstrated history and is scored at every step."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import optax

from jaxnav.data.batching import DEFAULT_OPTION_BUCKETS, DEFAULT_STEP_BUCKETS, TokenEpisode, batch_shape
from jaxnav.train.steps import TokenPolicy, TrainState, eval_step, summarize


def evaluate(
    state: TrainState,
    episodes: Sequence[Any],
    batch_size: int = 32,
    step_buckets: Sequence[int] = DEFAULT_STEP_BUCKETS,
    option_buckets: Sequence[int] = DEFAULT_OPTION_BUCKETS,
) -> dict[str, Any]:
    """Loss (the state's average, as training minimizes it), step accuracy and episode accuracy over
    episodes, in order, batched by the state's model."""
    if not episodes:
        raise ValueError("evaluate needs at least one episode")
    sums = []
    for start in range(0, len(episodes), batch_size):
        chunk = episodes[start : start + batch_size]
        batch = state.apply_fn.pad(chunk, batch_size, *batch_shape(chunk, step_buckets, option_buckets))
        sums.append(eval_step(state, batch))
    return summarize(sums, state.loss_average)


def evaluate_policy(
    policy, variables, episodes: Sequence[TokenEpisode], batch_size: int = 32, **buckets
) -> dict[str, Any]:
    """`evaluate` for a policy and its variables (e.g. from `load_policy`) rather than a TrainState."""
    state = TrainState.create(apply_fn=TokenPolicy(policy), params=variables["params"], tx=optax.identity())
    return evaluate(state, episodes, batch_size, **buckets)
