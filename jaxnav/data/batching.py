"""Token-space episodes and their padding into fixed bucket shapes for the policy.

An episode with T steps and K options becomes a row of a batch padded to (T_bucket, K_bucket), so a
jitted step compiles once per bucket pair. Labels index the padded logits: option j -> j, and EOS ->
K_bucket (the policy's last column).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence

import numpy as np

DEFAULT_STEP_BUCKETS = (2, 4, 8, 16, 32, 64, 128, 256)
DEFAULT_OPTION_BUCKETS = (2, 4, 8, 16, 32, 64)


@dataclasses.dataclass(frozen=True)
class TokenEpisode:
    """One demonstration in token space; labels[t] in 0..K, where K (EOS) may only end the episode."""

    states: np.ndarray  # [T, D] state tokens
    options: np.ndarray  # [K, D] this episode's vocabulary
    labels: np.ndarray  # [T] int: option chosen at each step, K = EOS

    def __post_init__(self) -> None:
        if self.states.ndim != 2 or self.options.ndim != 2:
            raise ValueError(
                f"TokenEpisode needs states [T, D] and options [K, D], got {self.states.shape} and {self.options.shape}"
            )
        t, d = self.states.shape
        k = self.options.shape[0]
        if t == 0 or k == 0:
            raise ValueError(f"TokenEpisode needs at least one step and one option, got T={t}, K={k}")
        if self.options.shape[1] != d:
            raise ValueError(f"state tokens have width {d} but option tokens {self.options.shape[1]}")
        if self.labels.shape != (t,):
            raise ValueError(f"labels must have shape ({t},), got {self.labels.shape}")
        if self.labels.min() < 0 or self.labels.max() > k:
            raise ValueError(f"labels must lie in 0..{k} (K options + EOS), got {self.labels.tolist()}")
        if np.any(self.labels[:-1] == k):
            raise ValueError(f"EOS (label {k}) may only be the last step, got {self.labels.tolist()}")

    @property
    def num_steps(self) -> int:
        return self.states.shape[0]

    @property
    def num_options(self) -> int:
        return self.options.shape[0]


def bucket_size(n: int, buckets: Sequence[int]) -> int:
    """The smallest bucket that holds n."""
    for b in sorted(buckets):
        if n <= b:
            return b
    raise ValueError(f"{n} exceeds the largest bucket {max(buckets)}; add a larger bucket")


def batch_shape(
    episodes: Sequence[object], step_buckets: Sequence[int], option_buckets: Sequence[int]
) -> tuple[int, int]:
    """(T, K): the step and option buckets that hold every episode of a batch (anything with
    num_steps and num_options)."""
    return (
        bucket_size(max(e.num_steps for e in episodes), step_buckets),
        bucket_size(max(e.num_options for e in episodes), option_buckets),
    )


def pad_batch(
    episodes: Sequence[TokenEpisode],
    step_buckets: Sequence[int] = DEFAULT_STEP_BUCKETS,
    option_buckets: Sequence[int] = DEFAULT_OPTION_BUCKETS,
    batch_size: int | None = None,
) -> dict[str, np.ndarray]:
    """Pad episodes (and, to batch_size, whole empty rows) into one batch of bucket shape.

    Returns states/actions [B, T, D], options [B, K, D], option_mask [B, K], step_mask [B, T], labels [B, T].
    The action token at a step is the token of the option taken; at EOS and padding it is zero, which
    no logit can see (the prediction at step t reads only a_1..a_{t-1}).
    """
    if not episodes:
        raise ValueError("pad_batch needs at least one episode")
    b = batch_size or len(episodes)
    if b < len(episodes):
        raise ValueError(f"batch_size {b} is smaller than the {len(episodes)} episodes given")
    t = bucket_size(max(e.num_steps for e in episodes), step_buckets)
    k = bucket_size(max(e.num_options for e in episodes), option_buckets)
    d = episodes[0].states.shape[1]
    dtype = episodes[0].states.dtype
    out = {
        "states": np.zeros((b, t, d), dtype),
        "actions": np.zeros((b, t, d), dtype),
        "options": np.zeros((b, k, d), dtype),
        "option_mask": np.zeros((b, k), bool),
        "step_mask": np.zeros((b, t), bool),
        "labels": np.zeros((b, t), np.int32),
    }
    for i, e in enumerate(episodes):
        if e.states.shape[1] != d:
            raise ValueError(f"episode {i} has token width {e.states.shape[1]}, the batch has {d}")
        n, m = e.num_steps, e.num_options
        out["states"][i, :n] = e.states
        out["options"][i, :m] = e.options
        out["option_mask"][i, :m] = True
        out["step_mask"][i, :n] = True
        is_eos = e.labels == m
        out["labels"][i, :n] = np.where(is_eos, k, e.labels)
        out["actions"][i, :n] = np.where(is_eos[:, None], 0, e.options[np.minimum(e.labels, m - 1)])
    return out


def iterate_batches(
    episodes: Sequence[TokenEpisode],
    batch_size: int,
    seed: int | None = None,
    epoch: int = 0,
    step_buckets: Sequence[int] = DEFAULT_STEP_BUCKETS,
    option_buckets: Sequence[int] = DEFAULT_OPTION_BUCKETS,
) -> Iterator[dict[str, np.ndarray]]:
    """Batches of one epoch; shuffled by (seed, epoch) when a seed is given, else in order.

    The last batch is padded with empty rows to batch_size so every batch has the same leading size.
    """
    order = epoch_order(len(episodes), seed, epoch)
    for start in range(0, len(order), batch_size):
        chunk = [episodes[i] for i in order[start : start + batch_size]]
        yield pad_batch(chunk, step_buckets, option_buckets, batch_size)


def epoch_order(num_episodes: int, seed: int | None, epoch: int) -> np.ndarray:
    """The episode order of an epoch: a permutation seeded by (seed, epoch), or 0..n-1 without a seed."""
    if seed is None:
        return np.arange(num_episodes)
    return np.random.default_rng([seed, epoch]).permutation(num_episodes)


def num_batches(num_episodes: int, batch_size: int) -> int:
    return -(-num_episodes // batch_size)
