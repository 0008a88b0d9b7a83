"""The token cache: every state and option of a dataset through an encoder once, kept on disk.

    tokens = encode_dataset(read_dataset("data/real"), load_encoder("random:vilt-small"))
    episodes = tokens.token_episodes()           # [TokenEpisode], ready for `fit`

    <root>/tokens/<key>/tokens.npz   options [K, D], states [N, D] (all episodes' states in order), lengths [E]
    <root>/tokens/<key>/meta.json    the encoder's kind, config and fingerprint, the dataset's fingerprint

`key` is the start of the encoder's fingerprint (a hash of its config and weights), so another
encoder gets its own cache and a second run with the same one makes no encoder call. A cache whose
dataset fingerprint no longer matches (a collection was extended) is recomputed.

Standardization: a random encoder's tokens share a large common component; `TokenStats` (per-dimension
mean and std over a training set's states and options) removes it, and travels with the trained run so
evaluation applies the same statistics.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from jaxnav.atomic import atomic_write, write_json
from jaxnav.data.batching import TokenEpisode
from jaxnav.data.episodes import Dataset, DatasetError, EpisodeRecord

CACHE_FORMAT = "jaxnav-tokens"


@dataclasses.dataclass
class TokenDataset:
    """A dataset's tokens: options [K, D] and per-episode states [T_e, D], beside the episode records."""

    dataset: Dataset
    options: np.ndarray
    states: list[np.ndarray]
    cache_dir: str

    @property
    def episodes(self) -> list[EpisodeRecord]:
        return self.dataset.episodes

    @property
    def dim(self) -> int:
        return self.options.shape[1]

    def token_episodes(
        self, indices: Sequence[int] | None = None, stats: TokenStats | None = None
    ) -> list[TokenEpisode]:
        """TokenEpisodes of the chosen episodes (all by default), standardized by `stats` if given."""
        chosen = range(len(self.states)) if indices is None else list(indices)
        outside = [i for i in chosen if not -len(self.states) <= i < len(self.states)]
        if outside:
            raise IndexError(f"episode indices {outside[:5]} are outside the {len(self.states)} encoded episodes")
        norm = stats.apply if stats is not None else (lambda x: x)
        options = norm(self.options)
        return [
            TokenEpisode(norm(self.states[i]), options, np.asarray(self.episodes[i].actions, np.int32)) for i in chosen
        ]


@dataclasses.dataclass(frozen=True)
class TokenStats:
    """Per-dimension mean and std [D] of tokens; apply maps x -> (x - mean) / std."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def of(cls, episodes: Sequence[TokenEpisode], eps: float = 1e-6) -> TokenStats:
        """Statistics over the episodes' states and their (distinct) vocabularies."""
        if not episodes:
            raise ValueError("TokenStats.of needs at least one episode")
        vocabularies = {id(e.options): e.options for e in episodes}
        tokens = np.concatenate([e.states for e in episodes] + list(vocabularies.values())).astype(np.float64)
        return cls(tokens.mean(0).astype(np.float32), (tokens.std(0) + eps).astype(np.float32))

    def apply(self, x: np.ndarray) -> np.ndarray:
        return ((np.asarray(x, np.float32) - self.mean) / self.std).astype(np.float32)

    def to_dict(self) -> dict[str, list[float]]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TokenStats:
        return cls(np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32))


def dataset_fingerprint(dataset: Dataset) -> str:
    """A hash of what the tokens depend on in a dataset: its options and each episode's prompt and states."""
    doc = {
        "scene": dataset.scene,
        "options": [(o.name, o.description, _file_digest(o.image_path)) for o in dataset.options],
        "episodes": [
            (e.id, e.seed, e.prompt, [_file_digest(path) for path in e.state_paths]) for e in dataset.episodes
        ],
    }
    return hashlib.sha256(json.dumps(doc).encode()).hexdigest()


def _file_digest(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:16]


def encode_dataset(
    dataset: Dataset,
    encoder: Any,
    cache_dir: str | None = None,
    batch_size: int = 16,
    progress: bool = True,
) -> TokenDataset:
    """The dataset's tokens from the cache, or through `encoder.embed` once (then cached, atomically).

    Every batch has exactly `batch_size` rows (the last one padded by repeating its final row) and the
    encoder pads text to a bucket, so the jitted encoder compiles once per text bucket."""
    fingerprint = encoder.fingerprint()
    data_key = dataset_fingerprint(dataset)
    # Beside the dataset, a folder per encoder; in a shared cache folder, one per encoder and dataset,
    # so that several datasets never overwrite each other's tokens.
    name = fingerprint[:16] if cache_dir is None else f"{fingerprint[:16]}-{data_key[:12]}"
    folder = os.path.join(cache_dir or os.path.join(dataset.root, "tokens"), name)
    cached = _read_cache(folder, fingerprint, data_key, len(dataset.episodes))
    if cached is not None:
        options, states = cached
        return TokenDataset(dataset, options, states, folder)

    items = [(o.image, o.description) for o in dataset.options]
    for e in dataset.episodes:
        items += [(lambda e=e, t=t: e.image(t), e.prompt) for t in range(len(e.state_paths))]
    tokens = []
    for start in tqdm(range(0, len(items), batch_size), disable=not progress, desc="encode"):
        chunk = items[start : start + batch_size]
        chunk = chunk + [chunk[-1]] * (batch_size - len(chunk))
        out = encoder.embed([load() for load, _ in chunk], [text for _, text in chunk])
        tokens.append(np.asarray(out, np.float32))
    tokens = np.concatenate(tokens)[: len(items)]
    k = len(dataset.options)
    lengths = np.asarray([len(e.state_paths) for e in dataset.episodes], np.int64)
    options, flat = tokens[:k], tokens[k:]
    os.makedirs(folder, exist_ok=True)
    atomic_write(
        os.path.join(folder, "tokens.npz"), lambda f: np.savez(f, options=options, states=flat, lengths=lengths)
    )
    write_json(
        os.path.join(folder, "meta.json"),
        {
            "format": CACHE_FORMAT,
            "encoder": {"kind": encoder.kind, "embedding": encoder.embedding, "folder": encoder.folder},
            "encoder_fingerprint": fingerprint,
            "dataset_fingerprint": data_key,
            "dim": int(options.shape[1]),
        },
    )
    return TokenDataset(dataset, options, _split(flat, lengths), folder)


def _split(flat: np.ndarray, lengths: np.ndarray) -> list[np.ndarray]:
    return np.split(flat, np.cumsum(lengths)[:-1]) if len(lengths) else []


def _read_cache(folder: str, fingerprint: str, data_key: str, n_episodes: int):
    """(options, states) from a valid cache; None when there is none or it is for other data."""
    meta_path, npz_path = os.path.join(folder, "meta.json"), os.path.join(folder, "tokens.npz")
    if not os.path.isfile(meta_path) or not os.path.isfile(npz_path):
        return None
    try:
        with open(meta_path) as f:
            meta = json.load(f)
    except json.JSONDecodeError as e:
        raise DatasetError(f"{meta_path}: corrupt token cache metadata ({e}); delete the folder to re-encode") from e
    if meta.get("format") != CACHE_FORMAT or meta.get("encoder_fingerprint") != fingerprint:
        raise DatasetError(f"{meta_path}: not the token cache of this encoder; delete the folder to re-encode")
    if meta.get("dataset_fingerprint") != data_key:
        return None  # the dataset changed since: encode again
    try:
        with np.load(npz_path) as z:
            options, flat, lengths = z["options"], z["states"], z["lengths"]
    except Exception as e:  # numpy raises several kinds for a damaged archive
        raise DatasetError(f"{npz_path}: corrupt token cache ({e}); delete the folder to re-encode") from e
    if (
        options.ndim != 2
        or flat.ndim != 2
        or flat.shape[1] != options.shape[1]
        or len(lengths) != n_episodes
        or lengths.sum() != len(flat)
    ):
        raise DatasetError(
            f"{npz_path}: token cache shapes do not fit the dataset (options {options.shape}, states {flat.shape}, "
            f"{len(lengths)} episodes for {n_episodes}); delete the folder to re-encode"
        )
    return options, _split(flat, lengths)
