"""Reading Hugging Face checkpoints into Flax parameter trees.

A folder written by `save_pretrained` holds config.json and model.safetensors or pytorch_model.bin,
possibly sharded with an index json. Flax modules in this package are named after HF's modules, so a
parameter path maps to a checkpoint key mechanically: `encoder.layer_3.attention.output.dense.kernel`
<- `encoder.layer.3.attention.output.dense.weight` (transposed). Every key is accounted for: missing,
unexpected and mis-shaped keys are errors that name the keys.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable

import numpy as np
from flax import traverse_util

WEIGHT_FILES = ("model.safetensors", "pytorch_model.bin")
INDEX_FILES = ("model.safetensors.index.json", "pytorch_model.bin.index.json")


class CheckpointError(ValueError):
    """A checkpoint that does not fit the model; the message lists the offending keys."""


def resolve_folder(name_or_path: str) -> str:
    """A local folder as is; otherwise a hub id, downloaded through huggingface_hub when reachable."""
    if os.path.isdir(name_or_path):
        return name_or_path
    if os.path.exists(name_or_path):
        raise FileNotFoundError(f"{name_or_path} is a file; pass the folder that holds config.json")
    try:
        from huggingface_hub import snapshot_download
    except ImportError as e:
        raise FileNotFoundError(
            f"{name_or_path!r} is not a local folder, and huggingface_hub is not installed to fetch it"
        ) from e
    try:
        return snapshot_download(name_or_path, allow_patterns=["*.json", "*.txt", "*.safetensors", "*.bin", "*.model"])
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


def _load_file(path: str) -> dict[str, np.ndarray]:
    if path.endswith(".safetensors"):
        from safetensors.numpy import load_file

        return load_file(path)
    try:
        import torch
    except ImportError as e:
        raise ImportError(f"reading {path} needs torch (pip install 'jaxnav[hf]')") from e
    state = torch.load(path, map_location="cpu", weights_only=True)
    return {k: v.detach().float().numpy() if v.is_floating_point() else v.numpy() for k, v in state.items()}


def read_state_dict(folder: str) -> dict[str, np.ndarray]:
    """All tensors of a save_pretrained folder as numpy arrays (safetensors preferred, shards joined)."""
    for index in INDEX_FILES:
        path = os.path.join(folder, index)
        if os.path.isfile(path):
            with open(path) as f:
                shards = sorted(set(json.load(f)["weight_map"].values()))
            state: dict[str, np.ndarray] = {}
            for shard in shards:
                state.update(_load_file(os.path.join(folder, shard)))
            return state
    for name in WEIGHT_FILES:
        path = os.path.join(folder, name)
        if os.path.isfile(path):
            return _load_file(path)
    raise FileNotFoundError(f"{folder} holds no weights ({', '.join(WEIGHT_FILES + INDEX_FILES)})")


def flax_to_hf_key(path: tuple[str, ...]) -> tuple[str, bool]:
    """A Flax parameter path -> (checkpoint key, whether the array is transposed)."""
    *parents, leaf = path
    key = ".".join(re.sub(r"^layer_(\d+)$", r"layer.\1", p) for p in parents)
    if leaf == "kernel":
        return f"{key}.weight", True
    if leaf in ("scale", "embedding"):
        return f"{key}.weight", False
    return f"{key}.{leaf}" if key else leaf, False


def strip_prefix(state: dict[str, np.ndarray], prefixes: Iterable[str]) -> tuple[dict[str, np.ndarray], list[str]]:
    """Keys under the first prefix that occurs (e.g. 'vilt.' of ViltForQuestionAnswering) with it removed;
    the other keys (task heads) are returned as ignored. Without such a prefix everything is kept."""
    for prefix in prefixes:
        if any(k.startswith(prefix) for k in state):
            kept = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
            return kept, sorted(k for k in state if not k.startswith(prefix))
    return dict(state), []


def params_from_state_dict(state: dict[str, np.ndarray], abstract_params, ignore: Iterable[str] = ()) -> dict:
    """Fill a Flax parameter tree (of ShapeDtypeStructs) from checkpoint tensors, checking every key.

    `ignore` lists regular expressions of checkpoint keys that may be present and unused (buffers, heads).
    """
    flat = traverse_util.flatten_dict(abstract_params)
    out, used, problems = {}, set(), []
    for path, spec in flat.items():
        key, transpose = flax_to_hf_key(path)
        if key not in state:
            problems.append(f"missing weight {key!r} (for {'/'.join(path)})")
            continue
        value = np.asarray(state[key])
        value = value.T if transpose else value
        if value.shape != tuple(spec.shape):
            problems.append(f"{key!r} has shape {value.shape}, the model expects {tuple(spec.shape)}")
            continue
        out[path] = value.astype(spec.dtype)
        used.add(key)
    patterns = [re.compile(p) for p in ignore]
    unexpected = sorted(k for k in state if k not in used and not any(p.fullmatch(k) for p in patterns))
    problems += [f"unexpected weight {k!r}" for k in unexpected]
    if problems:
        shown = "\n  ".join(problems[:20]) + (f"\n  ... and {len(problems) - 20} more" if len(problems) > 20 else "")
        raise CheckpointError(f"checkpoint does not match the model:\n  {shown}")
    return traverse_util.unflatten_dict(out)


def hf_state_dict_from_params(params) -> dict[str, np.ndarray]:
    """The inverse mapping: Flax parameters -> checkpoint keys (to save or compare)."""
    out = {}
    for path, value in traverse_util.flatten_dict(params).items():
        key, transpose = flax_to_hf_key(path)
        out[key] = np.asarray(value).T if transpose else np.asarray(value)
    return out
