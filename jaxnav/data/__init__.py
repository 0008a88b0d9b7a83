"""Where the rooms meet: episode formats, padding/masking into bucketed batches, the token cache
(`jaxnav.data.tokens`), demonstrations on disk (`jaxnav.data.episodes`), importers of recordings (ROS
bags: `jaxnav.data.rosbag`; the paper's HDF5: `jaxnav.data.hdf5`), the LeRobot export, the synthetic task.
The importers need their optional extras (`jaxnav[ros]`, `jaxnav[hdf5]`, `jaxnav[lerobot]`) only when called."""

from jaxnav.data.batching import (
    DEFAULT_OPTION_BUCKETS,
    DEFAULT_STEP_BUCKETS,
    TokenEpisode,
    bucket_size,
    iterate_batches,
    num_batches,
    pad_batch,
)
from jaxnav.data.hdf5 import Hdf5ImportConfig, import_hdf5
from jaxnav.data.importing import ImportReport, MatchConfig
from jaxnav.data.lerobot import export_lerobot
from jaxnav.data.rosbag import BagImportConfig, BagTopics, import_bags
from jaxnav.data.synthetic import synthetic_episode, synthetic_episodes
from jaxnav.data.tokens import TokenDataset, TokenStats, encode_dataset

__all__ = [
    "DEFAULT_OPTION_BUCKETS",
    "DEFAULT_STEP_BUCKETS",
    "BagImportConfig",
    "BagTopics",
    "Hdf5ImportConfig",
    "ImportReport",
    "MatchConfig",
    "TokenDataset",
    "TokenEpisode",
    "TokenStats",
    "bucket_size",
    "encode_dataset",
    "export_lerobot",
    "import_bags",
    "import_hdf5",
    "iterate_batches",
    "num_batches",
    "pad_batch",
    "synthetic_episode",
    "synthetic_episodes",
]
