"""Training on demonstration datasets: encode (cached), split, standardize, fit. `jaxnav train` is this.

    result = train_on_demonstrations(DemoTrainConfig(data=("data/real",), out="checkpoints/real"))

The split is by episode and seeded, per dataset (val_fraction of each; 80/20 as the paper). Episodes
the expert did not finish are left out and counted. With `standardize`, every token dimension is
shifted and scaled by the training tokens' mean and std (see `jaxnav.data.tokens`); the statistics are
stored in the run, so `jaxnav eval` applies the same ones.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any

import jax
import numpy as np

from jaxnav.atomic import write_json
from jaxnav.data.batching import TokenEpisode
from jaxnav.data.episodes import read_dataset
from jaxnav.data.tokens import TokenStats, encode_dataset
from jaxnav.encoders import load_encoder
from jaxnav.errors import ArgumentError, FileError, finite_number, one_line, positive_int
from jaxnav.policy import PolicyConfig
from jaxnav.policy.heads import HEADS
from jaxnav.train.finetune import finetune_model
from jaxnav.train.loop import RESUMABLE_FIELDS, FitResult, TrainConfig, check_run_folder, fit
from jaxnav.train.memory import format_memory, refuse_unfit_step, step_memory
from jaxnav.train.optim import OptimizerConfig
from jaxnav.train.schedule import ScheduleConfig
from jaxnav.train.sharding import data_mesh
from jaxnav.viz.pictures import plot_curves


@dataclasses.dataclass(frozen=True)
class DemoTrainConfig:
    """Everything `jaxnav train` takes; the defaults work for the built-in scenes with a small encoder."""

    data: tuple[str, ...] = ()
    encoder: str = "random:vilt-small"
    out: str = "checkpoints/run"
    cache: str | None = None  # token cache folder (default: beside each dataset)
    epochs: int = 120
    warmup: int = 5  # epochs of linear warmup; the cosine decay to lr/10 takes the rest
    layers: int = 3
    heads: int = 4
    d_model: int = 128
    head: str = "attention"
    cosine_learned_temperature: bool = True  # cosine head: False gives raw cosines as logits (the paper's code)
    fixed_classes: int = 0  # head "fixed" (a baseline): the number of option positions it classifies
    max_steps: int = 16  # the longest episode the policy can hold
    dropout: float = 0.0
    batch_size: int = 8
    lr: float = 2e-3
    weight_decay: float = 0.01
    loss_average: str = "episode"
    standardize: bool = True
    val_fraction: float = 0.2
    max_episodes: int | None = None  # use only the first N episodes of each dataset (data-scaling studies)
    seed: int = 0
    checkpoint_every: int = 200
    resume: bool = False
    max_train_steps: int | None = None
    progress: bool = True
    finetune: bool = False  # train the encoder with the policy, from images and text
    encoder_lr: float = 1e-4  # the encoder's peak learning rate when fine-tuning
    reencode_options: int = 0  # fine-tuning: 0 = options encoded with gradient every step; N = every N steps
    grad_accum: int = 1  # micro-batches per optimizer step; batch_size stays the global batch
    devices: int | None = None  # data-parallel over the first N devices (default: all visible)
    dtype: str = "float32"  # or "bfloat16": the compute dtype of policy (and encoder when fine-tuning)
    init_from: str | None = None  # a run folder: start the policy from its last parameters (pretraining)
    logger: str = "none"  # also mirror metrics.jsonl to "tensorboard" or "wandb" (jaxnav.tracking)

    def __post_init__(self) -> None:
        self._check_numbers()
        if not self.data:
            raise ArgumentError("--data: DemoTrainConfig.data names no dataset")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ArgumentError(f"--val-fraction must be in [0, 1), got {self.val_fraction}")
        if self.init_from and self.finetune:
            raise ArgumentError("--init-from starts the policy of a frozen-token run; not with --finetune")
        if self.epochs <= self.warmup:
            raise ArgumentError(f"--epochs ({self.epochs}) must exceed --warmup ({self.warmup})")

    def _check_numbers(self) -> None:
        """Every numeric field in its range (NaN and infinities refused), each named by its flag."""
        for name in (
            "epochs",
            "layers",
            "heads",
            "d_model",
            "max_steps",
            "batch_size",
            "checkpoint_every",
            "grad_accum",
        ):
            positive_int(f"--{name.replace('_', '-')}", getattr(self, name))
        for name in ("max_train_steps", "devices", "max_episodes"):
            if getattr(self, name) is not None:
                positive_int(f"--{name.replace('_', '-')}", getattr(self, name))
        for name in ("warmup", "reencode_options", "fixed_classes", "seed"):
            positive_int(f"--{name.replace('_', '-')}", getattr(self, name), low=0)
        for name in ("lr", "encoder_lr"):
            if finite_number(f"--{name.replace('_', '-')}", getattr(self, name), 0.0) == 0.0:
                raise ArgumentError(f"--{name.replace('_', '-')} must be above 0, got 0")
        finite_number("--weight-decay", self.weight_decay, 0.0)
        finite_number("--dropout", self.dropout, 0.0, 0.99)
        for name, choices in (
            ("dtype", ("float32", "bfloat16")),
            ("loss_average", ("episode", "step")),
            ("head", tuple(HEADS)),
        ):
            if getattr(self, name) not in choices:
                raise ArgumentError(f"--{name.replace('_', '-')} {getattr(self, name)!r}: expected one of {choices}")
        if self.batch_size % self.grad_accum:
            raise ArgumentError(
                f"--batch-size {self.batch_size} must be a multiple of --grad-accum {self.grad_accum} "
                "(each optimizer step splits its batch into that many micro-batches)"
            )
        if self.d_model % self.heads:
            raise ArgumentError(f"--d-model {self.d_model} must be a multiple of --heads {self.heads}")
        if self.head == "fixed" and self.fixed_classes < 1:
            raise ArgumentError("--head fixed classifies option positions: give their number, --fixed-classes N")
        if self.devices is not None and self.devices > jax.device_count():
            raise ArgumentError(f"--devices {self.devices}: only {jax.device_count()} devices are visible")

    def policy_config(self) -> PolicyConfig:
        return PolicyConfig(
            d_model=self.d_model,
            n_layers=self.layers,
            n_heads=self.heads,
            max_steps=self.max_steps,
            head=self.head,
            cosine_learned_temperature=self.cosine_learned_temperature,
            fixed_classes=self.fixed_classes,
            dropout=self.dropout,
            dtype=self.dtype,
        )

    def train_config(self) -> TrainConfig:
        schedule = ScheduleConfig(peak_lr=self.lr, warmup=self.warmup, cosine=self.epochs - self.warmup)
        return TrainConfig(
            batch_size=self.batch_size,
            epochs=self.epochs,
            max_train_steps=self.max_train_steps,
            seed=self.seed,
            optimizer=OptimizerConfig(
                schedule=schedule,
                weight_decay=self.weight_decay,
                group_lr=(("encoder", self.encoder_lr),) if self.finetune else (),
            ),
            grad_accum=self.grad_accum,
            devices=self.devices,
            loss_average=self.loss_average,
            checkpoint_every=self.checkpoint_every,
            progress=self.progress,
            logger=self.logger,
        )

    @classmethod
    def from_file(cls, path: str, **overrides: Any) -> DemoTrainConfig:
        """A JSON or YAML file of these fields, then `overrides` (the command line) on top."""
        import yaml

        try:
            with open(path) as f:
                doc = yaml.safe_load(f) if path.endswith((".yaml", ".yml")) else json.load(f)
        except (yaml.YAMLError, ValueError) as e:
            kind = "YAML" if path.endswith((".yaml", ".yml")) else "JSON (name a YAML file .yaml)"
            raise FileError(f"--config {path}: not valid {kind}: {one_line(e)}") from e
        doc = {} if doc is None else doc
        if not isinstance(doc, dict):
            raise FileError(f"--config {path}: expected a mapping of DemoTrainConfig fields, got {type(doc).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(doc) - names
        if unknown:
            raise FileError(f"--config {path}: unknown fields {sorted(unknown)}; the fields are {sorted(names)}")
        merged = {**doc, **overrides}
        if isinstance(merged.get("data"), str):
            merged["data"] = (merged["data"],)
        return cls(**{**merged, "data": tuple(merged.get("data", ()))})


# Not in the command a run records: where it runs and caches (the data's own fingerprints are compared),
# and the TrainConfig fields a resume may change (loop.RESUMABLE_FIELDS, the one list of those).
_RUNTIME_FIELDS = ("out", "resume", "cache", *RESUMABLE_FIELDS)


@dataclasses.dataclass
class DemoTrainResult:
    fit: FitResult
    train_episodes: int
    val_episodes: int
    excluded: int  # unsuccessful expert episodes left out


def split_episodes(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train, val) indices of n episodes, a seeded permutation cut at val_fraction (at least one train)."""
    order = np.random.default_rng(seed).permutation(n)
    n_val = min(int(round(n * val_fraction)), n - 1)
    return np.sort(order[n_val:]), np.sort(order[:n_val])


# The command's fields that name folders: a resume compares them as absolute paths.
COMMAND_PATHS = ("run.command.data", "run.command.init_from")


def _command(cfg: DemoTrainConfig) -> dict[str, Any]:
    """The fields of cfg a run records and a resume compares (JSON types)."""
    return json.loads(json.dumps({k: v for k, v in dataclasses.asdict(cfg).items() if k not in _RUNTIME_FIELDS}))


def train_on_demonstrations(cfg: DemoTrainConfig, encoder: Any = None) -> DemoTrainResult:
    """Encode every dataset (cached), split, standardize and fit; the run folder is cfg.out."""

    encoder = encoder or load_encoder(cfg.encoder, require_processor=True)
    splits, data_meta, excluded = _encode_and_split(cfg, encoder)
    train_raw = [e for tokens, ids, _ in splits for e in tokens.token_episodes(ids)]
    stats = TokenStats.of(train_raw) if cfg.standardize else None
    train = [e for tokens, ids, _ in splits for e in tokens.token_episodes(ids, stats)]
    val = [e for tokens, _, ids in splits for e in tokens.token_episodes(ids, stats)]
    if cfg.progress:
        print(f"train: {len(train)} episodes, validation: {len(val)}, left out (expert failed): {excluded}")
    model = None
    if cfg.finetune:
        model, train, val = finetune_model(
            encoder,
            cfg.policy_config(),
            [(tokens.dataset, train_ids, val_ids) for tokens, train_ids, val_ids in splits],
            stats,
            cfg.reencode_options,
            cfg.progress,
        )
    run_meta = {
        "command": _command(cfg),
        "encoder": cfg.encoder,
        "encoder_fingerprint": encoder.fingerprint(),
        "finetuned": cfg.finetune,
        "data": data_meta,
        "token_stats": stats.to_dict() if stats is not None else None,
    }
    initial = None
    if cfg.init_from:  # before the memory analysis compiles: a bad run folder fails at once
        from jaxnav.train.checkpoint import load_policy

        initial = load_policy(cfg.init_from, "last")[1]["params"]
    meta_defaults = {"command": _command(DemoTrainConfig(data=cfg.data))}
    check_run_folder(
        cfg.out, cfg.policy_config(), cfg.train_config(), run_meta, cfg.resume, meta_defaults, COMMAND_PATHS
    )
    memory = step_memory(model, cfg.policy_config(), cfg.train_config(), train)
    refuse_unfit_step(memory, list(data_mesh(cfg.devices).devices.flat))  # before the step allocates
    primary = jax.process_index() == 0  # with several hosts, one writes the run's files
    if primary:
        os.makedirs(cfg.out, exist_ok=True)
        write_json(os.path.join(cfg.out, "memory.json"), memory)
    if cfg.progress:
        print("training step memory (XLA's analysis, per device):\n" + format_memory(memory))
    result = fit(
        cfg.policy_config(),
        cfg.train_config(),
        train,
        val,
        cfg.out,
        resume=cfg.resume,
        run_meta=run_meta,
        model=model,
        initial_params=initial,
        run_meta_defaults=meta_defaults,
        path_fields=COMMAND_PATHS,
    )
    if primary:
        plot_curves(result.history, os.path.join(cfg.out, "curves.png"))
    return DemoTrainResult(result, len(train), len(val), excluded)


def _encode_and_split(cfg: DemoTrainConfig, encoder: Any) -> tuple[list[Any], list[dict[str, Any]], int]:
    """Each dataset encoded (cached) and split: [(tokens, train ids, val ids)], what the run records of
    each, and how many unsuccessful expert episodes were left out."""
    splits, data_meta, excluded = [], [], 0
    for i, path in enumerate(cfg.data):
        tokens = encode_dataset(read_dataset(path), encoder, cfg.cache, progress=cfg.progress)
        usable = tokens.episodes[: cfg.max_episodes]
        ok = [j for j, e in enumerate(usable) if e.success]
        excluded += len(usable) - len(ok)
        if not ok:
            raise ValueError(f"{path}: no episode the expert finished; nothing to train on")
        train_idx, val_idx = split_episodes(len(ok), cfg.val_fraction, cfg.seed + i)
        train_ids, val_ids = [ok[j] for j in train_idx], [ok[j] for j in val_idx]
        splits.append((tokens, train_ids, val_ids))
        data_meta.append(
            {
                "path": os.path.abspath(path),
                "scene": tokens.dataset.scene,
                "token_cache": tokens.cache_dir,
                "seeds": sorted({e.seed for e in tokens.episodes}),
                "train": train_ids,
                "val": val_ids,
                "excluded": len(usable) - len(ok),
            }
        )
    return splits, data_meta, excluded


def training_memory(cfg: DemoTrainConfig, encoder: Any = None) -> dict[str, Any]:
    """`jaxnav train --memory`: XLA's memory analysis of the step cfg would train, without training."""
    model, episodes = step_inputs(cfg, encoder)
    return step_memory(model, cfg.policy_config(), cfg.train_config(), episodes)


def step_inputs(cfg: DemoTrainConfig, encoder: Any = None) -> tuple[Any, list[Any]]:
    """(model, episodes) of the largest step cfg would train (None: the policy on tokens), no encoding.

    The episodes are the cfg.batch_size longest of the datasets; frozen runs get zero tokens of the
    encoder's width (the step's shapes and cost do not depend on their values), fine-tuned runs those
    episodes' images and text."""

    encoder = encoder or load_encoder(cfg.encoder, require_processor=cfg.finetune)
    datasets = [read_dataset(path) for path in cfg.data]
    ranked = sorted(
        (
            (len(e.state_paths), len(ds.options), i, j)
            for i, ds in enumerate(datasets)
            for j, e in enumerate(ds.episodes)
        ),
        reverse=True,
    )[: cfg.batch_size]
    if cfg.finetune:
        splits = [(ds, [j for _, _, k, j in ranked if k == i], []) for i, ds in enumerate(datasets)]
        model, episodes, _ = finetune_model(encoder, cfg.policy_config(), splits, None, cfg.reencode_options, False)
        return model, episodes
    d = encoder.dim
    episodes = [
        TokenEpisode(
            np.zeros((t, d), np.float32), np.zeros((k, d), np.float32), np.r_[np.zeros(t - 1), k].astype(np.int32)
        )
        for t, k, _, _ in ranked
    ]
    return None, episodes
