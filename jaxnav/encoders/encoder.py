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
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.encoders.checkpoint import (
    params_from_state_dict,
    read_config,
    read_state_dict,
    resolve_folder,
    strip_prefix,
)
from jaxnav.encoders.vilt import ViltConfig, ViltModel


@dataclasses.dataclass(frozen=True)
class ModelKind:
    """How one model family is read, run and turned into single tokens."""

    config_from_hf: Callable[[dict], Any]
    module: Callable[..., Any]
    prefixes: tuple[str, ...]  # of task-model checkpoints, e.g. "vilt." in ViltForQuestionAnswering
    ignore: tuple[str, ...]  # regexes of checkpoint keys that may be present and unused
    embeddings: dict[str, Callable[[dict], jax.Array]]  # name -> single token [B, d] from forward's dict
    default_embedding: str


KINDS: dict[str, ModelKind] = {
    "vilt": ModelKind(
        ViltConfig.from_hf_dict,
        ViltModel,
        ("vilt.",),
        (r".*position_ids", r".*token_type_ids"),
        {"pooler": lambda out: out["pooler_output"], "cls": lambda out: out["last_hidden_state"][:, 0]},
        "pooler",
    ),
}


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
        return jax.jit(
            lambda p, kw, image_length, key: self.module.apply(
                {"params": p}, **kw, image_length=image_length, patch_key=key
            ),
            static_argnums=(2,),
        )

    def forward(self, patch_key: jax.Array | None = None, params: Any = None, **inputs: Any) -> dict[str, jax.Array]:
        """HF-layout inputs (numpy or jax) -> HF's outputs as a dict of jax arrays."""
        kw, image_length = vilt_inputs(self.config, inputs, patch_key)
        return self._apply(self.params if params is None else params, kw, image_length, patch_key)

    def preprocess(self, images: Sequence[Any], texts: Sequence[str]) -> dict[str, np.ndarray]:
        """PIL images + strings -> model inputs, through HF's processor (text truncated to the positions)."""
        if self.processor is None:
            raise RuntimeError(f"no processor was loaded (the folder {self.folder} has no tokenizer/processor files)")
        if len(images) != len(texts):
            raise ValueError(f"got {len(images)} images but {len(texts)} texts")
        return dict(
            self.processor(
                images=list(images),
                text=list(texts),
                return_tensors="np",
                padding=True,
                truncation=True,
                max_length=self.config.max_position_embeddings,
            )
        )

    def embed(self, images: Sequence[Any], texts: Sequence[str], patch_key: jax.Array | None = None) -> jax.Array:
        """One token [B, d] per (image, text) pair: the pooler output by default (the seed's choice)."""
        return self._spec.embeddings[self.embedding](
            self.forward(patch_key=patch_key, **self.preprocess(images, texts))
        )


def vilt_inputs(cfg: ViltConfig, inputs: dict[str, Any], patch_key) -> tuple[dict[str, jax.Array], int]:
    """Check and complete ViLT's inputs; returns them and the number of image tokens to keep."""
    unknown = set(inputs) - {"input_ids", "attention_mask", "token_type_ids", "pixel_values", "pixel_mask"}
    if unknown:
        raise TypeError(f"unexpected inputs {sorted(unknown)}")
    if "input_ids" not in inputs or "pixel_values" not in inputs:
        raise ValueError("ViLT needs input_ids and pixel_values")
    ids = np.asarray(inputs["input_ids"])
    pixels = jnp.asarray(inputs["pixel_values"], jnp.float32)
    if ids.ndim != 2:
        raise ValueError(f"input_ids must be [B, T], got shape {ids.shape}")
    b, t = ids.shape
    if t > cfg.max_position_embeddings:
        raise ValueError(f"text has {t} tokens but the model has {cfg.max_position_embeddings} positions; truncate it")
    if pixels.ndim != 4 or pixels.shape[0] != b or pixels.shape[1] != cfg.num_channels:
        raise ValueError(f"pixel_values must be [{b}, {cfg.num_channels}, H, W], got shape {pixels.shape}")
    h, w = pixels.shape[2:]
    if h % cfg.patch_size or w % cfg.patch_size:
        raise ValueError(f"image size {h}x{w} is not a multiple of the patch size {cfg.patch_size}")
    mask = np.asarray(inputs.get("pixel_mask", np.ones((b, h, w), np.int64)))
    if mask.shape != (b, h, w):
        raise ValueError(f"pixel_mask must be [{b}, {h}, {w}], got shape {mask.shape}")
    valid = mask[:, :: cfg.patch_size, :: cfg.patch_size].astype(bool).sum((1, 2))
    image_length = int(valid.max())
    if cfg.max_image_length > 0:
        if patch_key is None:
            raise ValueError("config.max_image_length > 0 samples a subset of patches: pass patch_key")
        image_length = min(image_length, cfg.max_image_length)
    kw = {
        "input_ids": jnp.asarray(ids, jnp.int32),
        "attention_mask": jnp.asarray(inputs.get("attention_mask", np.ones((b, t))), jnp.int32),
        "token_type_ids": jnp.asarray(inputs.get("token_type_ids", np.zeros((b, t))), jnp.int32),
        "pixel_values": pixels,
        "pixel_mask": jnp.asarray(mask, jnp.int32),
    }
    return kw, image_length


def load_processor(folder: str, kind: str):
    """HF's processor from the folder (PIL image processor, numpy tensors), or None without its files."""
    import os

    if not any(
        os.path.isfile(os.path.join(folder, f)) for f in ("tokenizer.json", "vocab.txt", "tokenizer_config.json")
    ):
        return None
    if kind == "vilt":
        from transformers import AutoTokenizer, ViltProcessor
        from transformers.models.vilt.image_processing_pil_vilt import ViltImageProcessorPil

        return ViltProcessor(
            image_processor=ViltImageProcessorPil.from_pretrained(folder),
            tokenizer=AutoTokenizer.from_pretrained(folder),
        )
    raise ValueError(f"no processor for {kind!r}")


def load_encoder(
    name_or_path: str, embedding: str | None = None, dtype=jnp.float32, require_processor: bool = False
) -> Encoder:
    """A save_pretrained folder (or hub id) -> Encoder. The checkpoint may be the bare model or a task
    model (e.g. ViltForQuestionAnswering); task heads are ignored."""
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
    module = KINDS[kind].module(config)
    size = config.image_size
    dummy = {
        "input_ids": jnp.zeros((1, 2), jnp.int32),
        "attention_mask": jnp.ones((1, 2), jnp.int32),
        "token_type_ids": jnp.zeros((1, 2), jnp.int32),
        "pixel_values": jnp.zeros((1, config.num_channels, size, size)),
        "pixel_mask": jnp.ones((1, size, size), jnp.int32),
    }
    return module.init(jax.random.key(0) if key is None else key, **dummy)["params"]
