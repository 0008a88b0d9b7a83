"""The transformer pieces shared by ViLT and FLAVA, named after Hugging Face's modules so that a
checkpoint's keys map onto them mechanically.

Both models use the same pre-LN (ViT-style) layer: x + Attn(LN_before(x)), then h + W2 gelu(W1 LN_after(h)),
with exact (erf) GELU and LayerNorm eps from the config (1e-12 in both): the parity traps of
shared/notes/hf-encoders.md.
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp


def torch_linear(features: int, name: str, dtype=jnp.float32) -> nn.Dense:
    """A Dense whose kernel maps to a torch nn.Linear weight (transposed)."""
    return nn.Dense(features, name=name, dtype=dtype, param_dtype=jnp.float32)


class SelfAttention(nn.Module):
    """HF's {Vilt,Flava}Attention: query/key/value projections, scaled softmax, output dense."""

    hidden_size: int
    num_heads: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> jax.Array:
        """x [B, L, d], mask [B, L] bool (keys that may be attended) -> [B, L, d]."""
        b, length, d = x.shape
        head_dim = d // self.num_heads

        def heads(name):
            dense = torch_linear(d, name, self.dtype)
            return dense(x).reshape(b, length, self.num_heads, head_dim)

        q, k, v = heads("query"), heads("key"), heads("value")
        scores = jnp.einsum("blhd,bshd->bhls", q, k) / math.sqrt(head_dim)
        scores = jnp.where(mask[:, None, None, :], scores, jnp.finfo(scores.dtype).min)
        weights = jax.nn.softmax(scores.astype(jnp.float32), axis=-1).astype(self.dtype)
        out = jnp.einsum("bhls,bshd->blhd", weights, v).reshape(b, length, d)
        return out


class Layer(nn.Module):
    """HF's ViltLayer / FlavaLayer."""

    hidden_size: int
    num_heads: int
    intermediate_size: int
    eps: float
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> jax.Array:
        ln = dict(epsilon=self.eps, dtype=self.dtype, param_dtype=jnp.float32)
        h = nn.LayerNorm(name="layernorm_before", **ln)(x)
        h = AttentionBlock(self.hidden_size, self.num_heads, self.dtype, name="attention")(h, mask)
        x = x + h
        h = nn.LayerNorm(name="layernorm_after", **ln)(x)
        h = nn.gelu(DenseBlock(self.intermediate_size, self.dtype, name="intermediate")(h), approximate=False)
        return x + DenseBlock(self.hidden_size, self.dtype, name="output")(h)


class AttentionBlock(nn.Module):
    """attention.attention.{query,key,value} and attention.output.dense, as HF nests them."""

    hidden_size: int
    num_heads: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, mask):
        h = SelfAttention(self.hidden_size, self.num_heads, self.dtype, name="attention")(x, mask)
        return DenseBlock(self.hidden_size, self.dtype, name="output")(h)


class DenseBlock(nn.Module):
    """A module holding one Dense called `dense` (HF's intermediate.dense, output.dense, pooler.dense)."""

    features: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x):
        return torch_linear(self.features, "dense", self.dtype)(x)


class Encoder(nn.Module):
    """`num_layers` Layers named layer_0..layer_{n-1} (HF: encoder.layer.{i})."""

    num_layers: int
    hidden_size: int
    num_heads: int
    intermediate_size: int
    eps: float
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> jax.Array:
        for i in range(self.num_layers):
            x = Layer(
                self.hidden_size, self.num_heads, self.intermediate_size, self.eps, self.dtype, name=f"layer_{i}"
            )(x, mask)
        return x


class Pooler(nn.Module):
    """HF's pooler: tanh(dense(x[:, 0]))."""

    hidden_size: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return jnp.tanh(torch_linear(self.hidden_size, "dense", self.dtype)(x[:, 0]))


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
    dtype: jnp.dtype = jnp.float32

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


class BertEmbeddings(nn.Module):
    """Word + token type + position embeddings, then LayerNorm (HF: ViLT's text_embeddings, FLAVA's text
    embeddings)."""

    vocab_size: int
    type_vocab_size: int
    max_positions: int
    hidden_size: int
    eps: float
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, input_ids: jax.Array, token_type_ids: jax.Array) -> jax.Array:
        """[B, T] ids -> [B, T, d]."""
        emb = {"features": self.hidden_size, "param_dtype": jnp.float32}
        x = nn.Embed(self.vocab_size, name="word_embeddings", **emb)(input_ids)
        x = x + nn.Embed(self.type_vocab_size, name="token_type_embeddings", **emb)(token_type_ids)
        x = x + nn.Embed(self.max_positions, name="position_embeddings", **emb)(jnp.arange(input_ids.shape[1]))
        ln = nn.LayerNorm(epsilon=self.eps, dtype=self.dtype, param_dtype=jnp.float32, name="LayerNorm")
        return ln(x.astype(self.dtype))
