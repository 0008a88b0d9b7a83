"""Option-scoring heads: compare an option-agnostic prediction with however many option tokens there are.

Neither the attention nor the cosine head has a weight per option, so options can be added, removed or
reordered freely. Each head turns the option tokens into its own keys (`keys(options, project)`, given
the policy's input projection), and `HEADS` names them: a new head is a class here and one entry there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxnav.policy.gpt import NEG_INF, dense_init


def attention_score_logits(queries: jax.Array, keys: jax.Array) -> jax.Array:
    """Scaled dot-product scores q k^T / sqrt(d_k): queries [..., T, dk], keys [..., K, dk] -> [..., T, K]."""
    return jnp.einsum("...td,...kd->...tk", queries, keys) / math.sqrt(queries.shape[-1])


def mask_options(logits: jax.Array, option_mask: jax.Array) -> jax.Array:
    """Give padded options a large negative logit: logits [B, T, K], option_mask [B, K] bool."""
    return jnp.where(option_mask[..., None, :], logits, NEG_INF)


def l2_normalize(x: jax.Array, eps: float = 1e-8) -> jax.Array:
    return x / jnp.sqrt(jnp.sum(x * x, axis=-1, keepdims=True) + eps)


class AttentionScoreHead(nn.Module):
    """The paper's classifier: logits = (W_q pred)(W_k options)^T / sqrt(d_k)."""

    key_dim: int
    dtype: jnp.dtype = jnp.float32

    def setup(self):
        self.query = nn.Dense(self.key_dim, kernel_init=dense_init(), dtype=self.dtype, name="query")
        self.key = nn.Dense(self.key_dim, kernel_init=dense_init(), dtype=self.dtype, name="key")

    def keys(self, options: jax.Array, project: Callable[[jax.Array], jax.Array]) -> jax.Array:
        """options [B, K, D] -> keys [B, K, dk]; computed once per vocabulary."""
        return self.key(options)

    def __call__(self, pred: jax.Array, keys: jax.Array) -> jax.Array:
        """pred [B, T, d], keys [B, K, dk] -> logits [B, T, K]."""
        return attention_score_logits(self.query(pred), keys).astype(jnp.float32)


class CosineHead(nn.Module):
    """The paper's ablation: logits = temperature * cos(pred, option); without a learned temperature
    the raw cosines are the logits, as in the paper's code."""

    learned_temperature: bool = True
    init_temperature: float = 10.0

    def keys(self, options: jax.Array, project: Callable[[jax.Array], jax.Array]) -> jax.Array:
        """options [B, K, D] -> unit vectors [B, K, d], in model width through the policy's projection
        (the prediction they are compared with lives there)."""
        return l2_normalize(project(options))

    @nn.compact
    def __call__(self, pred: jax.Array, keys: jax.Array) -> jax.Array:
        """pred [B, T, d], keys [B, K, d] -> logits [B, T, K]."""
        cosines = jnp.einsum("...td,...kd->...tk", l2_normalize(pred), keys)
        if not self.learned_temperature:
            return cosines
        log_t = self.param("log_temperature", nn.initializers.constant(math.log(self.init_temperature)), ())
        return jnp.exp(log_t) * cosines


class FixedClassHead(nn.Module):
    """The baseline that cannot change its action space: an MLP over `num_classes` option positions
    plus EOS, blind to the option tokens. Positions past num_classes get NEG_INF (they can never be
    chosen), so the head only works with the vocabulary, in the order, it was trained on."""

    num_classes: int
    dtype: jnp.dtype = jnp.float32

    def keys(self, options: jax.Array, project: Callable[[jax.Array], jax.Array]) -> jax.Array:
        """The number of option slots is all this head takes from the options: [B, K + 1, 0]."""
        return options[..., :0]

    @nn.compact
    def __call__(self, pred: jax.Array, keys: jax.Array) -> jax.Array:
        """pred [B, T, d], keys [B, K + 1, 0] -> logits [B, T, K + 1], EOS last."""
        h = nn.gelu(nn.Dense(pred.shape[-1], kernel_init=dense_init(), dtype=self.dtype, name="hidden")(pred))
        scores = nn.Dense(self.num_classes + 1, kernel_init=dense_init(), dtype=self.dtype, name="out")(h)
        scores = scores.astype(jnp.float32)
        k = keys.shape[-2] - 1
        options = scores[..., : min(k, self.num_classes)]
        beyond = jnp.full((*scores.shape[:-1], max(k - self.num_classes, 0)), NEG_INF, jnp.float32)
        return jnp.concatenate([options, beyond, scores[..., -1:]], axis=-1)


# PolicyConfig.head -> the head it builds, from the config and the compute dtype.
HEADS: dict[str, Callable[[Any, Any], nn.Module]] = {
    "attention": lambda c, dtype: AttentionScoreHead(c.key_dim, dtype),
    "cosine": lambda c, dtype: CosineHead(c.cosine_learned_temperature, c.cosine_init_temperature),
    "fixed": lambda c, dtype: FixedClassHead(c.fixed_classes, dtype),
}
