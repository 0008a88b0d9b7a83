"""`pretrain_encoder`: the loop around pretrain.py's step: init, held-out metrics, checkpoints, resume, save.

folder = pretrain_encoder(pairs, PretrainConfig(encoder="random:vilt-small", out="encoders/office"))
folder = pretrain_or_reuse(pairs, cfg)   # the same, or the finished run already in cfg.out
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from tqdm.auto import tqdm

from jaxnav.atomic import read_jsonl, write_json, write_text
from jaxnav.encoders.checkpoint import TensorStore, params_from_state_dict, write_checkpoint
from jaxnav.encoders.encoder import Encoder, load_encoder
from jaxnav.encoders.families import KINDS
from jaxnav.encoders.pretrain import (
    MATCHING_KINDS,
    OBJECTIVES,
    Corpus,
    PretrainConfig,
    PretrainError,
    PretrainPair,
    caption_length,
    check_corpus,
    corpus_buckets,
    draw_rows,
    lr_schedule,
    make_batch,
    make_optimizer,
    make_step,
)
from jaxnav.encoders.text_objectives import IGNORE
from jaxnav.tracking import open_tracker, system_stats

# What a resume may change: everything else must equal the stored run's settings.
RESUMABLE = ("resume", "progress", "eval_every", "logger")


def init_params(
    encoder: Encoder, model: Any, sample: dict[str, np.ndarray], seed: int, caption_length: int | None = None
) -> dict:
    """The encoder's weights under `model.base` ("vilt", "flava"), and heads from the encoder's folder
    when it holds them (a folder this wrote, HF's ViltForMaskedLM or FlavaForPreTraining), else freshly
    drawn with `seed`. The view_caption head is built when `caption_length` is given."""
    inputs = {**KINDS[encoder.kind].prepare(encoder.config, sample, None), "caption_length": caption_length}
    fresh = jax.eval_shape(lambda: model.init(jax.random.key(seed), **inputs)["params"])
    params = jax.jit(lambda: model.init(jax.random.key(seed), **inputs)["params"])()
    # A copy: the step donates its params, and the encoder must keep its own (the anchor's targets).
    params = {**params, model.base: jax.tree.map(jnp.array, encoder.params)}
    if encoder.folder:
        state = TensorStore(encoder.folder)  # lazily: only the heads' tensors are read
        for head in (h for h in model.heads if h in fresh):
            # ViLT's decoder weight is the word-embedding table again, when HF wrote it; FLAVA's is its own.
            tied = head + ".decoder.weight" if "kernel" not in fresh[head].get("decoder", {}) else None
            keys = {k: k for k in state if k.startswith(head + ".") and k != tied}
            if keys:
                params[head] = params_from_state_dict(state, {head: fresh[head]}, (), keys)[head]
    return params


def validation_batches(
    encoder: Encoder, corpus: Corpus, cfg: PretrainConfig, buckets: dict[str, tuple[int, ...]]
) -> list[dict[str, np.ndarray]]:
    """Fixed held-out batches: the held-out pairs (masks drawn once), and every matching pair beside
    each of its hard negatives (the ITM accuracy that matters: one word or the order changed), padded
    to the run's `buckets` (corpus_buckets) as its training batches are."""
    rng = np.random.default_rng([cfg.seed, 2])
    rows = [(p, p.text, 0.0, 0.0) for p in corpus.val]
    first_pair = {}
    for p in corpus.train + corpus.val:
        if p.kind in MATCHING_KINDS:
            first_pair.setdefault(p.text, p)
    for text, p in sorted(first_pair.items()):
        rows.append((p, text, 1.0, 1.0))
        rows += [(p, n, 0.0, 1.0) for n in corpus.negatives.get(text, [])[:3]]
    b = cfg.batch_size
    batches = []
    for start in range(0, len(rows), b):
        chunk = rows[start : start + b]
        chunk += [(chunk[0][0], chunk[0][1], 0.0, 0.0)] * (b - len(chunk))  # padding rows weigh nothing for itm
        batches.append(make_batch(encoder, chunk, cfg, rng, **buckets))
    return batches


def scored(batch: dict[str, np.ndarray]) -> dict[str, float]:
    """How much of a batch each objective scores: labelled pieces (mlm, pooled_text), weighted rows (itm)."""
    out = {
        "pooled_text": float((batch["pooled_text_labels"] != IGNORE).sum()),
        "itm": float(batch["itm_weights"].sum()),
    }
    for name in ("mlm", "view_caption"):
        if f"{name}_labels" in batch:
            out[name] = float((batch[f"{name}_labels"] != IGNORE).sum())
    if "anchor_tokens" in batch:
        out["anchor"] = float(len(batch["anchor_tokens"]))
    return out


def evaluate_held_out(evaluate, params, batches: list[dict], objectives: Sequence[str]) -> dict[str, float]:
    """Each objective's loss and accuracy over all the held-out batches, each batch weighed by what the
    objective scores in it (a batch of prompts holds no matching row, and must not count as ITM's
    zeros), and `loss`, the sum of the trained objectives' losses."""
    sums: dict[str, float] = {}
    weight: dict[str, float] = {}
    for batch in batches:
        metrics = evaluate(params, batch)
        for name, n in scored(batch).items():
            weight[name] = weight.get(name, 0.0) + n
            for what in ("loss", "accuracy"):
                key = f"{name}_{what}"
                sums[key] = sums.get(key, 0.0) + float(metrics[key]) * n
    out = {key: total / max(weight[key.rsplit("_", 1)[0]], 1.0) for key, total in sums.items()}
    return {**out, "loss": sum(out[f"{name}_loss"] for name in objectives)}


class PretrainCheckpoints:
    """orbax checkpoints of params, optimizer state and the step under <out>/pretrain/checkpoints."""

    def __init__(self, folder: str):
        self.manager = ocp.CheckpointManager(
            os.path.abspath(folder),
            options=ocp.CheckpointManagerOptions(max_to_keep=2, enable_async_checkpointing=False),
        )

    def save(self, step: int, params, opt_state) -> None:
        args = ocp.args.Composite(
            params=ocp.args.StandardSave(params),
            opt_state=ocp.args.StandardSave(opt_state),
            meta=ocp.args.JsonSave({"step": step}),
        )
        self.manager.save(step, args=args, force=True)

    def restore(self, params, opt_state) -> tuple[Any, Any, int]:
        step = self.manager.latest_step()
        if step is None:
            raise PretrainError("--resume: the run holds no checkpoint yet; start it without --resume")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, (params, opt_state))
        out = self.manager.restore(
            step,
            args=ocp.args.Composite(
                params=ocp.args.StandardRestore(abstract[0]),
                opt_state=ocp.args.StandardRestore(abstract[1]),
                meta=ocp.args.JsonRestore(),
            ),
        )
        return out.params, out.opt_state, int(out.meta["step"])

    def close(self) -> None:
        self.manager.close()


def run_settings(cfg: PretrainConfig, corpus: str) -> dict[str, Any]:
    """What <out>/pretrain/config.json records: the config and the corpus's hash."""
    return {**dataclasses.asdict(cfg), "objectives": list(cfg.objectives), "corpus": corpus}


def _stored(run: str) -> dict[str, Any] | None:
    path = os.path.join(run, "config.json")
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return json.load(f)


def settings_changed(stored: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """The fields a resume may not change that differ."""
    return [k for k in now if k not in RESUMABLE and stored.get(k) != now[k]]


def finished_with(cfg: PretrainConfig, corpus: str) -> bool:
    """Whether cfg.out holds a finished run of these settings on this corpus (to reuse it)."""
    stored = _stored(os.path.join(cfg.out, "pretrain"))
    done = os.path.isfile(os.path.join(cfg.out, "model.safetensors"))
    return done and stored is not None and not settings_changed(stored, run_settings(cfg, corpus))


def _check_resume(run: str, cfg: PretrainConfig, corpus: str) -> None:
    stored = _stored(run)
    if stored is None:
        raise PretrainError(f"--resume: {run}/config.json is missing; {os.path.dirname(run)} holds no pretraining run")
    now = run_settings(cfg, corpus)
    changed = settings_changed(stored, now)
    if changed:
        detail = ", ".join(f"{k}: {stored.get(k)!r} -> {now[k]!r}" for k in changed)
        raise PretrainError(f"--resume: the run in {os.path.dirname(run)} was started with other settings ({detail})")


def corpus_key(pairs: Sequence[PretrainPair]) -> str:
    """A hash of the corpus's texts, kinds, groups and image bytes (a state's caption is hashed as its
    caption pair's text)."""
    import hashlib

    h = hashlib.sha256()
    for p in pairs:
        h.update(json.dumps([p.text, p.kind, p.group]).encode())
        h.update(np.asarray(p.image).tobytes())
    return h.hexdigest()[:16]


def pretrain_or_reuse(pairs: Sequence[PretrainPair], cfg: PretrainConfig) -> str:
    """pretrain_encoder(pairs, cfg), unless cfg.out already holds a finished run of the same settings on
    the same corpus, which is reused; any other content of cfg.out (an unfinished or different run) is
    replaced. For callers that own cfg.out (the demo, the experiment scripts); the CLI refuses instead."""
    if finished_with(cfg, corpus_key(pairs)):
        return cfg.out
    shutil.rmtree(cfg.out, ignore_errors=True)
    return pretrain_encoder(pairs, cfg)


def _metrics_rows(path: str, upto: int) -> list[dict]:
    """metrics.jsonl's rows up to a step (a cut last line, from a kill, is dropped)."""
    return [row for row in read_jsonl(path) if row["step"] <= upto]


def pretrain_encoder(pairs: Sequence[PretrainPair], cfg: PretrainConfig) -> str:
    """Pretrain cfg.encoder on the pairs and write cfg.out (see pretrain.py); returns the folder."""
    encoder = load_encoder(cfg.encoder, require_processor=True)
    spec = KINDS[encoder.kind]
    if spec.pretrain_model is None:
        with_heads = sorted(k for k, s in KINDS.items() if s.pretrain_model is not None)
        raise PretrainError(
            f"--encoder {cfg.encoder}: a {encoder.kind} encoder has no pretraining heads here yet (the families "
            f"with them: {', '.join(with_heads)})"
        )
    run = os.path.join(cfg.out, "pretrain")
    key = corpus_key(pairs)
    if cfg.resume:
        _check_resume(run, cfg, key)
    elif os.path.exists(os.path.join(run, "config.json")):
        raise PretrainError(f"--out {cfg.out} holds a pretraining run; continue it with --resume or pick another --out")
    elif os.path.isfile(cfg.out) or (os.path.isdir(cfg.out) and os.listdir(cfg.out)):
        raise PretrainError(f"--out {cfg.out} holds other files (not a pretraining run); name a new or empty folder")
    check_corpus(pairs, cfg)
    os.makedirs(run, exist_ok=True)
    write_json(
        os.path.join(run, "config.json"), {**dataclasses.asdict(cfg), "objectives": list(cfg.objectives), "corpus": key}
    )

    corpus = Corpus.split(pairs, cfg.val_fraction, cfg.seed)
    model = spec.pretrain_model(encoder.config)
    buckets = corpus_buckets(encoder, corpus)  # every batch padded alike: one compile of the step
    first = make_batch(
        encoder,
        draw_rows(corpus, cfg.batch_size, np.random.default_rng([cfg.seed, 0])),
        cfg,
        np.random.default_rng([cfg.seed, 0]),
        **buckets,
    )
    sample = {k: first[k] for k in first if k in spec.input_keys}
    params = init_params(encoder, model, sample, cfg.seed, **caption_length(first))
    tx = make_optimizer(cfg)
    opt_state = tx.init(params)
    step_fn, evaluate = make_step(model, spec, encoder.config, tx, cfg.objectives, encoder.embedding, cfg.anchor_weight)
    checkpoints = PretrainCheckpoints(os.path.join(run, "checkpoints"))
    start = 0
    if cfg.resume:
        params, opt_state, start = checkpoints.restore(params, opt_state)
    metrics_path = os.path.join(run, "metrics.jsonl")
    rows = _metrics_rows(metrics_path, start)
    val = validation_batches(encoder, corpus, cfg, buckets)
    tracker = open_tracker(cfg.logger, run, "pretrain", run_settings(cfg, key), rows)
    schedule = lr_schedule(cfg)
    bar = tqdm(total=cfg.steps, initial=start, disable=not cfg.progress, desc="pretrain")
    try:
        started, since = time.perf_counter(), start
        for step in range(start + 1, cfg.steps + 1):
            rng = np.random.default_rng([cfg.seed, 0, step])
            batch = make_batch(encoder, draw_rows(corpus, cfg.batch_size, rng), cfg, rng, **buckets)
            params, opt_state, metrics = step_fn(params, opt_state, batch)
            bar.update(1)
            if step % cfg.eval_every == 0 or step == cfg.steps:
                row = {
                    "step": step,
                    "lr": float(schedule(step - 1)),  # the rate this step was taken with
                    "train": {k: float(v) for k, v in metrics.items()},  # pulled to the host: steps done
                    "system": system_stats((time.perf_counter() - started) / (step - since)),
                    "val": evaluate_held_out(evaluate, params, val, cfg.objectives),
                }
                rows.append(row)
                bar.set_postfix(loss=f"{row['train']['loss']:.3f}")
                checkpoints.save(step, params, opt_state)
                write_text(metrics_path, "".join(json.dumps(r) + "\n" for r in rows))
                tracker.log_row(row)
                started, since = time.perf_counter(), step
    finally:
        bar.close()
        checkpoints.close()
        tracker.close()
    save_pretrained(encoder, model, params, cfg.out)
    plot_pretrain_curves(rows, os.path.join(run, "curves.png"))
    return cfg.out


def save_pretrained(encoder: Encoder, model: Any, params: dict, folder: str) -> None:
    """The encoder and its heads as transformers writes the model's class (ViltForMaskedLM: `vilt.*`
    + the heads; FlavaForPreTraining: `flava.*` + the heads, no image codebook: MIM is not trained)."""
    hf_config = {**(encoder.hf_config or {}), "architectures": [model.architecture], **model.saved_config}
    write_checkpoint(folder, jax.device_get(params), hf_config)
    encoder.processor.save_pretrained(folder)


def plot_pretrain_curves(rows: list[dict], path: str) -> None:
    """Each objective's train and held-out loss and accuracy against the step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    steps = [r["step"] for r in rows]
    for name in (n for n in OBJECTIVES if f"{n}_loss" in rows[-1]["train"]):
        for split, style in (("train", "-"), ("val", "--")):
            for ax, metric in zip(axes, ("loss", "accuracy"), strict=True):
                ax.plot(steps, [r[split][f"{name}_{metric}"] for r in rows], style, label=f"{name} {split}")
    for ax, metric in zip(axes, ("loss", "accuracy"), strict=True):
        ax.set_xlabel("step")
        ax.set_ylabel(metric)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path + ".tmp.png", dpi=110)
    plt.close(fig)
    os.replace(path + ".tmp.png", path)
