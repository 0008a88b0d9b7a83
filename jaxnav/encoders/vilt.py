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

from jaxnav.encoders.interpolate import resize_bilinear_align_corners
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
