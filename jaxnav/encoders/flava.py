"""FLAVA (Singh et al., 2022) as a Flax module that computes what `transformers.FlavaModel` computes.

Image encoder (ViT-B/16), text encoder (pre-LN like the others), and the multimodal encoder over
[mm_cls ; image ; text]. The image-to-multimodal and text-to-multimodal projections take the encoders'
states *before* their final LayerNorm, as HF does. Extension: HF's FlavaModel only takes images of the
configured size; other sizes (multiples of the patch) work here by interpolating the position embeddings
bicubically as torch does (a = -0.75, align_corners=False), and the configured size is left untouched.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxnav.encoders.interpolate import resize_bicubic
from jaxnav.encoders.kind import TEXT_KEYS, ModelKind, image_inputs, text_inputs
from jaxnav.encoders.layers import (
    BertEmbeddings,
    image_patch_tokens,
    matmul_precision,
    torch_linear,
    transformer_tower,
)

TOWERS = ("image_config", "text_config", "multimodal_config")


@dataclasses.dataclass(frozen=True)
class FlavaTowerConfig:
    """One of FLAVA's three transformers (HF's Flava{Image,Text,Multimodal}Config fields used here)."""

    hidden_size: int = 768
    num_hidden_layers: int = 12
    num_attention_heads: int = 12
    intermediate_size: int = 3072
    layer_norm_eps: float = 1e-12
    image_size: int | tuple[int, int] = 224
    patch_size: int = 16
    num_channels: int = 3
    mask_token: bool = True  # image tower: whether the checkpoint holds the (unused) mask token
    vocab_size: int = 30522
    type_vocab_size: int = 2
    max_position_embeddings: int = 512

    @property
    def image_shape(self) -> tuple[int, int]:
        """(height, width) of HF's image_size (an int, or [h, w])."""
        size = self.image_size
        return (size, size) if isinstance(size, int) else (int(size[0]), int(size[1]))


def tower_dict(d: dict[str, Any], key: str) -> dict[str, Any]:
    """A tower's HF config, legacy `<key>_dict` values taking precedence as transformers gives them."""
    return {**(d.get(key) or {}), **(d.get(f"{key}_dict") or {})}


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
    def vocab_size(self) -> int:
        return self.text.vocab_size

    @property
    def image_shape(self) -> tuple[int, int]:
        return self.image.image_shape

    @property
    def num_channels(self) -> int:
        return self.image.num_channels

    @classmethod
    def from_hf_dict(cls, d: dict[str, Any]) -> FlavaConfig:
        if d.get("model_type") != "flava":
            raise ValueError(f"config.json has model_type {d.get('model_type')!r}, expected 'flava'")
        names = {f.name for f in dataclasses.fields(FlavaTowerConfig)}

        def tower(key, **defaults):
            sub = {**defaults, **tower_dict(d, key)}
            if sub.get("hidden_act", "gelu") != "gelu" or not sub.get("qkv_bias", True):
                raise ValueError(f"{key}: only hidden_act='gelu' with qkv_bias=True is supported")
            if key == "multimodal_config" and not sub.get("use_cls_token", True):
                raise ValueError("multimodal_config.use_cls_token=False is not supported")
            if isinstance(sub.get("image_size"), list):
                sub["image_size"] = tuple(sub["image_size"])
            return FlavaTowerConfig(**{k: v for k, v in sub.items() if k in names})

        return cls(
            tower("image_config"),
            tower("text_config"),
            tower("multimodal_config", num_hidden_layers=6),
            d.get("projection_dim", 768),
        )


class ImageEmbeddings(nn.Module):
    """cls + patches + positions (HF: image_model.embeddings; the unused mask_token is kept for loading)."""

    config: FlavaTowerConfig
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, pixel_values: jax.Array) -> jax.Array:
        c = self.config
        grid = (c.image_shape[0] // c.patch_size, c.image_shape[1] // c.patch_size)
        if c.mask_token:
            self.param("mask_token", nn.initializers.zeros, (1, 1, c.hidden_size))
        patches, spatial, cls = image_patch_tokens(self, c, grid, pixel_values)
        b, gh, gw, d = patches.shape
        if (gh, gw) != grid:
            if grid[0] != grid[1]:
                raise ValueError(f"images of {c.image_shape} only: the position grid {grid} is not square")
            spatial = resize_bicubic(spatial, gh, gw)
        x = patches.reshape(b, gh * gw, d) + spatial.reshape(gh * gw, d).astype(self.dtype)
        return jnp.concatenate([cls, x], axis=1)


class ImageModel(nn.Module):
    config: FlavaTowerConfig
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, pixel_values: jax.Array) -> dict[str, Any]:
        x = ImageEmbeddings(self.config, self.dtype, name="embeddings")(pixel_values)
        return transformer_tower(self, self.config, x, jnp.ones(x.shape[:2], bool))


class TextModel(nn.Module):
    config: FlavaTowerConfig
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, input_ids: jax.Array, attention_mask: jax.Array, token_type_ids: jax.Array) -> dict[str, Any]:
        x = BertEmbeddings(self.config, self.dtype, name="embeddings")(input_ids, token_type_ids)
        return transformer_tower(self, self.config, x, attention_mask.astype(bool))


class MultimodalModel(nn.Module):
    config: FlavaTowerConfig
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> dict[str, Any]:
        cls = self.param("cls_token", nn.initializers.normal(0.02), (1, 1, self.config.hidden_size))
        x = jnp.concatenate([jnp.broadcast_to(cls, (x.shape[0], 1, x.shape[2])).astype(self.dtype), x], axis=1)
        mask = jnp.concatenate([jnp.ones((x.shape[0], 1), bool), mask], axis=1)
        return transformer_tower(self, self.config, x, mask)


class FlavaModel(nn.Module):
    """HF's FlavaModelOutput: image_embeddings [B, 1+P, d], text_embeddings [B, T, d],
    multimodal_embeddings [B, 1+1+P+T, d], each tower's output ({image,text,multimodal}_output with
    last_hidden_state, pooler_output, hidden_states), and the contrastive features [B, projection_dim]."""

    config: FlavaConfig
    dtype: Any = jnp.float32
    precision: str | None = "highest"

    @nn.compact
    def __call__(
        self,
        input_ids: jax.Array,  # [B, T]
        attention_mask: jax.Array,  # [B, T]
        token_type_ids: jax.Array,  # [B, T]
        pixel_values: jax.Array,  # [B, C, H, W]
    ) -> dict[str, Any]:
        with matmul_precision(self.precision):
            return self.towers(input_ids, attention_mask, token_type_ids, pixel_values)

    def towers(self, input_ids, attention_mask, token_type_ids, pixel_values) -> dict[str, Any]:
        c = self.config
        image = ImageModel(c.image, self.dtype, name="image_model")(pixel_values)
        text = TextModel(c.text, self.dtype, name="text_model")(input_ids, attention_mask, token_type_ids)
        mm_dim = c.multimodal.hidden_size
        image_mm = torch_linear(mm_dim, "image_to_mm_projection", self.dtype)(image["hidden_states"][-1])  # pre-LN
        text_mm = torch_linear(mm_dim, "text_to_mm_projection", self.dtype)(text["hidden_states"][-1])
        mm_mask = jnp.concatenate([jnp.ones(image_mm.shape[:2], bool), attention_mask.astype(bool)], axis=1)
        multimodal = MultimodalModel(c.multimodal, self.dtype, name="multimodal_model")(
            jnp.concatenate([image_mm, text_mm], axis=1), mm_mask
        )
        self.param("logit_scale", nn.initializers.constant(2.6592), ())
        project = {n: torch_linear(c.projection_dim, f"{n}_projection", self.dtype) for n in ("image", "text")}
        return {
            "image_embeddings": image["last_hidden_state"],
            "image_output": image,
            "text_embeddings": text["last_hidden_state"],
            "text_output": text,
            "multimodal_embeddings": multimodal["last_hidden_state"],
            "multimodal_output": multimodal,
            "multimodal_pooler_output": multimodal["pooler_output"],
            "image_pooler_output": image["pooler_output"],
            "text_pooler_output": text["pooler_output"],
            "image_features": project["image"](image["last_hidden_state"][:, 0]),
            "text_features": project["text"](text["last_hidden_state"][:, 0]),
        }


# --- the family, as jaxnav reads, runs and builds it --------------------------------------------------


def flava_inputs(cfg: FlavaConfig, inputs: dict[str, Any], patch_key) -> dict[str, Any]:
    """FLAVA's inputs: text and a [B, C, H, W] image (the configured size as HF; other multiples of the
    patch interpolate the positions)."""
    arrays = text_inputs(inputs, cfg.max_position_embeddings)
    b = arrays["input_ids"].shape[0]
    arrays["pixel_values"] = image_inputs(inputs, b, cfg.image.num_channels, cfg.image.patch_size)
    return arrays


def flava_processor(folder: str, tokenizer):
    from transformers import FlavaProcessor
    from transformers.models.flava.image_processing_pil_flava import FlavaImageProcessorPil

    return FlavaProcessor(image_processor=FlavaImageProcessorPil.from_pretrained(folder), tokenizer=tokenizer)


def random_config(fields: dict[str, Any], vocab_size: int, max_positions: int):
    """A transformers FlavaConfig of a random preset's fields (none: HF's default FlavaConfig)."""
    import transformers

    if not fields:
        return transformers.FlavaConfig()
    tower = fields["tower"]
    return transformers.FlavaConfig(
        image_config=dict(tower, **fields["image"]),
        text_config=dict(tower, vocab_size=vocab_size, max_position_embeddings=max_positions),
        multimodal_config=dict(tower, num_hidden_layers=fields["mm_layers"]),
        hidden_size=tower["hidden_size"],
        projection_dim=tower["hidden_size"],
    )


def random_processor(config: FlavaConfig, tokenizer):
    """HF's processor at the config's image size (the PIL image processor: no torch needed)."""
    from transformers import FlavaProcessor
    from transformers.models.flava.image_processing_pil_flava import FlavaImageProcessorPil

    height, width = config.image_shape
    size = {"height": height, "width": width}
    return FlavaProcessor(image_processor=FlavaImageProcessorPil(size=size, crop_size=size), tokenizer=tokenizer)


def pretrain_model(config: FlavaConfig):
    """FLAVA with FlavaForPreTraining's masked-text and matching heads (jaxnav.encoders.pretrain_heads)."""
    from jaxnav.encoders.pretrain_heads import FlavaPretrainModel  # the heads build on this module

    return FlavaPretrainModel(config)


FLAVA = ModelKind(
    name="flava",
    config_from_hf=FlavaConfig.from_hf_dict,
    module=FlavaModel,
    prepare=flava_inputs,
    input_keys=(*TEXT_KEYS, "pixel_values"),
    prefixes=("flava.",),
    ignore=(r".*position_ids", r".*token_type_ids"),
    embeddings={
        "multimodal_cls": lambda out: out["multimodal_embeddings"][:, 0],
        "multimodal_pooler": lambda out: out["multimodal_pooler_output"],
    },
    default_embedding="multimodal_cls",
    processor=flava_processor,
    pads_images=False,
    random_config=random_config,
    vocab_size=lambda hf_config: hf_config.text_config.vocab_size,
    random_processor=random_processor,
    pretrain_model=pretrain_model,
)
