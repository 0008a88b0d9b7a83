"""`load_encoder`: a Hugging Face vision-language checkpoint as a jitted Flax encoder.

    enc = load_encoder("path/to/folder")       # or a hub id where the network allows
    out = enc.forward(input_ids=..., pixel_values=...)   # HF's outputs: out.pooler_output, out["pooler_output"]
    tokens = enc.embed(images, texts)          # [B, d]: one token per (image, prompt) pair
    enc.save_pretrained("out/")                # back to a transformers checkpoint (e.g. after fine-tuning)

The model kind comes from config.json (`model_type`). Preprocessing is HF's own processor, loaded from
the same folder (needs the `hf` extra); the model itself is pure JAX. `forward` traces under `jax.jit`:
shapes are decided by the (padded) input shapes, never by values, and `preprocess` pads text and
images to a few buckets, so a long run compiles once per bucket.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import traverse_util

from jaxnav.encoders.checkpoint import (
    TensorStore,
    params_from_state_dict,
    read_config,
    resolve_folder,
    strip_prefix,
    write_checkpoint,
)
from jaxnav.encoders.families import KINDS, init_params
from jaxnav.encoders.outputs import ModelOutput, as_model_output
from jaxnav.encoders.random_init import random_encoder_folder

TEXT_BUCKETS = (16, 32, 64, 128, 256, 512)
IMAGE_BUCKET = 128  # pixels: ViLT canvases are padded up to a multiple (a multiple of both patch sizes)
TOKENIZER_FILES = ("tokenizer.json", "vocab.txt", "tokenizer_config.json")
IMAGE_PROCESSOR_FILES = ("preprocessor_config.json", "processor_config.json")
PROCESSOR_FILES = (*TOKENIZER_FILES, *IMAGE_PROCESSOR_FILES, "special_tokens_map.json")
log = logging.getLogger("jaxnav.encoders")


@functools.lru_cache(maxsize=8)
def compiled_forward(module: Any) -> Any:
    """The jitted forward of every Encoder whose module (config, dtype, precision) equals `module`:
    an evaluation that loads the same run again, or a sweep over checkpoints of one size, compiles
    nothing new. (params [tree], arrays {name: [B, ...]}, output_hidden_states) -> outputs."""

    def apply(params, arrays, output_hidden_states):
        out = module.apply({"params": params}, **arrays)
        return out if output_hidden_states else drop_hidden_states(out)

    return jax.jit(apply, static_argnums=(2,))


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
        hf_config: dict[str, Any] | None = None,
        precision: str | None = "highest",
    ):
        spec = KINDS[kind]
        self.kind = kind
        self.config = config
        self.hf_config = hf_config
        self.module = spec.module(config, dtype=dtype, precision=precision)
        self.params = params
        self.processor = processor
        self.folder = folder
        self.precision = precision
        self.embedding = embedding or spec.default_embedding
        if self.embedding not in spec.embeddings:
            raise ValueError(f"{kind} embeddings are {sorted(spec.embeddings)}, got {self.embedding!r}")
        self._spec = spec
        self._forward = compiled_forward(self.module)  # shared with every encoder of this architecture
        self._shapes: set[tuple] = set()  # the input signatures forward has met (compiles())

    def with_params(self, params: Any, dtype: Any = None) -> Encoder:
        """This encoder with other weights (a fine-tuned run's) and, given, another compute dtype (the
        run's), the processor and settings kept."""
        dtype = self.module.dtype if dtype is None else dtype
        return Encoder(
            self.kind, self.config, params, self.processor, dtype, self.embedding, self.folder, self.hf_config,
            self.precision,
        )  # fmt: skip

    @property
    def dim(self) -> int:
        return self.config.hidden_size

    @property
    def input_keys(self) -> tuple[str, ...]:
        """The HF input names `forward` takes."""
        return self._spec.input_keys

    def compiles(self) -> int:
        """How many input shapes this encoder's jitted forward has met: each compiles once a process for
        every encoder of the same architecture (`compiled_forward`)."""
        return len(self._shapes)

    def forward(
        self, patch_key: jax.Array | None = None, params: Any = None, output_hidden_states: bool = False, **inputs: Any
    ) -> ModelOutput:
        """HF-layout inputs (numpy or jax, `None` meaning HF's default) -> HF's outputs, attribute- and
        key-accessible. `params` overrides the loaded parameters (e.g. to take gradients); `patch_key` is
        ViLT's patch-subset key. Traceable: under jax.jit ViLT's image rows are the padded canvas's (masked
        beyond the valid patches); called eagerly they are trimmed to HF's count."""
        unknown = set(inputs) - set(self._spec.input_keys)
        if unknown:
            raise TypeError(f"unexpected inputs {sorted(unknown)}; {self.kind} takes {list(self._spec.input_keys)}")
        arrays = self._spec.prepare(self.config, inputs, patch_key)
        signature = ((k, None if v is None else (v.shape, str(v.dtype))) for k, v in sorted(arrays.items()))
        self._shapes.add((output_hidden_states, *signature))
        out = self._forward(self.params if params is None else params, arrays, output_hidden_states)
        return as_model_output(self._spec.trim(self.config, arrays, out))

    def preprocess(
        self,
        images: Sequence[Any],
        texts: Sequence[str],
        text_buckets: Sequence[int] = TEXT_BUCKETS,
        image_bucket: int = IMAGE_BUCKET,
    ) -> dict[str, np.ndarray]:
        """PIL images + strings -> model inputs, through HF's processor. Text is padded to the smallest
        of `text_buckets` that holds the longest (capped at, and truncated to, the model's positions);
        ViLT images are padded (pixel_mask 0) to multiples of `image_bucket` pixels, so a jitted forward
        compiles once per bucket rather than once per prompt length or image size."""
        if self.processor is None:
            raise RuntimeError(f"no processor was loaded (the folder {self.folder} has no tokenizer/processor files)")
        if len(images) != len(texts):
            raise ValueError(f"got {len(images)} images but {len(texts)} texts")
        positions = self.config.max_position_embeddings
        out = self.processor(
            images=list(images),
            text=list(texts),
            return_tensors="np",
            padding="longest",
            truncation=True,
            max_length=positions,
        )
        arrays = {key: np.asarray(v) for key, v in out.items() if key in self._spec.input_keys}
        longest = arrays["input_ids"].shape[1]
        arrays = pad_text(arrays, text_bucket(longest, positions, text_buckets), self.processor)
        if self._spec.pads_images and image_bucket:
            arrays = pad_images(arrays, image_bucket)
        return arrays

    def embed(self, images: Sequence[Any], texts: Sequence[str], patch_key: jax.Array | None = None) -> jax.Array:
        """One token [B, d] per (image, text) pair: the pooler output by default (the seed's choice).

        Without a patch key the rows are padded (the last one repeated) to `batch_bucket(B)`, so a robot
        whose waypoint count changes compiles once per bucket rather than once per count; rows do not
        see each other, so the padding changes no real row's token. A patch key draws per row, so its
        batch is left as given."""
        arrays = self.preprocess(images, texts)
        rows = len(texts)
        if patch_key is None and rows:
            arrays = {k: pad_rows(v, batch_bucket(rows)) for k, v in arrays.items()}
        return self.embed_inputs(arrays, patch_key)[:rows]

    def embed_inputs(self, arrays: dict[str, Any], patch_key: jax.Array | None = None) -> jax.Array:
        """One token [B, d] per row of model inputs (`preprocess`'s arrays), as `embed` gives them."""
        return self._spec.embeddings[self.embedding](self.forward(patch_key=patch_key, **arrays))

    def save_pretrained(self, folder: str) -> str:
        """Write the (possibly fine-tuned) parameters as a transformers checkpoint: model.safetensors,
        config.json and the processor's files, each file written beside and renamed into place.
        `transformers.{Vilt,Flava}Model.from_pretrained(folder)` loads it."""
        if self.hf_config is None:
            raise ValueError("this Encoder was built without its HF config (load it with load_encoder)")
        write_checkpoint(folder, self.params, self.hf_config)
        if self.processor is not None:
            self.processor.save_pretrained(folder)
        return folder

    def fingerprint(self) -> str:
        """sha256 of what decides the tokens: kind, config, embedding choice, dtype, matmul precision, the
        processor's files (tokenizer vocabulary, image settings) and every weight."""
        dtype = jnp.dtype(self.module.dtype).name
        h = hashlib.sha256(repr((self.kind, self.config, self.embedding, dtype, self.precision)).encode())
        for name in PROCESSOR_FILES:
            path = os.path.join(self.folder or "", name)
            if self.folder and os.path.isfile(path):
                with open(path, "rb") as f:
                    h.update(name.encode() + f.read())
        for path, value in sorted(traverse_util.flatten_dict(self.params).items()):
            h.update("/".join(path).encode())
            h.update(np.ascontiguousarray(np.asarray(value)).tobytes())
        return h.hexdigest()


def batch_bucket(rows: int) -> int:
    """The batch a forward of `rows` rows runs at: the next power of two up to 64, then a multiple of 64."""
    return 1 << max(rows - 1, 0).bit_length() if rows <= 64 else -(-rows // 64) * 64


def pad_rows(array: np.ndarray, rows: int) -> np.ndarray:
    """[B, ...] -> [rows, ...], the last row repeated (a real input, so no padding row is degenerate)."""
    extra = rows - array.shape[0]
    return np.concatenate([array, np.repeat(array[-1:], extra, axis=0)]) if extra > 0 else array


def drop_hidden_states(out: dict[str, Any]) -> dict[str, Any]:
    """The outputs without any `hidden_states` (HF returns them only when asked)."""
    return {k: drop_hidden_states(v) if isinstance(v, dict) else v for k, v in out.items() if k != "hidden_states"}


def text_bucket(longest: int, positions: int, buckets: Sequence[int] = TEXT_BUCKETS) -> int:
    """The smallest of `buckets` that holds `longest` text pieces, capped at the model's positions."""
    return min([b for b in buckets if b >= longest] + [positions])


def pad_text(arrays: dict[str, np.ndarray], length: int, processor: Any) -> dict[str, np.ndarray]:
    """input_ids / attention_mask / token_type_ids [B, T] padded on the right to [B, length], as the
    tokenizer pads (its pad id; mask and token types 0)."""
    pad_id = processor.tokenizer.pad_token_id
    extra = length - arrays["input_ids"].shape[1]
    values = {"input_ids": pad_id, "attention_mask": 0, "token_type_ids": 0}
    return {
        k: np.pad(v, ((0, 0), (0, extra)), constant_values=values[k]) if k in values and extra else v
        for k, v in arrays.items()
    }


def pad_images(arrays: dict[str, np.ndarray], bucket: int) -> dict[str, np.ndarray]:
    """pixel_values [B, C, H, W] and pixel_mask [B, H, W] zero-padded bottom/right to multiples of bucket."""
    h, w = arrays["pixel_values"].shape[2:]
    pad_h, pad_w = -h % bucket, -w % bucket
    if not (pad_h or pad_w):
        return arrays
    mask = arrays.get("pixel_mask")
    if mask is None:
        mask = np.ones((arrays["pixel_values"].shape[0], h, w), np.int64)
    return {
        **arrays,
        "pixel_values": np.pad(arrays["pixel_values"], ((0, 0), (0, 0), (0, pad_h), (0, pad_w))),
        "pixel_mask": np.pad(mask, ((0, 0), (0, pad_h), (0, pad_w))),
    }


def load_processor(folder: str, kind: str, require: bool = False):
    """HF's processor from the folder (PIL image processor, numpy tensors); None (with a warning where
    only part of it is there) when the folder lacks its files, or an error with `require`."""

    expected = {"tokenizer": TOKENIZER_FILES, "image processor": IMAGE_PROCESSOR_FILES}
    missing = {
        what: names
        for what, names in expected.items()
        if not any(os.path.isfile(os.path.join(folder, f)) for f in names)
    }
    if missing:
        detail = "; ".join(f"no {what} ({' / '.join(names)})" for what, names in missing.items())
        if require:
            raise FileNotFoundError(f"{folder} has no tokenizer/processor files: {detail}")
        if len(missing) < len(expected):
            log.warning("%s: %s, so no processor is loaded; pass model inputs to forward()", folder, detail)
        return None
    from transformers import AutoTokenizer

    return KINDS[kind].processor(folder, AutoTokenizer.from_pretrained(folder))


def pretraining_heads(spec: Any, config: Any) -> tuple[str, ...]:
    """The checkpoint prefixes of the heads `jaxnav encoder pretrain` saves beside a family's encoder."""
    return spec.pretrain_model(config).heads if spec.pretrain_model else ()


def _report_ignored(folder: str, kind: str, ignored: list[str], heads: tuple[str, ...]) -> None:
    """Keys of our own pretraining heads are expected in a pretrained folder (info); any other key not
    part of the encoder may be a mistake, e.g. the wrong folder (a warning naming each key)."""
    known = [k for k in ignored if k.split(".")[0] in heads]
    other = [k for k in ignored if k.split(".")[0] not in heads]
    if known:
        log.info("%s: the pretraining heads' %d keys (%s) are not part of %s and were ignored",
                 folder, len(known), ", ".join(sorted({k.split(".")[0] for k in known})), kind)  # fmt: skip
    if other:
        log.warning("%s: %d checkpoint keys are not part of %s and were ignored: %s", folder, len(other), kind, other)


def load_encoder(
    name_or_path: str,
    embedding: str | None = None,
    dtype=jnp.float32,
    require_processor: bool = False,
    precision: str | None = "highest",
) -> Encoder:
    """A save_pretrained folder, a hub id, or 'random:<preset>[:<seed>]' (see `random_init`) -> Encoder.
    The checkpoint may be the bare model or a task model (e.g. ViltForQuestionAnswering); the task heads'
    keys are ignored and listed in a warning (the heads `jaxnav encoder pretrain` saves: in an info line).
    `precision` is the matmul precision the model traces under ("highest": fp32 matmuls stay fp32 on
    accelerators, as in torch; None: JAX's default, TF32 on recent GPUs)."""
    if name_or_path.startswith("random:"):

        name_or_path = random_encoder_folder(name_or_path)
    folder = resolve_folder(name_or_path)
    hf_config = read_config(folder)
    kind = hf_config.get("model_type")
    if kind not in KINDS:
        raise ValueError(f"{folder}/config.json has model_type {kind!r}; supported: {sorted(KINDS)}")
    spec = KINDS[kind]
    config = spec.config_from_hf(hf_config)
    store = TensorStore(folder)
    keys, ignored = strip_prefix(store, spec.prefixes)
    _report_ignored(folder, kind, ignored, pretraining_heads(spec, config))
    abstract = jax.eval_shape(lambda: init_params(kind, config))
    params = params_from_state_dict(store, abstract, spec.ignore, keys)
    processor = load_processor(folder, kind, require_processor)
    return Encoder(kind, config, params, processor, dtype, embedding, folder, hf_config, precision)
