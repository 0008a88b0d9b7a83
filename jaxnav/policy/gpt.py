"""A pre-LN causal transformer (GPT-2 style) that runs on a whole sequence or one token at a time.

Both paths use the same blocks: given a key/value cache and a write index, a block writes the new
keys/values into the cache and attends over it, so incremental decoding reproduces the full pass.
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp

# Finite, so a row with every key masked (a padded episode) yields a uniform softmax, not NaN.
NEG_INF = -1e9

Cache = list[dict[str, jax.Array]]  # one {"k", "v": [B, S, H, Dh]} per layer


def dense_init(std: float = 0.02) -> nn.initializers.Initializer:
    return nn.initializers.normal(stddev=std)


def layer_norm(eps: float, dtype: jnp.dtype, name: str) -> nn.LayerNorm:
    """A LayerNorm with float32 statistics whatever `dtype`, and the exact variance E[(x - mean)^2]
    (flax's default E[x^2] - E[x]^2 cancels catastrophically when the residual stream has a large mean)."""
    return nn.LayerNorm(epsilon=eps, dtype=dtype, use_fast_variance=False, name=name)


class CausalSelfAttention(nn.Module):
    """Multi-head self-attention; `mask` says which (query, key) pairs may attend."""

    n_heads: int
    n_layers: int
    dropout: float
    dtype: jnp.dtype = jnp.float32  # of the matmuls; the softmax runs in float32

    @nn.compact
    def __call__(
        self,
        x: jax.Array,  # [B, L, d]
        mask: jax.Array,  # [B | 1, 1, L, S] bool
        cache: dict[str, jax.Array] | None = None,  # {"k", "v": [B, S, H, Dh]}
        index: jax.Array | None = None,  # cache slot of x[:, 0]
        deterministic: bool = True,
    ) -> tuple[jax.Array, dict[str, jax.Array] | None]:
        b, length, d = x.shape
        head_dim = d // self.n_heads
        qkv = nn.Dense(3 * d, kernel_init=dense_init(), dtype=self.dtype, name="qkv")(x)
        q, k, v = jnp.split(qkv.reshape(b, length, 3 * self.n_heads, head_dim), 3, axis=2)
        if cache is not None:
            k = jax.lax.dynamic_update_slice(cache["k"], k.astype(cache["k"].dtype), (0, index, 0, 0))
            v = jax.lax.dynamic_update_slice(cache["v"], v.astype(cache["v"].dtype), (0, index, 0, 0))
            cache = {"k": k, "v": v}
        scores = jnp.einsum("blhd,bshd->bhls", q, k) / math.sqrt(head_dim)
        weights = jax.nn.softmax(jnp.where(mask, scores.astype(jnp.float32), NEG_INF), axis=-1).astype(v.dtype)
        weights = nn.Dropout(self.dropout)(weights, deterministic=deterministic)
        y = jnp.einsum("bhls,bshd->blhd", weights, v).reshape(b, length, d)
        # GPT-2's scaled init of the residual projections keeps the residual stream's variance flat.
        y = nn.Dense(d, kernel_init=dense_init(0.02 / math.sqrt(2 * self.n_layers)), dtype=self.dtype, name="proj")(y)
        return nn.Dropout(self.dropout)(y, deterministic=deterministic), cache


class Block(nn.Module):
    """x + Attn(LN(x)), then x + MLP(LN(x))."""

    n_heads: int
    n_layers: int
    mlp_ratio: int
    dropout: float
    eps: float
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, mask, cache=None, index=None, deterministic=True):
        d = x.shape[-1]
        dense = dict(dtype=self.dtype)
        h, cache = CausalSelfAttention(self.n_heads, self.n_layers, self.dropout, self.dtype, name="attn")(
            layer_norm(self.eps, self.dtype, "ln_1")(x), mask, cache, index, deterministic
        )
        x = x + h
        h = layer_norm(self.eps, self.dtype, "ln_2")(x)
        h = nn.gelu(nn.Dense(self.mlp_ratio * d, kernel_init=dense_init(), name="fc", **dense)(h))
        h = nn.Dense(d, kernel_init=dense_init(0.02 / math.sqrt(2 * self.n_layers)), name="fc_proj", **dense)(h)
        return x + nn.Dropout(self.dropout)(h, deterministic=deterministic), cache


class CausalTransformer(nn.Module):
    """A stack of pre-LN blocks and a final LayerNorm."""

    n_layers: int
    n_heads: int
    mlp_ratio: int = 4
    dropout: float = 0.0
    eps: float = 1e-5
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(
        self,
        x: jax.Array,  # [B, L, d]
        mask: jax.Array,  # [B | 1, 1, L, S] bool
        cache: Cache | None = None,
        index: jax.Array | None = None,
        deterministic: bool = True,
    ) -> tuple[jax.Array, Cache | None]:
        new_cache = [] if cache is not None else None
        for i in range(self.n_layers):
            layer_cache = cache[i] if cache is not None else None
            x, layer_cache = Block(
                self.n_heads, self.n_layers, self.mlp_ratio, self.dropout, self.eps, self.dtype, name=f"block_{i}"
            )(x, mask, layer_cache, index, deterministic)
            if new_cache is not None:
                new_cache.append(layer_cache)
        return layer_norm(self.eps, self.dtype, "ln_f")(x), new_cache


def empty_cache(n_layers: int, batch: int, length: int, n_heads: int, head_dim: int, dtype=jnp.float32) -> Cache:
    """Zeroed key/value buffers for `length` positions."""
    shape = (batch, length, n_heads, head_dim)
    return [{"k": jnp.zeros(shape, dtype), "v": jnp.zeros(shape, dtype)} for _ in range(n_layers)]
