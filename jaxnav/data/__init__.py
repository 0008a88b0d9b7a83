"""Where the rooms meet: episode formats, padding/masking into bucketed batches, the synthetic task."""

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

__all__ = [
    "DEFAULT_OPTION_BUCKETS",
    "DEFAULT_STEP_BUCKETS",
    "TokenEpisode",
    "bucket_size",
    "iterate_batches",
    "num_batches",
    "pad_batch",
    "synthetic_episode",
    "synthetic_episodes",
]
