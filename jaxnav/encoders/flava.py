"""FLAVA (Singh et al., 2022) as a Flax module that computes what `transformers.FlavaModel` computes.

Image encoder (ViT-B/16), text encoder (pre-LN like the others), and the multimodal encoder over
[mm_cls ; image ; text]. The image-to-multimodal and text-to-multimodal projections take the encoders'
states *before* their final LayerNorm, as HF does. Extension: HF's FlavaModel only takes 224x224
images; other sizes (multiples of the patch) work here by interpolating the position embeddings
bicubically as torch does (a = -0.75, align_corners=False), and 224 is left untouched.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxnav.encoders.interpolate import resize_bicubic
from jaxnav.encoders.layers import BertEmbeddings, Encoder, PatchEmbedding, Pooler, torch_linear


@dataclasses.dataclass(frozen=True)
class FlavaTowerConfig:
    """One of FLAVA's three transformers (HF's Flava{Image,Text,Multimodal}Config fields used here)."""

    hidden_size: int = 768
    num_hidden_layers: int = 12
    num_attention_heads: int = 12
    intermediate_size: int = 3072
    layer_norm_eps: float = 1e-12
    image_size: int = 224
    patch_size: int = 16
    num_channels: int = 3
    vocab_size: int = 30522
    type_vocab_size: int = 2
    max_position_embeddings: int = 512


@dataclasses.dataclass(frozen=True)
class FlavaConfig:
    image: FlavaTowerConfig = FlavaTowerConfig()
    text: FlavaTowerConfig = FlavaTowerConfig()
    multimodal: FlavaTowerConfig = FlavaTowerConfig(num_hidden_layers=6)
    projection_dim: int = 768

    @property
    def hidden_size(self) -> int:
        return self.multimodal.hidden_size

    @property
    def max_position_embeddings(self) -> int:
        return self.text.max_position_embeddings

    @property
    def image_size(self) -> int:
        return self.image.image_size

    @property
    def num_channels(self) -> int:
        return self.image.num_channels

    @classmethod
    def from_hf_dict(cls, d: dict[str, Any]) -> FlavaConfig:
        if d.get("model_type") != "flava":
            raise ValueError(f"config.json has model_type {d.get('model_type')!r}, expected 'flava'")
        names = {f.name for f in dataclasses.fields(FlavaTowerConfig)}

        def tower(key, **defaults):
            sub = {**defaults, **(d.get(key) or {})}
            if sub.get("hidden_act", "gelu") != "gelu" or not sub.get("qkv_bias", True):
                raise ValueError(f"{key}: only hidden_act='gelu' with qkv_bias=True is supported")
            if key == "multimodal_config" and not sub.get("use_cls_token", True):
                raise ValueError("multimodal_config.use_cls_token=False is not supported")
            return FlavaTowerConfig(**{k: v for k, v in sub.items() if k in names})

        return cls(
            tower("image_config"),
            tower("text_config"),
            tower("multimodal_config", num_hidden_layers=6),
            d.get("projection_dim", 768),
        )


def tower(c: FlavaTowerConfig, dtype, x: jax.Array, mask: jax.Array):
    """Encoder + final LayerNorm + pooler, as submodules of the calling module (HF: encoder, layernorm,
    pooler); returns (pre-LN states, post-LN states, pooled)."""
    h = Encoder(
        c.num_hidden_layers,
        c.hidden_size,
        c.num_attention_heads,
        c.intermediate_size,
        c.layer_norm_eps,
        dtype,
        name="encoder",
    )(x, mask)
    out = nn.LayerNorm(epsilon=c.layer_norm_eps, dtype=dtype, param_dtype=jnp.float32, name="layernorm")(h)
    return h, out, Pooler(c.hidden_size, dtype, name="pooler")(out)


class ImageEmbeddings(nn.Module):
    """cls + patches + positions (HF: image_model.embeddings; the unused mask_token is kept for loading)."""

    config: FlavaTowerConfig
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, pixel_values: jax.Array) -> jax.Array:
        c = self.config
        d, grid0 = c.hidden_size, c.image_size // c.patch_size
        cls_token = self.param("cls_token", nn.initializers.normal(0.02), (1, 1, d))
        self.param("mask_token", nn.initializers.zeros, (1, 1, d))
        positions = self.param("position_embeddings", nn.initializers.normal(0.02), (1, grid0 * grid0 + 1, d))
        patches = PatchEmbedding(d, c.patch_size, c.num_channels, self.dtype, name="patch_embeddings")(pixel_values)
        b, gh, gw, _ = patches.shape
        spatial = positions[0, 1:]
        if (gh, gw) != (grid0, grid0):
            spatial = resize_bicubic(spatial.reshape(grid0, grid0, d), gh, gw).reshape(gh * gw, d)
        x = patches.reshape(b, gh * gw, d) + spatial.astype(self.dtype)
        cls = jnp.broadcast_to(cls_token + positions[:, :1], (b, 1, d)).astype(self.dtype)
        return jnp.concatenate([cls, x], axis=1)


class ImageModel(nn.Module):
    config: FlavaTowerConfig
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, pixel_values):
        x = ImageEmbeddings(self.config, self.dtype, name="embeddings")(pixel_values)
        return tower(self.config, self.dtype, x, jnp.ones(x.shape[:2], bool))


class TextModel(nn.Module):
    config: FlavaTowerConfig
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, input_ids, attention_mask, token_type_ids):
        c = self.config
        x = BertEmbeddings(
            c.vocab_size,
            c.type_vocab_size,
            c.max_position_embeddings,
            c.hidden_size,
            c.layer_norm_eps,
            self.dtype,
            name="embeddings",
        )(input_ids, token_type_ids)
        return tower(c, self.dtype, x, attention_mask.astype(bool))


class MultimodalModel(nn.Module):
    config: FlavaTowerConfig
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array):
        cls = self.param("cls_token", nn.initializers.normal(0.02), (1, 1, self.config.hidden_size))
        x = jnp.concatenate([jnp.broadcast_to(cls, (x.shape[0], 1, x.shape[2])).astype(self.dtype), x], axis=1)
        mask = jnp.concatenate([jnp.ones((x.shape[0], 1), bool), mask], axis=1)
        return tower(self.config, self.dtype, x, mask)


class FlavaModel(nn.Module):
    """image_embeddings [B, 1+P, d], text_embeddings [B, T, d], multimodal_embeddings [B, 1+1+P+T, d]."""

    config: FlavaConfig
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(
        self,
        input_ids: jax.Array,  # [B, T]
        attention_mask: jax.Array,  # [B, T]
        token_type_ids: jax.Array,  # [B, T]
        pixel_values: jax.Array,  # [B, C, H, W]
    ) -> dict[str, jax.Array]:
        c = self.config
        image_states, image_embeddings, image_pooled = ImageModel(c.image, self.dtype, name="image_model")(pixel_values)
        text_states, text_embeddings, text_pooled = TextModel(c.text, self.dtype, name="text_model")(
            input_ids, attention_mask, token_type_ids
        )
        mm_dim = c.multimodal.hidden_size
        image_mm = torch_linear(mm_dim, "image_to_mm_projection", self.dtype)(image_states)  # pre-LN states
        text_mm = torch_linear(mm_dim, "text_to_mm_projection", self.dtype)(text_states)
        mm_mask = jnp.concatenate([jnp.ones(image_mm.shape[:2], bool), attention_mask.astype(bool)], axis=1)
        _, mm_embeddings, mm_pooled = MultimodalModel(c.multimodal, self.dtype, name="multimodal_model")(
            jnp.concatenate([image_mm, text_mm], axis=1), mm_mask
        )
        self.param("logit_scale", nn.initializers.constant(2.6592), ())
        return {
            "image_embeddings": image_embeddings,
            "text_embeddings": text_embeddings,
            "multimodal_embeddings": mm_embeddings,
            "multimodal_pooler_output": mm_pooled,
            "image_pooler_output": image_pooled,
            "text_pooler_output": text_pooled,
            "image_features": torch_linear(c.projection_dim, "image_projection", self.dtype)(image_embeddings[:, 0]),
            "text_features": torch_linear(c.projection_dim, "text_projection", self.dtype)(text_embeddings[:, 0]),
        }
