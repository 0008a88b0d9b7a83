"""What an encoder family is to jaxnav: `ModelKind`, and the input checks every family shares.

Each family's module (vilt.py, flava.py) ends with its own `ModelKind`; `jaxnav.encoders.families`
gathers them into `KINDS`, so a third family is one new module, one line there, and its tests.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

TEXT_KEYS = ("input_ids", "attention_mask", "token_type_ids")


@dataclasses.dataclass(frozen=True, kw_only=True)
class ModelKind:
    """How one model family is read, run, turned into single tokens, built at random and pretrained."""

    name: str  # HF's model_type: "vilt", "flava"
    config_from_hf: Callable[[dict], Any]  # config.json's dict -> the family's config
    module: Callable[..., Any]  # (config, dtype=, precision=) -> the Flax module
    prepare: Callable[..., dict[str, Any]]  # (config, inputs, key) -> the module's keyword arguments
    input_keys: tuple[str, ...]
    prefixes: tuple[str, ...]  # of task-model checkpoints, e.g. "vilt." in ViltForQuestionAnswering
    ignore: tuple[str, ...]  # regexes of checkpoint keys that may be present and unused
    embeddings: dict[str, Callable[[dict], jax.Array]]  # name -> single token [B, d] from forward's dict
    default_embedding: str
    processor: Callable[[str, Any], Any]  # (folder, tokenizer) -> HF processor
    trim: Callable[[Any, dict[str, Any], dict[str, Any]], dict[str, Any]] = lambda cfg, arrays, out: out
    pads_images: bool  # whether images may be padded with a pixel mask (ViLT) or must keep their size (FLAVA)
    samples_patches: Callable[[Any], bool] = lambda cfg: False  # whether forward draws a patch subset (a key)
    # Random-init encoders (jaxnav.encoders.random_init): a preset's fields -> a transformers config; its
    # text vocabulary's size; HF's processor at the preset's image size.
    random_config: Callable[[dict[str, Any], int, int], Any]
    vocab_size: Callable[[Any], int]
    random_processor: Callable[[Any, Any], Any]
    # In-domain pretraining (jaxnav.encoders.pretrain): config -> the encoder with its pretraining heads,
    # in transformers' layout; None while the family has none.
    pretrain_model: Callable[[Any], Any] | None = None


def text_inputs(inputs: dict[str, Any], max_positions: int) -> dict[str, jax.Array]:
    """input_ids [B, T] (required), attention_mask and token_type_ids (defaults: ones, zeros)."""
    if inputs.get("input_ids") is None:
        raise ValueError("input_ids are required")
    ids = jnp.asarray(inputs["input_ids"], jnp.int32)
    if ids.ndim != 2:
        raise ValueError(f"input_ids must be [B, T], got shape {ids.shape}")
    b, t = ids.shape
    if t > max_positions:
        raise ValueError(f"text has {t} tokens but the model has {max_positions} positions; truncate it")
    defaults = {"attention_mask": jnp.ones((b, t), jnp.int32), "token_type_ids": jnp.zeros((b, t), jnp.int32)}
    arrays = {"input_ids": ids}
    for k, default in defaults.items():
        value = inputs.get(k)
        arrays[k] = default if value is None else jnp.asarray(value, jnp.int32)
        if arrays[k].shape != (b, t):
            raise ValueError(f"{k} must be [{b}, {t}], got shape {arrays[k].shape}")
    return arrays


def image_inputs(inputs: dict[str, Any], batch: int, channels: int, patch: int) -> jax.Array:
    """pixel_values [B, C, H, W] with H and W multiples of the patch."""
    if inputs.get("pixel_values") is None:
        raise ValueError("pixel_values are required")
    pixels = jnp.asarray(inputs["pixel_values"], jnp.float32)
    if pixels.ndim != 4 or pixels.shape[0] != batch or pixels.shape[1] != channels:
        raise ValueError(f"pixel_values must be [{batch}, {channels}, H, W], got shape {pixels.shape}")
    h, w = pixels.shape[2:]
    if h % patch or w % patch:
        raise ValueError(f"image size {h}x{w} is not a multiple of the patch size {patch}")
    return pixels
