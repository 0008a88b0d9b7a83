"""ViLT (Kim et al., 2021) as a Flax module that computes what `transformers.ViltModel` computes.

One deliberate difference: HF permutes the image patches at random on every call (torch.multinomial);
here they come in raster order, valid patches first and then the padded ones, which is what HF gives
with multinomial replaced by the identity. The pooled output does not depend on the order. With a
positive `max_image_length` HF also keeps a random subset of the valid patches; here that subset is
drawn from a PRNG key passed to the call (`patch_key`), so it is reproducible.

The number of image tokens is decided by the input's shape, never its values, so the module traces
under `jax.jit`: every patch of the (padded) canvas, or `max_image_length` of them. HF keeps only the
batch's most valid patches; the extra rows here are masked padding (`Encoder.forward` trims them).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.encoders.interpolate import resize_bilinear_align_corners
from jaxnav.encoders.kind import TEXT_KEYS, ModelKind, image_inputs, text_inputs
from jaxnav.encoders.layers import BertEmbeddings, image_patch_tokens, matmul_precision, transformer_tower


def square_size(value: Any, name: str) -> int:
    """An HF size field (an int, or [h, w] with h == w) as an int."""
    if isinstance(value, list | tuple):
        if len(value) != 2 or value[0] != value[1]:
            raise ValueError(f"{name} {value} is not square; ViLT (as transformers runs it) needs one size")
        return int(value[0])
    return int(value)


@dataclasses.dataclass(frozen=True)
class ViltConfig:
    """HF's ViltConfig fields that the model uses (read from config.json)."""

    vocab_size: int = 30522
    type_vocab_size: int = 2
    modality_type_vocab_size: int = 2
    max_position_embeddings: int = 40
    hidden_size: int = 768
    num_hidden_layers: int = 12
    num_attention_heads: int = 12
    intermediate_size: int = 3072
    hidden_act: str = "gelu"
    layer_norm_eps: float = 1e-12
    image_size: int = 384
    patch_size: int = 32
    num_channels: int = 3
    qkv_bias: bool = True
    max_image_length: int = -1

    @classmethod
    def from_hf_dict(cls, d: dict[str, Any]) -> ViltConfig:
        if d.get("model_type") != "vilt":
            raise ValueError(f"config.json has model_type {d.get('model_type')!r}, expected 'vilt'")
        fields = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in d.items() if k in fields}
        for name in ("image_size", "patch_size"):
            if name in values:
                values[name] = square_size(values[name], name)
        cfg = cls(**values)
        if cfg.hidden_act != "gelu":
            raise ValueError(f"only hidden_act='gelu' (exact) is supported, got {cfg.hidden_act!r}")
        if not cfg.qkv_bias:
            raise ValueError("qkv_bias=False is not supported")
        return cfg

    @property
    def image_shape(self) -> tuple[int, int]:
        return (self.image_size, self.image_size)

    def image_tokens(self, height: int, width: int) -> int:
        """Image tokens kept for a padded canvas of this size (cls not counted)."""
        patches = (height // self.patch_size) * (width // self.patch_size)
        return min(patches, self.max_image_length) if self.max_image_length > 0 else patches


def patch_order(valid: jax.Array, key: jax.Array | None = None) -> jax.Array:
    """valid [B, N] bool -> [B, N] patch indices: valid patches first, then the rest, each in raster
    order; with a key the valid ones come in a random order (so a prefix is a random subset)."""
    n = valid.shape[1]
    rank = jnp.arange(n, dtype=jnp.float32)[None].repeat(valid.shape[0], 0)
    if key is not None:
        rank = jax.random.uniform(key, valid.shape) * n
    return jnp.argsort(jnp.where(valid, rank, rank + 2 * n), axis=1, stable=True)


class ViltModel(nn.Module):
    """last_hidden_state [B, T + 1 + L, d], pooler_output [B, d] and hidden_states (embeddings and every
    layer, before the final LayerNorm) from text and one image per row."""

    config: ViltConfig
    dtype: Any = jnp.float32
    precision: str | None = "highest"

    @nn.compact
    def __call__(
        self,
        input_ids: jax.Array,  # [B, T] int
        attention_mask: jax.Array,  # [B, T]
        token_type_ids: jax.Array,  # [B, T] int
        pixel_values: jax.Array,  # [B, C, H, W]
        pixel_mask: jax.Array,  # [B, H, W]
        patch_key: jax.Array | None = None,  # needed when config.max_image_length > 0
    ) -> dict[str, Any]:
        with matmul_precision(self.precision):
            x, mask = ViltEmbeddings(self.config, self.dtype, name="embeddings")(
                input_ids, attention_mask, token_type_ids, pixel_values, pixel_mask, patch_key
            )
            return transformer_tower(self, self.config, x, mask)


class ViltEmbeddings(nn.Module):
    """Text and image tokens with their modality embeddings, concatenated (HF: ViltEmbeddings)."""

    config: ViltConfig
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, input_ids, attention_mask, token_type_ids, pixel_values, pixel_mask, patch_key):
        """-> tokens [B, T + 1 + L, d] and the attention mask [B, T + 1 + L] bool."""
        c = self.config
        text = BertEmbeddings(c, self.dtype, name="text_embeddings")(input_ids, token_type_ids)
        image, image_mask = self.visual_embed(pixel_values, pixel_mask, patch_key)
        # The modality table (text row 0, image row 1) is not the BERT token-type table inside text_embeddings.
        modality = nn.Embed(
            c.modality_type_vocab_size, c.hidden_size, name="token_type_embeddings", param_dtype=jnp.float32
        )
        text = text + modality(jnp.zeros_like(input_ids)).astype(self.dtype)
        image = image + modality(jnp.ones(image.shape[:2], jnp.int32)).astype(self.dtype)
        x = jnp.concatenate([text, image], axis=1)
        return x, jnp.concatenate([attention_mask.astype(bool), image_mask], axis=1)

    def visual_embed(self, pixel_values, pixel_mask, patch_key):
        """Patch embeddings + per-image resized positions, cls first: -> [B, 1 + L, d], mask [B, 1 + L]."""
        c = self.config
        p, grid0 = c.patch_size, c.image_size // c.patch_size
        if c.max_image_length > 0 and patch_key is None:
            raise ValueError("config.max_image_length > 0 samples a subset of patches: pass patch_key")
        patches, spatial, cls = image_patch_tokens(self, c, (grid0, grid0), pixel_values)
        b, gh, gw, d = patches.shape
        sub = pixel_mask[:, ::p, ::p].astype(bool)  # HF: nearest-neighbour downsampling of the mask
        rows, cols = sub[:, :, 0].sum(1), sub[:, 0, :].sum(1)  # valid rows down column 0, columns along row 0
        pos = jax.vmap(lambda h, w: resize_bilinear_align_corners(spatial, h, w, (gh, gw)))(rows, cols)
        x = (patches + pos.astype(self.dtype)).reshape(b, gh * gw, d)
        valid = sub.reshape(b, gh * gw)
        key = patch_key if c.max_image_length > 0 else None
        order = patch_order(valid, key)[:, : c.image_tokens(gh * p, gw * p)]
        x = jnp.take_along_axis(x, order[..., None], axis=1)
        valid = jnp.take_along_axis(valid, order, axis=1)
        return jnp.concatenate([cls, x], axis=1), jnp.concatenate([jnp.ones((b, 1), bool), valid], axis=1)


# --- the family, as jaxnav reads, runs, builds and pretrains it -----------------------------------------


def vilt_inputs(cfg: ViltConfig, inputs: dict[str, Any], patch_key) -> dict[str, Any]:
    """ViLT's inputs: text, pixel_values, pixel_mask (default: all valid) and the patch-subset key."""
    arrays = text_inputs(inputs, cfg.max_position_embeddings)
    b = arrays["input_ids"].shape[0]
    pixels = image_inputs(inputs, b, cfg.num_channels, cfg.patch_size)
    h, w = pixels.shape[2:]
    mask = inputs.get("pixel_mask")
    mask = jnp.ones((b, h, w), jnp.int32) if mask is None else jnp.asarray(mask, jnp.int32)
    if mask.shape != (b, h, w):
        raise ValueError(f"pixel_mask must be [{b}, {h}, {w}], got shape {mask.shape}")
    return {**arrays, "pixel_values": pixels, "pixel_mask": mask, "patch_key": patch_key}


def vilt_trim(cfg: ViltConfig, arrays: dict[str, Any], out: dict[str, Any]) -> dict[str, Any]:
    """Eagerly, the image rows cut to HF's count (the batch's most valid patches, capped at
    max_image_length); under a trace the shapes stay as the canvas decides."""
    mask = arrays["pixel_mask"]
    if isinstance(mask, jax.core.Tracer):
        return out
    valid = int(np.asarray(mask)[:, :: cfg.patch_size, :: cfg.patch_size].astype(bool).sum((1, 2)).max())
    if cfg.max_image_length > 0:
        valid = min(valid, cfg.max_image_length)
    keep = arrays["input_ids"].shape[1] + 1 + valid

    def cut(x):
        return x[:, :keep]

    trimmed = {**out, "last_hidden_state": cut(out["last_hidden_state"])}
    if "hidden_states" in out:
        trimmed["hidden_states"] = tuple(cut(x) for x in out["hidden_states"])
    return trimmed


def vilt_processor(folder: str, tokenizer):
    from transformers import ViltProcessor
    from transformers.models.vilt.image_processing_pil_vilt import ViltImageProcessorPil

    return ViltProcessor(image_processor=ViltImageProcessorPil.from_pretrained(folder), tokenizer=tokenizer)


def random_config(fields: dict[str, Any], vocab_size: int, max_positions: int):
    """A transformers ViltConfig of a random preset's fields (none: HF's default ViltConfig)."""
    import transformers

    if not fields:
        return transformers.ViltConfig()
    return transformers.ViltConfig(vocab_size=vocab_size, max_position_embeddings=max_positions, **fields)


def random_processor(config: ViltConfig, tokenizer):
    """HF's processor at the config's image size (the PIL image processor: no torch needed)."""
    from transformers import ViltProcessor
    from transformers.models.vilt.image_processing_pil_vilt import ViltImageProcessorPil

    return ViltProcessor(image_processor=ViltImageProcessorPil(size={"shortest_edge": config.image_size}),
                         tokenizer=tokenizer)  # fmt: skip


def pretrain_model(config: ViltConfig):
    """ViLT with ViltForMaskedLM's and ViltForImageAndTextRetrieval's heads (jaxnav.encoders.pretrain_heads)."""
    from jaxnav.encoders.pretrain_heads import ViltPretrainModel  # the heads build on this module

    return ViltPretrainModel(config)


VILT = ModelKind(
    name="vilt",
    config_from_hf=ViltConfig.from_hf_dict,
    module=ViltModel,
    prepare=vilt_inputs,
    input_keys=(*TEXT_KEYS, "pixel_values", "pixel_mask"),
    prefixes=("vilt.",),
    ignore=(r".*position_ids", r".*token_type_ids"),
    embeddings={"pooler": lambda out: out["pooler_output"], "cls": lambda out: out["last_hidden_state"][:, 0]},
    default_embedding="pooler",
    processor=vilt_processor,
    trim=vilt_trim,
    pads_images=True,
    samples_patches=lambda cfg: cfg.max_image_length > 0,  # HF samples the patch subset at random
    random_config=random_config,
    vocab_size=lambda hf_config: hf_config.vocab_size,
    random_processor=random_processor,
    pretrain_model=pretrain_model,
)
