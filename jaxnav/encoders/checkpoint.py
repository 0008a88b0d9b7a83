"""Reading Hugging Face checkpoints into Flax parameter trees, and writing them back.

A folder written by `save_pretrained` holds config.json and model.safetensors or pytorch_model.bin,
possibly sharded with an index json. Flax modules in this package are named after HF's modules, so a
parameter path maps to a checkpoint key mechanically: `encoder.layer_3.attention.output.dense.kernel`
<- `encoder.layer.3.attention.output.dense.weight` (transposed). Every key is accounted for: missing,
unexpected and mis-shaped keys are errors that name the keys.

Tensors are read one at a time (safetensors with plain file reads, torch pickles with mmap=True),
cast and put on the device before the next is read, so loading holds the parameters once, not the whole state
dict, a cast copy and the device copy together.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import re
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

import jax
import ml_dtypes
import numpy as np
from flax import traverse_util

from jaxnav.atomic import atomic_write
from jaxnav.errors import FileError

WEIGHT_FILES = ("model.safetensors", "pytorch_model.bin")
INDEX_FILES = ("model.safetensors.index.json", "pytorch_model.bin.index.json")
log = logging.getLogger("jaxnav.encoders")


class CheckpointError(FileError):
    """A checkpoint that does not fit the model; the message lists the offending keys."""


def hub_download_patterns(repo_files: Iterable[str]) -> list[str]:
    """What to fetch of a hub repo: configs, tokenizer files, and one weight format (safetensors when the
    repo has it: repos such as dandelin/vilt-b32-mlm may hold both, and each is the whole model)."""
    weights = "*.safetensors" if any(f.endswith(".safetensors") for f in repo_files) else "*.bin"
    return ["*.json", "*.txt", "*.model", weights]


def resolve_folder(name_or_path: str) -> str:
    """A local folder as is; otherwise a hub id, downloaded through huggingface_hub when reachable."""
    if os.path.isdir(name_or_path):
        return name_or_path
    if os.path.exists(name_or_path):
        raise FileNotFoundError(f"{name_or_path} is a file; pass the folder that holds config.json")
    try:
        import huggingface_hub
    except ImportError as e:
        raise FileNotFoundError(
            f"{name_or_path!r} is not a local folder, and huggingface_hub is not installed to fetch it"
        ) from e
    try:
        patterns = hub_download_patterns(huggingface_hub.list_repo_files(name_or_path))
        return huggingface_hub.snapshot_download(name_or_path, allow_patterns=patterns)
    except Exception as e:  # the hub raises many kinds; the message is what matters to the user
        raise FileNotFoundError(f"{name_or_path!r} is not a local folder and could not be fetched: {e}") from e


def read_config(folder: str) -> dict:
    path = os.path.join(folder, "config.json")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{folder} has no config.json")
    with open(path) as f:
        try:
            return json.load(f)
        except json.JSONDecodeError as e:
            raise CheckpointError(f"{path} is not valid JSON: {e}") from e


class TensorStore(Mapping):
    """The tensors of a save_pretrained folder by key, each read from disk only when asked for."""

    def __init__(self, folder: str):
        self._where: dict[str, Any] = {}  # key -> (its file's header or mmapped torch state, reader)
        for path in _weight_files(folder):
            handle, keys, reader = _open(path)
            self._where.update({k: (handle, reader) for k in keys})

    def __getitem__(self, key: str) -> np.ndarray:
        handle, reader = self._where[key]
        return reader(handle, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._where)

    def __len__(self) -> int:
        return len(self._where)


def _weight_files(folder: str) -> list[str]:
    """The weight files of a folder: the shards of an index (safetensors first), or one whole file."""
    for index in INDEX_FILES:
        path = os.path.join(folder, index)
        if os.path.isfile(path):
            with open(path) as f:
                try:
                    shards = sorted(set(json.load(f)["weight_map"].values()))
                except (json.JSONDecodeError, KeyError) as e:
                    raise CheckpointError(f"{path} is not a weight index (a json with weight_map): {e}") from e
            return [os.path.join(folder, s) for s in shards]
    for name in WEIGHT_FILES:
        if os.path.isfile(os.path.join(folder, name)):
            return [os.path.join(folder, name)]
    raise FileNotFoundError(f"{folder} holds no weights ({', '.join(WEIGHT_FILES + INDEX_FILES)})")


def _open(path: str) -> tuple[Any, list[str], Callable[[Any, str], np.ndarray]]:
    """(handle, keys, read(handle, key)) of one weight file."""
    if path.endswith(".safetensors"):
        header = safetensors_header(path)
        return header, list(header), lambda h, k: read_safetensor(path, h[k])
    try:
        import torch
    except ImportError as e:
        raise ImportError(f"reading {path} needs torch (pip install 'jaxnav[hf]')") from e
    state = torch.load(path, map_location="cpu", weights_only=True, mmap=True)

    def read(h, k):
        v = h[k]
        return v.detach().float().numpy() if v.is_floating_point() else v.numpy()

    return state, list(state), read


SAFETENSORS_DTYPES = {
    "F64": np.float64,
    "F32": np.float32,
    "F16": np.float16,
    "BF16": ml_dtypes.bfloat16,
    "I64": np.int64,
    "I32": np.int32,
    "I16": np.int16,
    "I8": np.int8,
    "U8": np.uint8,
    "BOOL": np.bool_,
}


def safetensors_header(path: str) -> dict[str, dict[str, Any]]:
    """{key: {"dtype", "shape", "data_offsets"}} of a .safetensors file, offsets made absolute.

    Read here rather than through safetensors' numpy loader, which keeps the file's pages resident
    for as long as its handle lives (the whole model, beside the device copy)."""
    with open(path, "rb") as f:
        size = int.from_bytes(f.read(8), "little")
        try:
            header = json.loads(f.read(size))
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise CheckpointError(f"{path} is not a safetensors file (its header is not JSON): {e}") from e
    header.pop("__metadata__", None)
    for entry in header.values():
        entry["data_offsets"] = [8 + size + o for o in entry["data_offsets"]]
    return header


def read_safetensor(path: str, entry: dict[str, Any]) -> np.ndarray:
    """One tensor, read with plain file reads into a fresh array."""
    if entry["dtype"] not in SAFETENSORS_DTYPES:
        raise CheckpointError(f"{path}: dtype {entry['dtype']} is not supported")
    dtype = np.dtype(SAFETENSORS_DTYPES[entry["dtype"]])
    start, end = entry["data_offsets"]
    with open(path, "rb") as f:
        f.seek(start)
        value = np.fromfile(f, dtype, count=(end - start) // dtype.itemsize)
    if value.size * dtype.itemsize != end - start:
        raise CheckpointError(f"{path} is truncated: a tensor ends at byte {end}")
    value = value.reshape(entry["shape"])
    return value.astype(np.float32) if dtype == ml_dtypes.bfloat16 else value


def read_state_dict(folder: str) -> dict[str, np.ndarray]:
    """All tensors of a save_pretrained folder as numpy arrays (safetensors preferred, shards joined)."""
    store = TensorStore(folder)
    return {k: store[k] for k in store}


def flax_to_hf_key(path: tuple[str, ...]) -> tuple[str, bool]:
    """A Flax parameter path -> (checkpoint key, whether the array is transposed)."""
    *parents, leaf = path
    key = ".".join(re.sub(r"^layer_(\d+)$", r"layer.\1", p) for p in parents)
    if leaf == "kernel":
        return f"{key}.weight", True
    if leaf in ("scale", "embedding"):
        return f"{key}.weight", False
    return f"{key}.{leaf}" if key else leaf, False


def strip_prefix(keys: Iterable[str], prefixes: Iterable[str]) -> tuple[dict[str, str], list[str]]:
    """{model key: checkpoint key} under the first prefix that occurs (e.g. 'vilt.' of
    ViltForQuestionAnswering), and the other checkpoint keys (task heads). Without a prefix, all kept."""
    keys = list(keys)
    for prefix in prefixes:
        if any(k.startswith(prefix) for k in keys):
            kept = {k[len(prefix) :]: k for k in keys if k.startswith(prefix)}
            return kept, sorted(k for k in keys if not k.startswith(prefix))
    return {k: k for k in keys}, []


def params_from_state_dict(
    state: Mapping[str, np.ndarray], abstract_params, ignore: Iterable[str] = (), keys: Mapping[str, str] | None = None
) -> dict:
    """Fill a Flax parameter tree (of ShapeDtypeStructs) from checkpoint tensors, one tensor at a time
    onto the device, checking every key. `keys` maps model keys to the checkpoint's (default: the same);
    `ignore` lists regular expressions of model keys that may be present and unused (buffers)."""
    keys = {k: k for k in state} if keys is None else keys
    out, used, problems = {}, set(), []
    for path, spec in traverse_util.flatten_dict(abstract_params).items():
        key, transpose = flax_to_hf_key(path)
        if key not in keys:
            problems.append(f"missing weight {key!r} (for {'/'.join(path)})")
            continue
        value = state[keys[key]]
        value = value.T if transpose else value
        if value.shape != tuple(spec.shape):
            problems.append(f"{key!r} has shape {value.shape}, the model expects {tuple(spec.shape)}")
            continue
        out[path] = jax.device_put(np.asarray(value, spec.dtype)).block_until_ready()  # then the host copy can go
        used.add(key)
    patterns = [re.compile(p) for p in ignore]
    unexpected = sorted(k for k in keys if k not in used and not any(p.fullmatch(k) for p in patterns))
    problems += [f"unexpected weight {k!r}" for k in unexpected]
    release_freed_host_memory()
    if problems:
        shown = "\n  ".join(problems[:20]) + (f"\n  ... and {len(problems) - 20} more" if len(problems) > 20 else "")
        raise CheckpointError(f"checkpoint does not match the model:\n  {shown}")
    return traverse_util.unflatten_dict(out)


def release_freed_host_memory() -> None:
    """Hand the host buffers freed while loading back to the OS (glibc keeps them in its heap once a
    large free has raised its mmap threshold: ~40 MB for the default ViLT). Elsewhere a no-op."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def hf_state_dict_from_params(params) -> dict[str, np.ndarray]:
    """The inverse mapping: Flax parameters -> checkpoint keys (to save or compare)."""
    out = {}
    for path, value in traverse_util.flatten_dict(params).items():
        key, transpose = flax_to_hf_key(path)
        out[key] = np.asarray(value).T if transpose else np.asarray(value)
    return out


def write_checkpoint(folder: str, params, hf_config: dict[str, Any]) -> None:
    """model.safetensors (float32, torch's layout) and config.json, each written beside and renamed."""
    from safetensors.numpy import save_file

    os.makedirs(folder, exist_ok=True)
    state = {k: np.array(v, np.float32, order="C") for k, v in hf_state_dict_from_params(params).items()}
    path = os.path.join(folder, "model.safetensors")
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        save_file(state, tmp, metadata={"format": "pt"})
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    atomic_write(os.path.join(folder, "config.json"), lambda f: f.write(json.dumps(hf_config, indent=2).encode()))
