"""`load_encoder`: a Hugging Face vision-language checkpoint as a jitted Flax encoder.

    enc = load_encoder("path/to/folder")       # or a hub id where the network allows
    out = enc.forward(input_ids=..., attention_mask=..., token_type_ids=..., pixel_values=..., pixel_mask=...)
    tokens = enc.embed(images, texts)          # [B, d]: one token per (image, prompt) pair

The model kind comes from config.json (`model_type`). Preprocessing is HF's own processor, loaded from
the same folder (needs the `hf` extra); the model itself is pure JAX.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import traverse_util

from jaxnav.encoders.checkpoint import (
    params_from_state_dict,
    read_config,
    read_state_dict,
    resolve_folder,
    strip_prefix,
)
from jaxnav.encoders.flava import FlavaConfig, FlavaModel
from jaxnav.encoders.vilt import ViltConfig, ViltModel

TEXT_KEYS = ("input_ids", "attention_mask", "token_type_ids")
TEXT_BUCKETS = (16, 32, 64, 128, 256, 512)
PROCESSOR_FILES = (
    "tokenizer.json",
    "vocab.txt",
    "tokenizer_config.json",
    "preprocessor_config.json",
    "processor_config.json",
    "special_tokens_map.json",
)


@dataclasses.dataclass(frozen=True)
class ModelKind:
    """How one model family is read, run and turned into single tokens."""

    config_from_hf: Callable[[dict], Any]
    module: Callable[..., Any]
    prepare: Callable[..., tuple[dict[str, jax.Array], dict[str, Any]]]  # (config, inputs, key) -> (arrays, static)
    input_keys: tuple[str, ...]
    prefixes: tuple[str, ...]  # of task-model checkpoints, e.g. "vilt." in ViltForQuestionAnswering
    ignore: tuple[str, ...]  # regexes of checkpoint keys that may be present and unused
    embeddings: dict[str, Callable[[dict], jax.Array]]  # name -> single token [B, d] from forward's dict
    default_embedding: str
    processor: Callable[[str, Any], Any]  # (folder, tokenizer) -> HF processor


class Encoder:
    """A loaded encoder: `module`, `params`, `processor`, `config`, and jitted `forward` / `embed`."""

    def __init__(
        self,
        kind: str,
        config: Any,
        params: Any,
        processor: Any = None,
        dtype=jnp.float32,
        embedding: str | None = None,
        folder: str | None = None,
    ):
        spec = KINDS[kind]
        self.kind = kind
        self.config = config
        self.module = spec.module(config, dtype=dtype)
        self.params = params
        self.processor = processor
        self.folder = folder
        self.embedding = embedding or spec.default_embedding
        if self.embedding not in spec.embeddings:
            raise ValueError(f"{kind} embeddings are {sorted(spec.embeddings)}, got {self.embedding!r}")
        self._spec = spec

    @property
    def dim(self) -> int:
        return self.config.hidden_size

    @functools.cached_property
    def _apply(self):
        def apply(params, arrays, static):
            return self.module.apply({"params": params}, **arrays, **dict(static))

        return jax.jit(apply, static_argnums=(2,))

    def forward(self, patch_key: jax.Array | None = None, params: Any = None, **inputs: Any) -> dict[str, jax.Array]:
        """HF-layout inputs (numpy or jax) -> HF's outputs as a dict of jax arrays. `params` overrides the
        loaded parameters (e.g. to take gradients); `patch_key` is ViLT's patch-subset key."""
        unknown = set(inputs) - set(self._spec.input_keys)
        if unknown:
            raise TypeError(f"unexpected inputs {sorted(unknown)}; {self.kind} takes {list(self._spec.input_keys)}")
        arrays, static = self._spec.prepare(self.config, inputs, patch_key)
        return self._apply(self.params if params is None else params, arrays, tuple(sorted(static.items())))

    def preprocess(
        self, images: Sequence[Any], texts: Sequence[str], text_buckets: Sequence[int] = TEXT_BUCKETS
    ) -> dict[str, np.ndarray]:
        """PIL images + strings -> model inputs, through HF's processor. Text is padded to the smallest
        of `text_buckets` that holds the longest (capped at, and truncated to, the model's positions),
        so a jitted forward compiles once per bucket rather than once per prompt length."""
        if self.processor is None:
            raise RuntimeError(f"no processor was loaded (the folder {self.folder} has no tokenizer/processor files)")
        if len(images) != len(texts):
            raise ValueError(f"got {len(images)} images but {len(texts)} texts")
        positions = self.config.max_position_embeddings
        longest = max(len(ids) for ids in self.processor.tokenizer(list(texts))["input_ids"])
        length = min([b for b in text_buckets if b >= longest] + [positions])
        out = self.processor(
            images=list(images),
            text=list(texts),
            return_tensors="np",
            padding="max_length",
            truncation=True,
            max_length=min(length, positions),
        )
        return {key: np.asarray(v) for key, v in out.items() if key in self._spec.input_keys}

    def embed(self, images: Sequence[Any], texts: Sequence[str], patch_key: jax.Array | None = None) -> jax.Array:
        """One token [B, d] per (image, text) pair: the pooler output by default (the seed's choice)."""
        return self._spec.embeddings[self.embedding](
            self.forward(patch_key=patch_key, **self.preprocess(images, texts))
        )

    def fingerprint(self) -> str:
        """sha256 of what decides the tokens: kind, config, embedding choice, dtype, the processor's
        files (tokenizer vocabulary, image settings) and every weight."""
        h = hashlib.sha256(repr((self.kind, self.config, self.embedding, jnp.dtype(self.module.dtype).name)).encode())
        for name in PROCESSOR_FILES:
            path = os.path.join(self.folder or "", name)
            if self.folder and os.path.isfile(path):
                with open(path, "rb") as f:
                    h.update(name.encode() + f.read())
        for path, value in sorted(traverse_util.flatten_dict(self.params).items()):
            h.update("/".join(path).encode())
            h.update(np.ascontiguousarray(np.asarray(value)).tobytes())
        return h.hexdigest()


def text_inputs(inputs: dict[str, Any], max_positions: int) -> tuple[dict[str, jax.Array], int]:
    """input_ids [B, T] (required), attention_mask and token_type_ids (defaults: ones, zeros)."""
    if "input_ids" not in inputs:
        raise ValueError("input_ids are required")
    ids = np.asarray(inputs["input_ids"])
    if ids.ndim != 2:
        raise ValueError(f"input_ids must be [B, T], got shape {ids.shape}")
    b, t = ids.shape
    if t > max_positions:
        raise ValueError(f"text has {t} tokens but the model has {max_positions} positions; truncate it")
    arrays = {
        "input_ids": jnp.asarray(ids, jnp.int32),
        "attention_mask": jnp.asarray(inputs.get("attention_mask", np.ones((b, t))), jnp.int32),
        "token_type_ids": jnp.asarray(inputs.get("token_type_ids", np.zeros((b, t))), jnp.int32),
    }
    for k in ("attention_mask", "token_type_ids"):
        if arrays[k].shape != (b, t):
            raise ValueError(f"{k} must be [{b}, {t}], got shape {arrays[k].shape}")
    return arrays, b


def image_inputs(inputs: dict[str, Any], batch: int, channels: int, patch: int) -> jax.Array:
    """pixel_values [B, C, H, W] with H and W multiples of the patch."""
    if "pixel_values" not in inputs:
        raise ValueError("pixel_values are required")
    pixels = jnp.asarray(inputs["pixel_values"], jnp.float32)
    if pixels.ndim != 4 or pixels.shape[0] != batch or pixels.shape[1] != channels:
        raise ValueError(f"pixel_values must be [{batch}, {channels}, H, W], got shape {pixels.shape}")
    h, w = pixels.shape[2:]
    if h % patch or w % patch:
        raise ValueError(f"image size {h}x{w} is not a multiple of the patch size {patch}")
    return pixels


def vilt_inputs(cfg: ViltConfig, inputs: dict[str, Any], patch_key) -> tuple[dict[str, jax.Array], dict[str, Any]]:
    """ViLT's inputs, and the number of image tokens to keep (HF: the batch's most valid patches)."""
    arrays, b = text_inputs(inputs, cfg.max_position_embeddings)
    pixels = image_inputs(inputs, b, cfg.num_channels, cfg.patch_size)
    h, w = pixels.shape[2:]
    mask = np.asarray(inputs.get("pixel_mask", np.ones((b, h, w), np.int64)))
    if mask.shape != (b, h, w):
        raise ValueError(f"pixel_mask must be [{b}, {h}, {w}], got shape {mask.shape}")
    image_length = int(mask[:, :: cfg.patch_size, :: cfg.patch_size].astype(bool).sum((1, 2)).max())
    if cfg.max_image_length > 0:
        if patch_key is None:
            raise ValueError("config.max_image_length > 0 samples a subset of patches: pass patch_key")
        image_length = min(image_length, cfg.max_image_length)
    arrays.update(pixel_values=pixels, pixel_mask=jnp.asarray(mask, jnp.int32), patch_key=patch_key)
    return arrays, {"image_length": image_length}


def flava_inputs(cfg: FlavaConfig, inputs: dict[str, Any], patch_key) -> tuple[dict[str, jax.Array], dict[str, Any]]:
    """FLAVA's inputs: text and a [B, C, H, W] image (224 as HF; other multiples of the patch interpolate)."""
    arrays, b = text_inputs(inputs, cfg.max_position_embeddings)
    arrays["pixel_values"] = image_inputs(inputs, b, cfg.image.num_channels, cfg.image.patch_size)
    return arrays, {}


def vilt_processor(folder: str, tokenizer):
    from transformers import ViltProcessor
    from transformers.models.vilt.image_processing_pil_vilt import ViltImageProcessorPil

    return ViltProcessor(image_processor=ViltImageProcessorPil.from_pretrained(folder), tokenizer=tokenizer)


def flava_processor(folder: str, tokenizer):
    from transformers import FlavaProcessor
    from transformers.models.flava.image_processing_pil_flava import FlavaImageProcessorPil

    return FlavaProcessor(image_processor=FlavaImageProcessorPil.from_pretrained(folder), tokenizer=tokenizer)


KINDS: dict[str, ModelKind] = {
    "vilt": ModelKind(
        ViltConfig.from_hf_dict,
        ViltModel,
        vilt_inputs,
        (*TEXT_KEYS, "pixel_values", "pixel_mask"),
        ("vilt.",),
        (r".*position_ids", r".*token_type_ids"),
        {"pooler": lambda out: out["pooler_output"], "cls": lambda out: out["last_hidden_state"][:, 0]},
        "pooler",
        vilt_processor,
    ),
    "flava": ModelKind(
        FlavaConfig.from_hf_dict,
        FlavaModel,
        flava_inputs,
        (*TEXT_KEYS, "pixel_values"),
        ("flava.",),
        (r".*position_ids", r".*token_type_ids"),
        {
            "multimodal_cls": lambda out: out["multimodal_embeddings"][:, 0],
            "multimodal_pooler": lambda out: out["multimodal_pooler_output"],
        },
        "multimodal_cls",
        flava_processor,
    ),
}


def load_processor(folder: str, kind: str):
    """HF's processor from the folder (PIL image processor, numpy tensors), or None without its files."""
    if not any(
        os.path.isfile(os.path.join(folder, f)) for f in ("tokenizer.json", "vocab.txt", "tokenizer_config.json")
    ):
        return None
    from transformers import AutoTokenizer

    return KINDS[kind].processor(folder, AutoTokenizer.from_pretrained(folder))


def load_encoder(
    name_or_path: str, embedding: str | None = None, dtype=jnp.float32, require_processor: bool = False
) -> Encoder:
    """A save_pretrained folder, a hub id, or 'random:<preset>[:<seed>]' (see `random_init`) -> Encoder.
    The checkpoint may be the bare model or a task model (e.g. ViltForQuestionAnswering); task heads are
    ignored."""
    if name_or_path.startswith("random:"):
        from jaxnav.encoders.random_init import random_encoder_folder

        name_or_path = random_encoder_folder(name_or_path)
    folder = resolve_folder(name_or_path)
    hf_config = read_config(folder)
    kind = hf_config.get("model_type")
    if kind not in KINDS:
        raise ValueError(f"{folder}/config.json has model_type {kind!r}; supported: {sorted(KINDS)}")
    spec = KINDS[kind]
    config = spec.config_from_hf(hf_config)
    state, _ignored_heads = strip_prefix(read_state_dict(folder), spec.prefixes)
    abstract = jax.eval_shape(lambda: init_params(kind, config))
    params = jax.tree.map(jnp.asarray, params_from_state_dict(state, abstract, spec.ignore))
    processor = load_processor(folder, kind)
    if processor is None and require_processor:
        raise FileNotFoundError(f"{folder} has no tokenizer/processor files (tokenizer.json, processor_config.json)")
    return Encoder(kind, config, params, processor, dtype, embedding, folder)


def init_params(kind: str, config: Any, key: jax.Array | None = None):
    """Randomly initialised parameters of a model kind (shapes only under eval_shape)."""
    spec = KINDS[kind]
    size = config.image_size
    dummy = {
        "input_ids": np.zeros((1, 2), np.int32),
        "pixel_values": np.zeros((1, config.num_channels, size, size), np.float32),
    }
    arrays, static = spec.prepare(config, dummy, jax.random.key(0))
    return spec.module(config).init(jax.random.key(0) if key is None else key, **arrays, **static)["params"]
