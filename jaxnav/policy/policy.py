"""The decision policy: a causal GPT over s_1, a_1, s_2, a_2, ... and an option-scoring head.

The prediction for step t is read at the position of state t, so it sees s_1..s_t and a_1..a_{t-1}.
Column K of the logits is a learned end-of-episode (EOS) option appended to every vocabulary.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxnav.policy.config import PolicyConfig
from jaxnav.policy.gpt import Cache, CausalTransformer, dense_init
from jaxnav.policy.heads import HEADS, mask_options

STATE, ACTION = 0, 1  # modality ids


class InputProjection(nn.Module):
    """Maps encoder tokens [..., D] to the model width; the identity when D already equals it."""

    d_model: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        if x.shape[-1] == self.d_model:
            return x.astype(self.dtype)
        return nn.Dense(self.d_model, kernel_init=dense_init(), dtype=self.dtype, name="dense")(x)


class EOSToken(nn.Module):
    """A learned end-of-episode option token, as wide as the option tokens it joins."""

    @nn.compact
    def __call__(self, options: jax.Array) -> jax.Array:
        """options [B, K, D] -> [B, K + 1, D] with the EOS token last."""
        token = self.param("token", nn.initializers.normal(stddev=1.0), (options.shape[-1],))
        eos = jnp.broadcast_to(token.astype(options.dtype), (*options.shape[:-2], 1, options.shape[-1]))
        return jnp.concatenate([options, eos], axis=-2)


class Policy(nn.Module):
    """logits [B, T, K + 1] = Policy(states [B, T, D], actions [B, T, D], options [B, K, D], masks)."""

    config: PolicyConfig

    def setup(self):
        c = self.config
        dtype = jnp.dtype(c.dtype)
        self.project_in = InputProjection(c.d_model, dtype)
        emb = nn.initializers.normal(stddev=0.02)
        self.modality = self.param("modality", emb, (2, c.d_model))  # [state, action]
        self.state_pos = self.param("state_pos", emb, (c.max_steps, c.d_model))
        self.action_pos = self.param("action_pos", emb, (c.max_steps, c.d_model))
        self.embed_dropout = nn.Dropout(c.dropout)
        self.gpt = CausalTransformer(c.n_layers, c.n_heads, c.mlp_ratio, c.dropout, c.layer_norm_eps, dtype)
        self.eos = EOSToken()
        self.head = HEADS[c.head](c, dtype)

    def __call__(
        self,
        states: jax.Array,  # [B, T, D]
        actions: jax.Array,  # [B, T, D]
        options: jax.Array,  # [B, K, D]
        option_mask: jax.Array,  # [B, K] bool
        step_mask: jax.Array,  # [B, T] bool
        train: bool = False,
    ) -> jax.Array:  # [B, T, K + 1]
        b, t, _ = states.shape
        if t > self.config.max_steps:
            raise ValueError(f"episode has {t} steps but PolicyConfig.max_steps is {self.config.max_steps}")
        steps = jnp.arange(t)
        s = self.project_in(states) + self.modality[STATE] + self.state_pos[steps]
        a = self.project_in(actions) + self.modality[ACTION] + self.action_pos[steps]
        tokens = jnp.stack([s, a], axis=2).reshape(b, 2 * t, -1)  # s_1, a_1, s_2, a_2, ...
        tokens = self.embed_dropout(tokens, deterministic=not train)
        valid = jnp.repeat(step_mask, 2, axis=1)  # [B, 2T]
        causal = jnp.tril(jnp.ones((2 * t, 2 * t), bool))
        mask = causal[None, None] & valid[:, None, None, :]
        hidden, _ = self.gpt(tokens, mask, deterministic=not train)
        return self.score(hidden[:, 0::2], self.option_keys(options), option_mask)

    def option_keys(self, options: jax.Array) -> jax.Array:
        """options [B, K, D] -> head keys [B, K + 1, dk], EOS last; computed once per vocabulary."""
        return self.head.keys(self.eos(options), self.project_in)

    def score(self, pred: jax.Array, keys: jax.Array, option_mask: jax.Array) -> jax.Array:
        """pred [B, T, d], keys [B, K + 1, dk], option_mask [B, K] -> logits [B, T, K + 1]."""
        with_eos = jnp.concatenate([option_mask, jnp.ones_like(option_mask[:, :1])], axis=1)
        return mask_options(self.head(pred, keys), with_eos)

    def decode_token(
        self,
        token: jax.Array,  # [B, D]
        modality: jax.Array,  # int scalar: STATE or ACTION
        step: jax.Array,  # int scalar: the timestep t (0-based)
        cache: Cache,
    ) -> tuple[jax.Array, Cache]:
        """Feed one token at slot 2t + modality of the cache; returns its hidden state [B, d]."""
        x = self.project_in(token) + self.modality[modality]
        x = x + jnp.where(modality == STATE, self.state_pos[step], self.action_pos[step])
        index = 2 * step + modality
        slots = cache[0]["k"].shape[1]
        mask = (jnp.arange(slots) <= index)[None, None, None, :]
        hidden, cache = self.gpt(x[:, None], mask, cache, index)
        return hidden[:, 0], cache
