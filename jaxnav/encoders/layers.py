"""The transformer pieces shared by ViLT and FLAVA, named after Hugging Face's modules so that a
checkpoint's keys map onto them mechanically.

Both models use the same pre-LN (ViT-style) layer: x + Attn(LN_before(x)), then h + W2 gelu(W1 LN_after(h)),
with exact (erf) GELU and LayerNorm eps from the config (1e-12 in both): the parity traps of
shared/notes/hf-encoders.md. Every LayerNorm computes its variance as E[(x - mean)^2]: flax's default
E[x^2] - E[x]^2 cancels catastrophically on the large common-mode values of real checkpoints.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp


def torch_linear(features: int, name: str, dtype=jnp.float32) -> nn.Dense:
    """A Dense whose kernel maps to a torch nn.Linear weight (transposed)."""
    return nn.Dense(features, name=name, dtype=dtype, param_dtype=jnp.float32)


def layer_norm(eps: float, dtype: Any, name: str) -> nn.LayerNorm:
    """torch's LayerNorm: exact variance, float32 statistics, parameters float32 whatever `dtype`."""
    return nn.LayerNorm(epsilon=eps, dtype=dtype, param_dtype=jnp.float32, use_fast_variance=False, name=name)


class SelfAttention(nn.Module):
    """HF's {Vilt,Flava}SelfAttention: query/key/value projections and the scaled softmax."""

    hidden_size: int
    num_heads: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> jax.Array:
        """x [B, L, d], mask [B, L] bool (keys that may be attended) -> [B, L, d]."""
        b, length, d = x.shape
        head_dim = d // self.num_heads

        def heads(name):
            return torch_linear(d, name, self.dtype)(x).reshape(b, length, self.num_heads, head_dim)

        q, k, v = heads("query"), heads("key"), heads("value")
        scores = jnp.einsum("blhd,bshd->bhls", q, k) / math.sqrt(head_dim)
        scores = jnp.where(mask[:, None, None, :], scores, jnp.finfo(scores.dtype).min)
        weights = jax.nn.softmax(scores.astype(jnp.float32), axis=-1).astype(self.dtype)
        return jnp.einsum("bhls,bshd->blhd", weights, v).reshape(b, length, d)


class AttentionBlock(nn.Module):
    """attention.attention.{query,key,value} and attention.output.dense, as HF nests them."""

    hidden_size: int
    num_heads: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> jax.Array:
        h = SelfAttention(self.hidden_size, self.num_heads, self.dtype, name="attention")(x, mask)
        return DenseBlock(self.hidden_size, self.dtype, name="output")(h)


class DenseBlock(nn.Module):
    """A module holding one Dense called `dense` (HF's intermediate.dense, output.dense, pooler.dense)."""

    features: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return torch_linear(self.features, "dense", self.dtype)(x)


class Layer(nn.Module):
    """HF's ViltLayer / FlavaLayer."""

    hidden_size: int
    num_heads: int
    intermediate_size: int
    eps: float
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> jax.Array:
        h = layer_norm(self.eps, self.dtype, "layernorm_before")(x)
        x = x + AttentionBlock(self.hidden_size, self.num_heads, self.dtype, name="attention")(h, mask)
        h = layer_norm(self.eps, self.dtype, "layernorm_after")(x)
        h = nn.gelu(DenseBlock(self.intermediate_size, self.dtype, name="intermediate")(h), approximate=False)
        return x + DenseBlock(self.hidden_size, self.dtype, name="output")(h)


class LayerStack(nn.Module):
    """`num_layers` Layers named layer_0..layer_{n-1} (HF: encoder.layer.{i})."""

    num_layers: int
    hidden_size: int
    num_heads: int
    intermediate_size: int
    eps: float
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> tuple[jax.Array, ...]:
        """x [B, L, d] -> the input and every layer's output (HF's hidden_states), each [B, L, d]."""
        states = [x]
        for i in range(self.num_layers):
            layer = Layer(
                self.hidden_size, self.num_heads, self.intermediate_size, self.eps, self.dtype, name=f"layer_{i}"
            )
            states.append(layer(states[-1], mask))
        return tuple(states)


def transformer_tower(module: nn.Module, config: Any, x: jax.Array, mask: jax.Array) -> dict[str, Any]:
    """HF's encoder + final layernorm + pooler, declared in the calling module under those names.

    x [B, L, d], mask [B, L] bool -> hidden_states (input and every layer, before the final LayerNorm),
    last_hidden_state [B, L, d] (after it) and pooler_output [B, d] (tanh(dense(token 0)))."""
    c, dtype = config, module.dtype
    states = LayerStack(
        c.num_hidden_layers,
        c.hidden_size,
        c.num_attention_heads,
        c.intermediate_size,
        c.layer_norm_eps,
        dtype,
        name="encoder",
    )(x, mask)
    out = layer_norm(c.layer_norm_eps, dtype, "layernorm")(states[-1])
    pooled = jnp.tanh(DenseBlock(c.hidden_size, dtype, name="pooler")(out[:, 0]))
    return {"hidden_states": states, "last_hidden_state": out, "pooler_output": pooled}


def patchify(pixel_values: jax.Array, patch: int) -> jax.Array:
    """[B, C, H, W] -> [B, H/p, W/p, C*p*p], flattened in the order of a torch conv weight [d, C, p, p]."""
    b, c, h, w = pixel_values.shape
    x = pixel_values.reshape(b, c, h // patch, patch, w // patch, patch)
    return x.transpose(0, 2, 4, 1, 3, 5).reshape(b, h // patch, w // patch, c * patch * patch)


class PatchEmbedding(nn.Module):
    """A conv with kernel = stride = patch as a matmul over patches (HF: patch_embeddings.projection)."""

    hidden_size: int
    patch: int
    channels: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, pixel_values: jax.Array) -> jax.Array:
        """[B, C, H, W] -> [B, H/p, W/p, d]."""
        weight, bias = TorchConv((self.hidden_size, self.channels, self.patch, self.patch), name="projection")()
        patches = patchify(pixel_values.astype(self.dtype), self.patch)
        return patches @ weight.reshape(self.hidden_size, -1).T.astype(self.dtype) + bias.astype(self.dtype)


class TorchConv(nn.Module):
    """A conv's weight [out, in, kh, kw] and bias [out], kept in torch layout."""

    shape: tuple[int, int, int, int]

    @nn.compact
    def __call__(self) -> tuple[jax.Array, jax.Array]:
        weight = self.param("weight", nn.initializers.normal(0.02), self.shape)
        return weight, self.param("bias", nn.initializers.zeros, (self.shape[0],))


def image_patch_tokens(
    module: nn.Module, config: Any, grid: tuple[int, int], pixel_values: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """HF's ViT-style image embeddings (cls_token, position_embeddings, patch_embeddings), declared in the
    calling module: pixel_values [B, C, H, W] -> patches [B, H/p, W/p, d], the checkpoint's spatial
    positions [grid_h, grid_w, d] (to be resized by the caller) and the cls row [B, 1, d] (cls + position 0)."""
    d, p = config.hidden_size, config.patch_size
    cls_token = module.param("cls_token", nn.initializers.normal(0.02), (1, 1, d))
    positions = module.param("position_embeddings", nn.initializers.normal(0.02), (1, grid[0] * grid[1] + 1, d))
    patches = PatchEmbedding(d, p, config.num_channels, module.dtype, name="patch_embeddings")(pixel_values)
    cls = jnp.broadcast_to(cls_token + positions[:, :1], (patches.shape[0], 1, d)).astype(module.dtype)
    return patches, positions[0, 1:].reshape(grid[0], grid[1], d), cls


class BertEmbeddings(nn.Module):
    """Word + token type + position embeddings, then LayerNorm (HF: ViLT's text_embeddings, FLAVA's text
    embeddings). `config` has vocab_size, type_vocab_size, max_position_embeddings, hidden_size, layer_norm_eps."""

    config: Any
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, input_ids: jax.Array, token_type_ids: jax.Array) -> jax.Array:
        """[B, T] ids -> [B, T, d]."""
        c = self.config
        emb = {"features": c.hidden_size, "param_dtype": jnp.float32}
        x = nn.Embed(c.vocab_size, name="word_embeddings", **emb)(input_ids)
        x = x + nn.Embed(c.type_vocab_size, name="token_type_embeddings", **emb)(token_type_ids)
        x = x + nn.Embed(c.max_position_embeddings, name="position_embeddings", **emb)(jnp.arange(input_ids.shape[1]))
        return layer_norm(c.layer_norm_eps, self.dtype, "LayerNorm")(x.astype(self.dtype))


def matmul_precision(precision: str | None):
    """The context the models trace under: "highest" keeps fp32 matmuls fp32 on accelerators (JAX would
    otherwise allow TF32 on GPUs, where torch does not); None leaves JAX's default."""
    return contextlib.nullcontext() if precision is None else jax.default_matmul_precision(precision)
