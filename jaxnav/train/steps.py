"""The pure training and evaluation steps: (state, batch, rng) -> (state, metrics).

Metrics are sums (loss, valid steps, correct steps, episodes, fully-correct episodes) so that an epoch
aggregates exactly whatever the batch padding; `summarize` turns them into means.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct
from flax.training import train_state

Batch = dict[str, jax.Array]
Metrics = dict[str, jax.Array]


LOSS_AVERAGES = ("episode", "step")


class TrainState(train_state.TrainState):
    """params, opt_state, step, and (static) the module's apply_fn, the optimizer and the loss average:
    "episode" (each episode's mean over its steps, then the mean over episodes: the paper's batch-1 loss
    at any batch size) or "step" (the mean over all valid steps of the batch, so long episodes weigh more)."""

    loss_average: str = struct.field(pytree_node=False, default="episode")


def init_params(policy, batch: Batch, key: jax.Array):
    """The policy's initial parameters, shaped by one example batch."""
    return policy.init(key, *model_inputs(batch))["params"]


def model_inputs(batch: Batch) -> tuple[jax.Array, ...]:
    return batch["states"], batch["actions"], batch["options"], batch["option_mask"], batch["step_mask"]


def loss_and_metrics(logits: jax.Array, batch: Batch, average: str = "episode") -> tuple[jax.Array, Metrics]:
    """Softmax cross-entropy over the valid options at the valid steps; logits [B, T, K + 1].
    `average` is "episode" or "step" (see TrainState); the metrics are sums either way."""
    if average not in LOSS_AVERAGES:
        raise ValueError(f"loss average must be one of {LOSS_AVERAGES}, got {average!r}")
    step_mask = batch["step_mask"]
    option_mask = batch["option_mask"]
    valid_options = jnp.concatenate([option_mask, jnp.ones_like(option_mask[:, :1])], axis=1)
    where = jnp.broadcast_to(valid_options[:, None, :], logits.shape)
    ce = optax.softmax_cross_entropy_with_integer_labels(logits, batch["labels"], where=where)
    ce = jnp.where(step_mask, ce, 0.0)
    n_steps = step_mask.sum()
    predicted = jnp.argmax(jnp.where(where, logits, -jnp.inf), axis=-1)
    correct = (predicted == batch["labels"]) & step_mask
    has_steps = step_mask.any(axis=1)
    metrics = {
        "loss_sum": ce.sum(),
        "steps": n_steps,
        "correct": correct.sum(),
        "episodes": has_steps.sum(),
        "episodes_correct": (jnp.all(correct | ~step_mask, axis=1) & has_steps).sum(),
    }
    if average == "step":
        return ce.sum() / jnp.maximum(n_steps, 1), metrics
    per_episode = ce.sum(axis=1) / jnp.maximum(step_mask.sum(axis=1), 1)  # [B]; empty rows are 0
    return per_episode.sum() / jnp.maximum(has_steps.sum(), 1), metrics


@functools.partial(jax.jit, donate_argnums=(0,))
def train_step(state: TrainState, batch: Batch, rng: jax.Array) -> tuple[TrainState, Metrics]:
    """One AdamW step; dropout noise comes from rng folded with the step, so resuming is exact."""
    dropout_rng = jax.random.fold_in(rng, state.step)

    def loss_fn(params):
        logits = state.apply_fn({"params": params}, *model_inputs(batch), train=True, rngs={"dropout": dropout_rng})
        return loss_and_metrics(logits, batch, state.loss_average)

    (_, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
    return state.apply_gradients(grads=grads), metrics


@jax.jit
def eval_step(state: TrainState, batch: Batch) -> Metrics:
    logits = state.apply_fn({"params": state.params}, *model_inputs(batch))
    return loss_and_metrics(logits, batch)[1]


def summarize(metric_sums: list[Metrics] | Metrics) -> dict[str, Any]:
    """Means over an epoch: loss, step accuracy, episode accuracy (every step right)."""
    if isinstance(metric_sums, dict):
        metric_sums = [metric_sums]
    total = {k: float(sum(float(m[k]) for m in metric_sums)) for k in metric_sums[0]}
    return {
        "loss": total["loss_sum"] / max(total["steps"], 1.0),
        "step_accuracy": total["correct"] / max(total["steps"], 1.0),
        "episode_accuracy": total["episodes_correct"] / max(total["episodes"], 1.0),
        "steps": int(total["steps"]),
        "episodes": int(total["episodes"]),
    }
