"""Where the rooms meet: episode formats, padding/masking into bucketed batches, the token cache
(`jaxnav.data.tokens`), demonstrations on disk (`jaxnav.data.episodes`), the synthetic task."""

from jaxnav.data.batching import (
    DEFAULT_OPTION_BUCKETS,
    DEFAULT_STEP_BUCKETS,
    TokenEpisode,
    bucket_size,
    iterate_batches,
    num_batches,
    pad_batch,
)
from jaxnav.data.synthetic import synthetic_episode, synthetic_episodes
from jaxnav.data.tokens import TokenDataset, TokenStats, encode_dataset

__all__ = [
    "DEFAULT_OPTION_BUCKETS",
    "DEFAULT_STEP_BUCKETS",
    "TokenDataset",
    "TokenEpisode",
    "TokenStats",
    "bucket_size",
    "encode_dataset",
    "iterate_batches",
    "num_batches",
    "pad_batch",
    "synthetic_episode",
    "synthetic_episodes",
]
