"""In-domain pretraining of a ViLT or FLAVA encoder on a robot's own image-text pairs, self-supervised only.

    pairs = [PretrainPair(image, "Go to the left hall.", "state", group="ep3"), ...]   # jaxnav.data builds them
    folder = pretrain_encoder(pairs, PretrainConfig(encoder="random:vilt-small", out="encoders/office"))
    load_encoder(folder)          # or transformers.ViltForMaskedLM / FlavaForPreTraining.from_pretrained(folder)

No demonstration labels are used: the objectives see only which image came with which text. Each is the
family's own (pretrain_heads): ViLT's `ViltForMaskedLM` / `ViltForImageAndTextRetrieval` heads, FLAVA's
`FlavaForPreTraining` heads.
- `mlm`: masked language modelling, whole words masked (text_objectives): ViLT predicts them from the
  text rows of its last hidden state, FLAVA from the text rows of its multimodal encoder (HF's MMM text).
- `itm`: image-text matching on the pairs whose text describes the image (waypoint sentences,
  captions): half the rows get a hard negative (one word or the clause order changed, or another
  waypoint's sentence), scored by ViLT's `rank_output` on the pooled token or FLAVA's `itm_head`.
  A prompt does not describe the state image it came with, so prompt pairs take no part in it.
- `pooled_text`: every text piece rebuilt from the token alone (pretrain_heads.PooledTextHead), since
  the policy sees nothing else of the encoder.
- `view_caption` (not on by default; simulated data only): the token of a state image and its prompt
  rebuilds the caption of that moment (what the camera saw: jaxnav.sim.captions), so the token keeps
  the view beside the prompt. A caption fed as text can be copied without the image; this one cannot.
- `anchor`: the token of every unmasked row stays near the token the starting
  encoder gives the same (image, text), as feature distillation keeps a fine-tuned network near what it
  knew: the squared distance over the batch's spread of starting tokens, times `anchor_weight`. The other
  objectives may then move the token only as far as the prompt needs, and what it held of the view,
  which drove the policy before any pretraining, stays. Its accuracy is the fraction of rows whose token
  is nearest its own starting token among the batch's.

Each step runs one forward over 2B rows: B masked texts for `mlm`, then the same B images with their
texts unmasked (or a negative) for `pooled_text` and `itm`; without `mlm`, only the B unmasked rows (half
the compute); `anchor` adds one forward of the starting encoder over those B rows, on the host's side
of the step (make_batch), so its targets are plain inputs. Step s draws its batch from
numpy's Generator seeded with (seed, s), so a resumed run takes the batches an uninterrupted one would.
Layout of `out`: the transformers folder (config.json, model.safetensors with the heads, tokenizer and
image-processor files) and `pretrain/` (config.json, metrics.jsonl, curves.png, orbax checkpoints).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxnav.encoders.encoder import TEXT_BUCKETS, Encoder, pad_text, text_bucket
from jaxnav.encoders.text_objectives import IGNORE, hard_negatives, whole_word_mask
from jaxnav.errors import ArgumentError, JaxnavError
from jaxnav.tracking import Logger, check_logger

OBJECTIVES = ("mlm", "itm", "pooled_text", "view_caption", "anchor")
# view_caption is left out since it needs captions, which a ROS bag lacks.
DEFAULT_OBJECTIVES = ("mlm", "itm", "pooled_text", "anchor")
MATCHING_KINDS = ("option", "caption")  # pairs whose text describes their image


class PretrainError(JaxnavError):
    """A corpus, encoder or setting pretraining cannot use; the message names it."""


class PretrainArgumentError(PretrainError, ArgumentError):
    """A pretraining flag or field out of its range (the command exits 2)."""


@dataclasses.dataclass(frozen=True)
class PretrainPair:
    image: Any  # a PIL image
    text: str
    kind: str  # "state" (a prompt), "option" (a waypoint sentence) or "caption"
    group: str = ""  # pairs of one group (an episode) fall on the same side of the held-out split
    caption: str = ""  # a state pair's caption of the moment (what the image shows), where the data has one


@dataclasses.dataclass(frozen=True)
class PretrainConfig:
    encoder: str = "random:vilt-small"  # random:<preset>, a save_pretrained folder or a hub id (ViLT or FLAVA)
    out: str = "encoders/pretrained"  # the folder to write (transformers' layout, plus pretrain/)
    objectives: tuple[str, ...] = DEFAULT_OBJECTIVES  # any of mlm, itm, pooled_text, view_caption, anchor
    steps: int = 200  # optimizer steps
    batch_size: int = 16  # pairs a step (each run unmasked, and masked too when mlm is trained)
    lr: float = 1e-3  # peak learning rate: linear warmup, then cosine to lr / 10
    warmup: int = 20  # warmup steps
    weight_decay: float = 0.01  # AdamW's
    anchor_weight: float = 1.0  # the anchor objective's weight (its loss is a distance over the tokens' spread)
    mask_prob: float = 0.15  # whole-word masking probability
    val_fraction: float = 0.1  # groups held out for the metrics
    eval_every: int = 50  # steps between held-out metrics (and checkpoints)
    seed: int = 0  # batches, masks, negatives, head init and split
    resume: bool = False  # continue the run in `out` from its newest checkpoint
    progress: bool = True  # a progress bar
    logger: Logger = "none"  # also mirror metrics.jsonl to "tensorboard" or "wandb" (jaxnav.tracking)

    def __post_init__(self):
        check_logger(self.logger)
        object.__setattr__(self, "objectives", tuple(self.objectives))  # a list from YAML or JSON too
        unknown = sorted(set(self.objectives) - set(OBJECTIVES))
        if unknown or not self.objectives:
            raise PretrainArgumentError(f"--objectives: {unknown or 'none given'}; choose from {list(OBJECTIVES)}")
        ints = {"steps": 1, "batch_size": 2, "warmup": 0, "eval_every": 1, "seed": 0}
        for name, low in ints.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise PretrainArgumentError(f"--{name.replace('_', '-')} must be an integer >= {low}, got {value!r}")
        ranges = {"lr": (0, 1), "mask_prob": (0, 1), "val_fraction": (0, 0.9), "anchor_weight": (0, 1e6)}
        for name, (low, high) in ranges.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high) or (name != "val_fraction" and value == 0):
                raise PretrainArgumentError(f"--{name.replace('_', '-')} must be in ({low}, {high}], got {value!r}")
        if self.warmup >= self.steps:
            raise PretrainArgumentError(f"--warmup ({self.warmup}) must be below --steps ({self.steps})")


# ---- batches -------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Corpus:
    """The pairs split by group, with each matching pair's negative texts."""

    train: list[PretrainPair]
    val: list[PretrainPair]
    negatives: dict[str, list[str]]  # text of a matching pair -> its negative texts

    @classmethod
    def split(cls, pairs: Sequence[PretrainPair], val_fraction: float, seed: int) -> Corpus:
        groups = sorted({p.group for p in pairs})
        rng = np.random.default_rng([seed, 1])
        groups = [g for g in groups if g]  # group "" (the waypoints) is always trained on
        held = set(rng.permutation(groups)[: int(round(val_fraction * len(groups)))]) if len(groups) > 1 else set()
        matching = sorted({p.text for p in pairs if p.kind in MATCHING_KINDS})
        negatives = {t: sorted(set(hard_negatives(t, matching)) | (set(matching) - {t})) for t in matching}
        train = [p for p in pairs if p.group not in held]
        return cls(train, [p for p in pairs if p.group in held], negatives)


def check_corpus(pairs: Sequence[PretrainPair], cfg: PretrainConfig) -> None:
    texts = [p for p in pairs if p.text.strip()]
    if len(texts) < cfg.batch_size:
        raise PretrainError(
            f"the corpus has {len(texts)} image-text pairs with text, fewer than --batch-size {cfg.batch_size}"
        )
    if "itm" in cfg.objectives and len({p.text for p in pairs if p.kind in MATCHING_KINDS}) < 2:
        raise PretrainError(
            "objective itm needs at least 2 distinct waypoint sentences or captions in the corpus; "
            "drop it with --objectives mlm,pooled_text"
        )
    if "view_caption" in cfg.objectives and not any(p.kind == "state" and p.caption.strip() for p in pairs):
        raise PretrainError(
            "objective view_caption needs state images with captions (a simulated collection); "
            "this corpus has none: drop it from --objectives"
        )


def draw_rows(corpus: Corpus, batch: int, rng: np.random.Generator) -> list[tuple[PretrainPair, str, float, float]]:
    """`batch` rows (pair, text fed unmasked, itm label, itm weight): a quarter matching pairs (when the
    corpus has any), half of those with a negative text."""
    matching = [p for p in corpus.train if p.kind in MATCHING_KINDS]
    n_match = batch // 4 if matching else 0
    rows = []
    for p in (corpus.train[i] for i in rng.integers(0, len(corpus.train), batch - n_match)):
        rows.append((p, p.text, 0.0, 0.0))
    for p in (matching[i] for i in rng.integers(0, len(matching), n_match)):
        negative = rng.random() < 0.5 and corpus.negatives.get(p.text)
        text = corpus.negatives[p.text][rng.integers(len(corpus.negatives[p.text]))] if negative else p.text
        rows.append((p, text, 0.0 if negative else 1.0, 1.0))
    return rows


@functools.lru_cache(maxsize=8)
def piece_tables(tokenizer: Any, vocab_size: int) -> tuple[np.ndarray, np.ndarray]:
    """[V] bool tables: which piece ids continue a word ("##..."), and which are special tokens."""
    vocab = tokenizer.convert_ids_to_tokens(list(range(vocab_size)))
    is_continuation = np.array([bool(v) and v.startswith("##") for v in vocab])
    special = np.zeros(vocab_size, bool)
    special[[i for i in tokenizer.all_special_ids if i < vocab_size]] = True
    return is_continuation, special


def longest_bucket(encoder: Encoder, texts: Sequence[str]) -> tuple[int, ...]:
    """(L,): the text bucket that holds the longest of `texts` [pieces]. Given as a run's only bucket, it
    pads every batch alike, so the step compiles once per run rather than once per batch's own bucket."""
    positions = encoder.config.max_position_embeddings
    tok = encoder.processor.tokenizer
    pieces = tok(sorted(set(texts)) or [""], truncation=True, max_length=positions)["input_ids"]
    return (text_bucket(max(len(p) for p in pieces), positions),)


def corpus_buckets(encoder: Encoder, corpus: Corpus) -> dict[str, tuple[int, ...]]:
    """make_batch's text_buckets and caption_buckets for a whole run: the bucket of the corpus's longest
    text (a negative included) and of its longest state caption."""
    pairs = corpus.train + corpus.val
    texts = [p.text for p in pairs] + [n for ns in corpus.negatives.values() for n in ns]
    captions = [p.caption for p in pairs if p.kind == "state"]
    return {"text_buckets": longest_bucket(encoder, texts), "caption_buckets": longest_bucket(encoder, captions)}


def make_batch(
    encoder: Encoder,
    rows,
    cfg: PretrainConfig,
    rng: np.random.Generator,
    text_buckets: Sequence[int] = TEXT_BUCKETS,
    caption_buckets: Sequence[int] = TEXT_BUCKETS,
) -> dict[str, np.ndarray]:
    """The model inputs and each objective's targets: 2B rows (the B texts masked, then unmasked or a
    negative) when `mlm` is trained, else the B unmasked rows alone (and no mlm_labels). Texts and
    captions are padded to the smallest of their buckets that holds the batch's longest."""
    b, masked = len(rows), "mlm" in cfg.objectives
    images = [r[0].image for r in rows] * (2 if masked else 1)
    texts = ([r[0].text for r in rows] if masked else []) + [r[1] for r in rows]
    arrays = encoder.preprocess(images, texts, text_buckets=text_buckets)
    ids = np.asarray(arrays["input_ids"])
    targets = {}
    if masked:
        tok = encoder.processor.tokenizer
        is_continuation, special = piece_tables(tok, encoder.config.vocab_size)
        masked_ids, targets["mlm_labels"] = whole_word_mask(
            ids[:b], arrays["attention_mask"][:b], is_continuation, special, tok.mask_token_id, rng, cfg.mask_prob
        )
        arrays["input_ids"] = np.concatenate([masked_ids, ids[b:]])
    rebuild = np.where((arrays["attention_mask"][-b:] > 0) & (np.arange(ids.shape[1]) > 0), ids[-b:], IGNORE)
    if "view_caption" in cfg.objectives:
        targets["view_caption_labels"] = caption_labels(encoder, [r[0] for r in rows], caption_buckets)
    if "anchor" in cfg.objectives:
        targets["anchor_tokens"] = starting_tokens(encoder, {k: v[-b:] for k, v in arrays.items()})
    return {
        **arrays,
        **targets,
        "pooled_text_labels": rebuild,
        "itm_labels": np.array([r[2] for r in rows], np.float32),
        "itm_weights": np.array([r[3] for r in rows], np.float32),
    }


def starting_tokens(encoder: Encoder, arrays: dict[str, np.ndarray]) -> np.ndarray:
    """[B, d] the tokens `encoder` (the run's starting weights, never updated) gives these model inputs:
    the anchor objective's targets, the same embedding the policy's tokens are."""
    return np.asarray(encoder.embed_inputs(arrays), np.float32)


def caption_labels(
    encoder: Encoder, pairs: Sequence[PretrainPair], buckets: Sequence[int] = TEXT_BUCKETS
) -> np.ndarray:
    """[B, L] the caption pieces each state pair's token must rebuild (IGNORE for [CLS], padding and the
    rows with no caption: options, captions fed as text, states without one); L is the smallest of
    `buckets` that holds the longest, so a step compiles once per bucket."""
    texts = [p.caption if p.kind == "state" else "" for p in pairs]
    tok = encoder.processor.tokenizer
    positions = encoder.config.max_position_embeddings
    out = tok(texts, return_tensors="np", padding="longest", truncation=True, max_length=positions)
    arrays = {k: np.asarray(out[k]) for k in ("input_ids", "attention_mask")}
    length = text_bucket(arrays["input_ids"].shape[1], positions, buckets)
    ids, mask = pad_text(arrays, length, encoder.processor).values()
    keep = (mask > 0) & (np.arange(length) > 0) & np.array([bool(t.strip()) for t in texts])[:, None]
    return np.where(keep, ids, IGNORE)


# ---- the objectives and the step -----------------------------------------------------------------


def token_loss(logits: jax.Array, labels: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Mean cross-entropy and accuracy over the pieces whose label is not IGNORE ([B, T, V], [B, T])."""
    valid = labels != IGNORE
    safe = jnp.where(valid, labels, 0)
    nll = optax.softmax_cross_entropy_with_integer_labels(logits, safe)
    n = jnp.maximum(valid.sum(), 1)
    correct = (jnp.argmax(logits, -1) == safe) & valid
    return jnp.sum(nll * valid) / n, correct.sum() / n


def matching_loss(logits: jax.Array, labels: jax.Array, weights: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Weighted mean binary cross-entropy and accuracy of ITM logits [B]."""
    n = jnp.maximum(weights.sum(), 1)
    bce = optax.sigmoid_binary_cross_entropy(logits, labels)
    correct = ((logits > 0) == (labels > 0.5)) * weights
    return jnp.sum(bce * weights) / n, correct.sum() / n


def anchor_loss(tokens: jax.Array, anchors: jax.Array, weight: float) -> tuple[jax.Array, jax.Array]:
    """`weight` times the tokens' summed squared distance to their anchors over the anchors' summed
    squared distance to their mean ([B, d] each: scale-free, 1 when a token strays as far as the batch
    spreads), and the fraction of rows whose nearest anchor is their own (a tie counts)."""
    spread = jnp.sum((anchors - anchors.mean(0)) ** 2)
    loss = weight * jnp.sum((tokens - anchors) ** 2) / jnp.maximum(spread, 1e-12)
    distances = jnp.sum((tokens[:, None] - anchors[None]) ** 2, -1)  # [B, B]: row i's token to anchor j
    return loss, jnp.mean(jnp.diagonal(distances) <= distances.min(-1))


def objective_losses(
    out: dict[str, Any], batch: dict[str, Any], b: int, anchor_weight: float = 1.0
) -> dict[str, tuple[jax.Array, jax.Array]]:
    """name -> (loss, accuracy) of every objective the batch holds targets for, from the model's outputs
    (make_batch's layout: the last B rows are the unmasked ones; mlm's are the first B when present;
    out["token"]: the policy's token of every row, for the anchor)."""
    losses = {
        "pooled_text": token_loss(out["pooled_text_logits"][-b:], batch["pooled_text_labels"]),
        "itm": matching_loss(out["itm_logits"][-b:], batch["itm_labels"], batch["itm_weights"]),
    }
    if "mlm_labels" in batch:
        losses["mlm"] = token_loss(out["mlm_logits"][:b], batch["mlm_labels"])
    if "view_caption_labels" in batch:
        losses["view_caption"] = token_loss(out["view_caption_logits"][-b:], batch["view_caption_labels"])
    if "anchor_tokens" in batch:
        losses["anchor"] = anchor_loss(out["token"][-b:], batch["anchor_tokens"], anchor_weight)
    return losses


def caption_length(batch: dict[str, Any]) -> dict[str, int]:
    """The model's caption_length argument for a batch: {} unless view_caption is trained."""
    labels = batch.get("view_caption_labels")
    return {} if labels is None else {"caption_length": labels.shape[1]}


def make_step(
    model: Any,
    spec: Any,
    config: Any,
    tx: optax.GradientTransformation,
    objectives: Sequence[str],
    embedding: str | None = None,
    anchor_weight: float = 1.0,
):
    """The jitted pure step (params, opt_state, batch) -> (params, opt_state, metrics), and the
    jitted metrics of a batch without an update. `spec`: the encoder family (its inputs and its
    embeddings: `embedding` names the policy's token, the family's default when None)."""
    embed = spec.embeddings[embedding or spec.default_embedding]

    def loss_fn(params, batch):
        inputs = spec.prepare(config, {k: batch[k] for k in spec.input_keys if k in batch}, None)
        out = model.apply({"params": params}, **inputs, **caption_length(batch))
        out = {**out, "token": embed(out)}
        losses = objective_losses(out, batch, batch["itm_labels"].shape[0], anchor_weight)
        metrics = {f"{k}_loss": v[0] for k, v in losses.items()} | {f"{k}_accuracy": v[1] for k, v in losses.items()}
        return sum(losses[k][0] for k in objectives), metrics

    def step(params, opt_state, batch):
        (loss, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, batch)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, {**metrics, "loss": loss}

    def evaluate(params, batch):
        loss, metrics = loss_fn(params, batch)
        return {**metrics, "loss": loss}

    return jax.jit(step, donate_argnums=(0, 1)), jax.jit(evaluate)


def lr_schedule(cfg: PretrainConfig) -> optax.Schedule:
    """Linear warmup to cfg.lr, then cosine to cfg.lr / 10 at cfg.steps."""
    return optax.warmup_cosine_decay_schedule(0.0, cfg.lr, cfg.warmup, cfg.steps, cfg.lr / 10)


def make_optimizer(cfg: PretrainConfig) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(1.0), optax.adamw(lr_schedule(cfg), weight_decay=cfg.weight_decay))
