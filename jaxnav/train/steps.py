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
from flax.training import train_state

Batch = dict[str, jax.Array]
Metrics = dict[str, jax.Array]


class TrainState(train_state.TrainState):
    """params, opt_state, step, and the module's apply_fn / optimizer (static)."""


def init_params(policy, batch: Batch, key: jax.Array):
    """The policy's initial parameters, shaped by one example batch."""
    return policy.init(key, *model_inputs(batch))["params"]


def model_inputs(batch: Batch) -> tuple[jax.Array, ...]:
    return batch["states"], batch["actions"], batch["options"], batch["option_mask"], batch["step_mask"]


def loss_and_metrics(logits: jax.Array, batch: Batch) -> tuple[jax.Array, Metrics]:
    """Softmax cross-entropy over the valid options at the valid steps; logits [B, T, K + 1]."""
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
    return ce.sum() / jnp.maximum(n_steps, 1), metrics


@functools.partial(jax.jit, donate_argnums=(0,))
def train_step(state: TrainState, batch: Batch, rng: jax.Array) -> tuple[TrainState, Metrics]:
    """One AdamW step; dropout noise comes from rng folded with the step, so resuming is exact."""
    dropout_rng = jax.random.fold_in(rng, state.step)

    def loss_fn(params):
        logits = state.apply_fn({"params": params}, *model_inputs(batch), train=True, rngs={"dropout": dropout_rng})
        return loss_and_metrics(logits, batch)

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
