"""The pure training and evaluation steps: (state, batch, rng) -> (state, metrics).

A batch holds A micro-batches: every array is [A, B, ...]. `train_step` sums the gradients of the A
micro-batches, each loss divided by the whole batch's count of episodes (or steps), so one step over
A x B rows equals one step over a single batch of A * B rows. Metrics are sums (loss, valid steps,
correct steps, episodes, fully-correct episodes) so that an epoch aggregates exactly whatever the
padding; `summarize` turns them into means.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct, traverse_util
from flax.training import train_state

from jaxnav.data.batching import pad_batch

Batch = dict[str, jax.Array]
Metrics = dict[str, jax.Array]


LOSS_AVERAGES = ("episode", "step")


class TrainState(train_state.TrainState):
    """params, opt_state, step, `model_state` (a model's non-trained arrays, e.g. option tokens encoded
    without gradient), and (static) the model (`apply_fn`, see TokenPolicy), the optimizer, the loss
    average and the frozen parameter prefixes.

    loss_average: "episode" (each episode's mean over its steps, then the mean over episodes: the paper's
    batch-1 loss at any batch size) or "step" (the mean over all valid steps, so long episodes weigh more).
    frozen: "/"-joined parameter prefixes whose gradients are never computed (they are constants of the step)."""

    model_state: Any = None
    loss_average: str = struct.field(pytree_node=False, default="episode")
    frozen: tuple[str, ...] = struct.field(pytree_node=False, default=())


@dataclasses.dataclass(frozen=True)
class TokenPolicy:
    """The policy on cached tokens, as the steps call a model: logits [B, T, K + 1] from a padded batch."""

    policy: Any  # jaxnav.policy.Policy

    def init(self, batch: Batch, key: jax.Array):
        return self.policy.init(key, *model_inputs(batch))["params"]

    def pad(self, episodes, rows: int, steps: int, options: int) -> dict:
        """TokenEpisodes -> a host batch [rows, ...] padded to `steps` x `options` (see pad_batch)."""
        return pad_batch(episodes, (steps,), (options,), rows)

    def init_state(self, params) -> Any:
        return None

    def refresh(self, params, model_state, step: jax.Array) -> Any:
        return model_state

    def __call__(self, variables, batch: Batch, model_state=None, train: bool = False, rngs=None) -> jax.Array:
        return self.policy.apply(variables, *model_inputs(batch), train=train, rngs=rngs)


def init_params(policy, batch: Batch, key: jax.Array):
    """The policy's initial parameters, shaped by one example batch [B, ...]."""
    return TokenPolicy(policy).init(batch, key)


def model_inputs(batch: Batch) -> tuple[jax.Array, ...]:
    return batch["states"], batch["actions"], batch["options"], batch["option_mask"], batch["step_mask"]


def check_loss_average(average: str) -> str:
    if average not in LOSS_AVERAGES:
        raise ValueError(f"loss average must be one of {LOSS_AVERAGES}, got {average!r}")
    return average


def loss_denominator(step_mask: jax.Array, average: str) -> jax.Array:
    """What the summed loss is divided by: the episodes with steps, or the valid steps; step_mask [..., T]."""
    check_loss_average(average)
    count = step_mask.any(axis=-1).sum() if average == "episode" else step_mask.sum()
    return jnp.maximum(count, 1)


def loss_and_metrics(
    logits: jax.Array, batch: Batch, average: str = "episode", denominator: jax.Array | None = None
) -> tuple[jax.Array, Metrics]:
    """Softmax cross-entropy over the valid options at the valid steps; logits [B, T, K + 1].
    `average` is "episode" or "step" (see TrainState); `denominator` (default: this batch's
    `loss_denominator`) lets a micro-batch's loss be its share of a larger batch's. Metrics are sums."""
    if denominator is None:
        denominator = loss_denominator(batch["step_mask"], average)
    step_mask = batch["step_mask"]
    option_mask = batch["option_mask"]
    logits = logits.astype(jnp.float32)
    valid_options = jnp.concatenate([option_mask, jnp.ones_like(option_mask[:, :1])], axis=1)
    where = jnp.broadcast_to(valid_options[:, None, :], logits.shape)
    ce = optax.softmax_cross_entropy_with_integer_labels(logits, batch["labels"], where=where)
    ce = jnp.where(step_mask, ce, 0.0)
    predicted = jnp.argmax(jnp.where(where, logits, -jnp.inf), axis=-1)
    correct = (predicted == batch["labels"]) & step_mask
    has_steps = step_mask.any(axis=1)
    per_episode = ce.sum(axis=1) / jnp.maximum(step_mask.sum(axis=1), 1)  # [B]; empty rows are 0
    metrics = {
        "loss_sum": ce.sum(),
        "episode_loss_sum": per_episode.sum(),
        "steps": step_mask.sum(),
        "correct": correct.sum(),
        "episodes": has_steps.sum(),
        "episodes_correct": (jnp.all(correct | ~step_mask, axis=1) & has_steps).sum(),
    }
    if average == "step":
        return ce.sum() / denominator, metrics
    return per_episode.sum() / denominator, metrics


def split_frozen(params, frozen: tuple[str, ...]) -> tuple[dict, dict]:
    """(trainable, frozen) flat {"a/b": leaf} dicts of a parameter tree."""
    flat = traverse_util.flatten_dict(params, sep="/")
    is_frozen = {k: any(k == p or k.startswith(p + "/") for p in frozen) for k in flat}
    return {k: v for k, v in flat.items() if not is_frozen[k]}, {k: v for k, v in flat.items() if is_frozen[k]}


def micro_batch_grads(state: TrainState, model_state, batch: Batch, step_key: jax.Array):
    """Summed gradients and metrics of the A micro-batches of `batch` [A, B, ...]."""
    denominator = loss_denominator(batch["step_mask"], state.loss_average)
    trainable, frozen = split_frozen(state.params, state.frozen)

    def loss_fn(trainable, micro, key):
        params = traverse_util.unflatten_dict({**trainable, **frozen}, sep="/")
        logits = state.apply_fn({"params": params}, micro, model_state, train=True, rngs={"dropout": key})
        return loss_and_metrics(logits, micro, state.loss_average, denominator)

    grad_fn = jax.grad(loss_fn, has_aux=True)
    micro_batches = jax.tree.leaves(batch)[0].shape[0]
    if micro_batches == 1:
        grads, metrics = grad_fn(trainable, jax.tree.map(lambda x: x[0], batch), jax.random.fold_in(step_key, 0))
    else:

        def add(carry, xs):
            i, micro = xs
            g, m = grad_fn(trainable, micro, jax.random.fold_in(step_key, i))
            return jax.tree.map(jnp.add, carry, (g, m)), None

        zero = jax.eval_shape(grad_fn, trainable, jax.tree.map(lambda x: x[0], batch), step_key)
        zero = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), zero)
        (grads, metrics), _ = jax.lax.scan(add, zero, (jnp.arange(micro_batches), batch))
    grads = {**grads, **{k: jnp.zeros_like(v) for k, v in frozen.items()}}
    return traverse_util.unflatten_dict(grads, sep="/"), metrics


@functools.partial(jax.jit, donate_argnums=(0,))
def train_step(state: TrainState, batch: Batch, rng: jax.Array) -> tuple[TrainState, Metrics]:
    """One optimizer step over batch [A, B, ...]; dropout noise comes from rng folded with the step and
    the micro-batch, so resuming is exact."""
    model_state = state.apply_fn.refresh(state.params, state.model_state, state.step)
    grads, metrics = micro_batch_grads(state, model_state, batch, jax.random.fold_in(rng, state.step))
    return state.apply_gradients(grads=grads, model_state=model_state), metrics


@jax.jit
def eval_step(state: TrainState, batch: Batch) -> Metrics:
    """Metric sums of one batch [B, ...] (no micro-batch axis)."""
    logits = state.apply_fn({"params": state.params}, batch, state.model_state)
    return loss_and_metrics(logits, batch)[1]


def summarize(metric_sums: list[Metrics] | Metrics, average: str = "episode") -> dict[str, Any]:
    """Means over an epoch: the loss the optimizer minimizes (`average`, see TrainState) as "loss", both
    averages by name (each step weighing the same: "step_loss"; each episode: "episode_loss"), step
    accuracy and episode accuracy (every step right)."""
    check_loss_average(average)
    if isinstance(metric_sums, dict):
        metric_sums = [metric_sums]
    total = {k: float(sum(float(m[k]) for m in metric_sums)) for k in metric_sums[0]}
    step_loss = total["loss_sum"] / max(total["steps"], 1.0)
    episode_loss = total["episode_loss_sum"] / max(total["episodes"], 1.0)
    return {
        "loss": episode_loss if average == "episode" else step_loss,
        "step_loss": step_loss,
        "episode_loss": episode_loss,
        "step_accuracy": total["correct"] / max(total["steps"], 1.0),
        "episode_accuracy": total["episodes_correct"] / max(total["episodes"], 1.0),
        "steps": int(total["steps"]),
        "episodes": int(total["episodes"]),
    }
