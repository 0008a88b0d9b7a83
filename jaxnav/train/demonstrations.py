"""Training on demonstration datasets: encode (cached), split, standardize, fit. `jaxnav train` is this.

    result = train_on_demonstrations(RunConfig(data=("data/real",), out="checkpoints/real"))

The split is by episode and seeded, per dataset (val_fraction of each; 80/20 as the paper). Episodes
the expert did not finish are left out and counted. With `standardize`, every token dimension is
shifted and scaled by the training tokens' mean and std (see `jaxnav.data.tokens`); the statistics are
stored in the run, so `jaxnav eval` applies the same ones.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import jax
import numpy as np

from jaxnav.atomic import write_json
from jaxnav.data.batching import TokenEpisode
from jaxnav.data.episodes import read_dataset
from jaxnav.data.tokens import TokenStats, encode_dataset
from jaxnav.encoders import load_encoder
from jaxnav.train.checkpoint import load_policy, load_run_meta
from jaxnav.train.config import RunConfig
from jaxnav.train.finetune import finetune_model
from jaxnav.train.loop import FitResult, check_run_folder, fit
from jaxnav.train.memory import format_memory, refuse_unfit_step, step_memory
from jaxnav.train.sharding import data_mesh
from jaxnav.viz.pictures import plot_curves


@dataclasses.dataclass
class RunResult:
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
COMMAND_PATHS = tuple(f"run.command.{name}" for name in RunConfig.PATHS)


def resumed_stats(cfg: RunConfig, fresh: TokenStats | None) -> TokenStats | None:
    """A resumed run keeps the token statistics it trained with (its config.json), so its tokens are
    standardized as before. With the same data and encoder (the resume compares the run's data record
    and encoder fingerprint) fresh ones differ only by float rounding, which varies between machines."""
    if fresh is None or not cfg.resume or not os.path.isfile(os.path.join(cfg.out, "config.json")):
        return fresh
    stored = load_run_meta(cfg.out).get("token_stats")
    return TokenStats.from_dict(stored) if stored else fresh


def train_on_demonstrations(cfg: RunConfig, encoder: Any = None) -> RunResult:
    """Encode every dataset (cached), split, standardize and fit; the run folder is cfg.out."""
    encoder = encoder or load_encoder(cfg.encoder, require_processor=True)
    splits, data_meta, excluded = _encode_and_split(cfg, encoder)
    train_raw = [e for tokens, ids, _ in splits for e in tokens.token_episodes(ids)]
    stats = resumed_stats(cfg, TokenStats.of(train_raw) if cfg.standardize else None)
    train = [e for tokens, ids, _ in splits for e in tokens.token_episodes(ids, stats)]
    val = [e for tokens, _, ids in splits for e in tokens.token_episodes(ids, stats)]
    if cfg.train.progress:
        print(f"train: {len(train)} episodes, validation: {len(val)}, left out (expert failed): {excluded}")
    model = None
    if cfg.finetune:
        model, train, val = finetune_model(
            encoder,
            cfg.policy,
            [(tokens.dataset, train_ids, val_ids) for tokens, train_ids, val_ids in splits],
            stats,
            cfg.reencode_options,
            cfg.train.progress,
        )
    run_meta = {
        "command": cfg.command(),
        "encoder": cfg.encoder,
        "encoder_fingerprint": encoder.fingerprint(),
        "finetuned": cfg.finetune,
        "data": data_meta,
        "token_stats": stats.to_dict() if stats is not None else None,
    }
    initial = None
    if cfg.init_from:  # before the memory analysis compiles: a bad run folder fails at once

        initial = load_policy(cfg.init_from, "last")[1]["params"]
    meta_defaults = {"command": RunConfig(data=cfg.data).command()}
    check_run_folder(
        cfg.out, cfg.policy, cfg.fit_config(), run_meta, cfg.resume, meta_defaults, COMMAND_PATHS
    )
    memory = step_memory(model, cfg.policy, cfg.fit_config(), train)
    refuse_unfit_step(memory, list(data_mesh(cfg.train.devices).devices.flat))  # before the step allocates
    primary = jax.process_index() == 0  # with several hosts, one writes the run's files
    if primary:
        os.makedirs(cfg.out, exist_ok=True)
        write_json(os.path.join(cfg.out, "memory.json"), memory)
    if cfg.train.progress:
        print("training step memory (XLA's analysis, per device):\n" + format_memory(memory))
    result = fit(
        cfg.policy,
        cfg.fit_config(),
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
    return RunResult(result, len(train), len(val), excluded)


def _encode_and_split(cfg: RunConfig, encoder: Any) -> tuple[list[Any], list[dict[str, Any]], int]:
    """Each dataset encoded (cached) and split: [(tokens, train ids, val ids)], what the run records of
    each, and how many unsuccessful expert episodes were left out."""
    splits, data_meta, excluded = [], [], 0
    for i, path in enumerate(cfg.data):
        tokens = encode_dataset(read_dataset(path), encoder, cfg.cache, progress=cfg.train.progress)
        usable = tokens.episodes[: cfg.max_episodes]
        ok = [j for j, e in enumerate(usable) if e.success]
        excluded += len(usable) - len(ok)
        if not ok:
            raise ValueError(f"{path}: no episode the expert finished; nothing to train on")
        train_idx, val_idx = split_episodes(len(ok), cfg.val_fraction, cfg.train.seed + i)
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


def training_memory(cfg: RunConfig, encoder: Any = None) -> dict[str, Any]:
    """`jaxnav train --memory`: XLA's memory analysis of the step cfg would train, without training."""
    model, episodes = step_inputs(cfg, encoder)
    return step_memory(model, cfg.policy, cfg.fit_config(), episodes)


def step_inputs(cfg: RunConfig, encoder: Any = None) -> tuple[Any, list[Any]]:
    """(model, episodes) of the largest step cfg would train (None: the policy on tokens), no encoding.

    The episodes are the cfg.train.batch_size longest of the datasets; frozen runs get zero tokens of the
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
    )[: cfg.train.batch_size]
    if cfg.finetune:
        splits = [(ds, [j for _, _, k, j in ranked if k == i], []) for i, ds in enumerate(datasets)]
        model, episodes, _ = finetune_model(encoder, cfg.policy, splits, None, cfg.reencode_options, False)
        return model, episodes
    d = encoder.dim
    episodes = [
        TokenEpisode(
            np.zeros((t, d), np.float32), np.zeros((k, d), np.float32), np.r_[np.zeros(t - 1), k].astype(np.int32)
        )
        for t, k, _, _ in ranked
    ]
    return None, episodes
