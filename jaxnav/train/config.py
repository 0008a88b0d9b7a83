"""One training run's settings, as one tree: what `jaxnav train` takes, and what a run records.

    cfg = RunConfig(data=("data/real",), out="checkpoints/real")
    cfg = RunConfig.of(data="data/real", layers=6, lr=1e-3)             # short names (ALIASES) ...
    cfg = RunConfig.of(**{"policy.n_layers": 6, "train.batch_size": 16})  # ... or dotted paths
    cfg = RunConfig.from_file("configs/demo.yaml", data=("data/real",))

The policy's and the optimizer's settings are their own sections (`PolicyConfig`, `TrainConfig`, each
validated where it is defined); `jaxnav train`'s flags are generated from these fields
(`--policy.n_layers 6`, or its alias `--layers 6`), so a setting is written once, here or in its
section, with its comment.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

from jaxnav.policy import PolicyConfig
from jaxnav.settings import UnknownFields, build, build_from_file, check_int, check_number, refuse, to_dict
from jaxnav.train.loop import RESUMABLE_FIELDS, TrainConfig
from jaxnav.train.optim import OptimizerConfig
from jaxnav.train.schedule import ScheduleConfig

# The demo's policy and training: a small GPT, the paper's warmup-cosine schedule over the whole run.
DEMO_POLICY = PolicyConfig(d_model=128, n_layers=3, n_heads=4, max_steps=16)
DEMO_TRAIN = TrainConfig(
    batch_size=8,
    epochs=120,
    checkpoint_every=200,
    optimizer=OptimizerConfig(schedule=ScheduleConfig(peak_lr=2e-3, warmup=5, cosine=None)),
)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything `jaxnav train` takes; the defaults work for the built-in scenes with a small encoder."""

    data: tuple[str, ...] = ()  # dataset folder(s)
    encoder: str = "random:vilt-small"  # random:<preset>[:<seed>], a folder or a hub id
    out: str = "checkpoints/run"  # the run folder
    cache: str | None = None  # token cache folder (default: beside each dataset)
    resume: bool = False  # continue the run in out
    policy: PolicyConfig = DEMO_POLICY
    train: TrainConfig = DEMO_TRAIN
    standardize: bool = True  # shift and scale tokens by the training tokens' statistics
    val_fraction: float = 0.2  # of each dataset's episodes, held out for validation
    max_episodes: int | None = None  # use only the first N episodes of each dataset (data-scaling studies)
    finetune: bool = False  # train the encoder with the policy, from images and text
    encoder_lr: float = 1e-4  # the encoder's peak learning rate when fine-tuning
    reencode_options: int = 0  # fine-tuning: 0 = options encoded with gradient every step; N = every N steps
    init_from: str | None = None  # a run folder: start the policy from its last parameters (pretraining)

    # Short names: the flags (--layers) and config-file keys users have, each a path in the tree.
    ALIASES: ClassVar[dict[str, str]] = {
        "layers": "policy.n_layers",
        "heads": "policy.n_heads",
        "d_model": "policy.d_model",
        "max_steps": "policy.max_steps",
        "head": "policy.head",
        "dropout": "policy.dropout",
        "dtype": "policy.dtype",
        "fixed_classes": "policy.fixed_classes",
        "cosine_learned_temperature": "policy.cosine_learned_temperature",
        "epochs": "train.epochs",
        "batch_size": "train.batch_size",
        "grad_accum": "train.grad_accum",
        "devices": "train.devices",
        "seed": "train.seed",
        "loss_average": "train.loss_average",
        "checkpoint_every": "train.checkpoint_every",
        "max_train_steps": "train.max_train_steps",
        "progress": "train.progress",
        "logger": "train.logger",
        "lr": "train.optimizer.schedule.peak_lr",
        "warmup": "train.optimizer.schedule.warmup",
        "weight_decay": "train.optimizer.weight_decay",
    }
    # What a resume may change: where the run lives and caches (the data's own fingerprints are
    # compared), and the training fields that do not alter what the finished run computes.
    RESUMABLE: ClassVar[tuple[str, ...]] = ("out", "resume", "cache", *(f"train.{f}" for f in RESUMABLE_FIELDS))
    # The fields that name folders: a resume compares them as absolute paths.
    PATHS: ClassVar[tuple[str, ...]] = ("data", "init_from")

    def __post_init__(self) -> None:
        if isinstance(self.data, str):
            object.__setattr__(self, "data", (self.data,))
        if not self.data:
            refuse(self, "{data} names no dataset", "data")
        check_number(self, "val_fraction", 0.0)
        if self.val_fraction >= 1.0:
            refuse(self, f"{{val_fraction}} must be in [0, 1), got {self.val_fraction}", "val_fraction")
        check_int(self, "max_episodes", optional=True)
        check_int(self, "reencode_options", low=0)
        check_number(self, "encoder_lr", 0.0, above=0.0)
        if self.init_from and self.finetune:
            refuse(self, "{init_from} starts the policy of a frozen-token run; not with {finetune}", "init_from",
                   "finetune")  # fmt: skip

    @classmethod
    def of(cls, **values: Any) -> RunConfig:
        """A RunConfig from fields, short names (ALIASES) and dotted paths, each section validated."""
        try:
            return build(cls, values)
        except UnknownFields as e:
            raise TypeError(f"RunConfig has no fields {e.names}") from None

    @classmethod
    def from_file(cls, path: str, **overrides: Any) -> RunConfig:
        """A YAML or JSON file of these settings (nested, dotted or short names), then `overrides`."""
        return build_from_file(cls, path, overrides)

    def fit_config(self) -> TrainConfig:
        """What fit trains with: the schedule resolved over the run's epochs, the encoder's own peak when
        fine-tuning."""
        train = self.train.resolved()
        if self.finetune:
            optimizer = dataclasses.replace(train.optimizer, group_lr=(("encoder", self.encoder_lr),))
            train = dataclasses.replace(train, optimizer=optimizer)
        return train

    def command(self) -> dict[str, Any]:
        """What a run records of this config beside its policy and train configs (which it records
        whole), and a resume compares: the data, the encoder and how tokens are made (JSON types)."""
        skip = {"policy", "train", *(f for f in self.RESUMABLE if "." not in f)}
        return {f.name: to_dict(getattr(self, f.name)) for f in dataclasses.fields(self) if f.name not in skip}
