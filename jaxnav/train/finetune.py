"""Fine-tuning: the encoder and the policy as one model, trained end to end from images and text.

    model, train, val = finetune_model(encoder, policy_config, [(dataset, train_ids, val_ids)], stats)
    fit(policy_config, train_config, train, val, run_dir, model=model)

Parameters are {"encoder": the HF-ported encoder's, "policy": the policy's}. Gradients reach the
encoder through the state tokens and through the option tokens (the keys of the scoring head). The
options are encoded either inside every step with gradient (`reencode_every=0`), or every N steps
without gradient and kept in the train state between (the paper re-encoded them once per epoch:
N = steps per epoch). Tokens are standardized by fixed statistics of the initial encoder's tokens, so
the policy starts from what a frozen run sees.

The encoder inputs of every state and option are prepared once (HF's processor) and held in host
memory: N_states x C x H x W float32 for the images. Each batch encodes rows x T states (padded steps
too), so that every step has one shape.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from jaxnav.encoders.families import KINDS
from jaxnav.errors import ArgumentError
from jaxnav.policy import Policy, PolicyConfig
from jaxnav.train import memory

ENCODER, POLICY = "encoder", "policy"


@dataclasses.dataclass(frozen=True)
class ImageEpisode:
    """A demonstration as rows of the run's input tables: its states and its vocabulary's options."""

    first_state: int  # row of state 0 in the state table; the others follow
    options: tuple[int, ...]  # rows in the option table, in vocabulary order
    labels: np.ndarray  # [T] int: option chosen at each step, K = EOS

    @property
    def num_steps(self) -> int:
        return len(self.labels)

    @property
    def num_options(self) -> int:
        return len(self.options)


class EncoderPolicy(nn.Module):
    """The encoder's tokens, standardized, into the policy: logits [B, T, K + 1]."""

    kind: str
    encoder_config: Any
    policy_config: PolicyConfig
    embedding: str
    dtype: Any = jnp.float32

    def setup(self):

        self.spec = KINDS[self.kind]
        self.encoder = self.spec.module(self.encoder_config, dtype=self.dtype, name=ENCODER)
        self.policy = Policy(self.policy_config, name=POLICY)

    def encode(self, inputs: dict[str, jax.Array], mean: jax.Array, std: jax.Array) -> jax.Array:
        """Encoder inputs [N, ...] -> standardized tokens [N, D] (float32)."""
        extra = {}
        if self.spec.samples_patches(self.encoder_config):  # without a dropout key, a fixed subset
            extra["patch_key"] = self.make_rng("dropout") if self.has_rng("dropout") else jax.random.key(0)
        tokens = self.spec.embeddings[self.embedding](self.encoder(**inputs, **extra)).astype(jnp.float32)
        return (tokens - mean) / std

    def __call__(self, batch: dict[str, jax.Array], model_state: dict[str, Any], train: bool = False) -> jax.Array:
        b, t = batch["step_mask"].shape
        mean, std = model_state["token_mean"], model_state["token_std"]
        states = self.encode(state_inputs(batch), mean, std).reshape(b, t, -1)
        table = model_state.get("option_tokens")
        if table is None:  # re-encoded with gradient, every step
            table = self.encode(model_state["option_inputs"], mean, std)
        options = table[batch["option_index"]]  # [B, K, D]
        k = options.shape[1]
        taken = jnp.take_along_axis(options, jnp.minimum(batch["labels"], k - 1)[..., None], axis=1)
        is_option = (batch["labels"] < k) & batch["step_mask"]
        actions = jnp.where(is_option[..., None], taken, 0.0)  # EOS and padding: zero, as pad_batch
        return self.policy(states, actions, options, batch["option_mask"], batch["step_mask"], train=train)


STATE_PREFIX = "state_"


def state_inputs(batch: dict[str, jax.Array]) -> dict[str, jax.Array]:
    return {k[len(STATE_PREFIX) :]: v for k, v in batch.items() if k.startswith(STATE_PREFIX)}


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity: it holds the host tables
class FinetuneModel:
    """What the train steps call for end-to-end training (the TokenPolicy interface)."""

    module: EncoderPolicy
    encoder_params: Any
    states: dict[str, np.ndarray]  # encoder inputs of every state [N_states, ...]
    options: dict[str, np.ndarray]  # encoder inputs of every option [N_options, ...]
    token_mean: np.ndarray  # [D]
    token_std: np.ndarray  # [D]
    reencode_every: int = 0  # 0: options encoded with gradient every step; N: every N steps, no gradient

    def init(self, batch: dict[str, np.ndarray], key: jax.Array):
        """The loaded encoder's parameters beside a fresh policy's."""
        policy = Policy(self.module.policy_config)
        d = self.token_mean.shape[0]
        b, t = batch["step_mask"].shape
        k = batch["option_mask"].shape[1]
        zeros = np.zeros((b, t, d), np.float32)
        policy_params = policy.init(
            key, zeros, zeros, np.zeros((b, k, d), np.float32), batch["option_mask"], batch["step_mask"]
        )["params"]
        encoder = jax.tree.map(lambda x: jnp.array(x, copy=True), self.encoder_params)  # the step donates its state
        return {ENCODER: encoder, POLICY: policy_params}

    def init_state(self, params) -> dict[str, Any]:
        state = {
            "option_inputs": {k: jnp.asarray(v) for k, v in self.options.items()},
            "token_mean": jnp.asarray(self.token_mean),
            "token_std": jnp.asarray(self.token_std),
            "reencodes": jnp.zeros((), jnp.int32),
        }
        if self.reencode_every:
            state["option_tokens"] = jnp.zeros((len(next(iter(self.options.values()))), len(self.token_mean)))
        return state

    def refresh(self, params, model_state: dict[str, Any], step: jax.Array) -> dict[str, Any]:
        """Every `reencode_every` steps (from step 0), the option tokens of the current encoder."""
        if not self.reencode_every:
            return {**model_state, "reencodes": model_state["reencodes"] + 1}

        def reencode(s):
            tokens = self.module.apply(
                {"params": params},
                s["option_inputs"],
                s["token_mean"],
                s["token_std"],
                method=EncoderPolicy.encode,
            )
            return {**s, "option_tokens": jax.lax.stop_gradient(tokens), "reencodes": s["reencodes"] + 1}

        return jax.lax.cond(step % self.reencode_every == 0, reencode, lambda s: s, model_state)

    def __call__(self, variables, batch, model_state, train: bool = False, rngs=None) -> jax.Array:
        return self.module.apply(variables, batch, model_state, train=train, rngs=rngs)

    def pad(self, episodes: Sequence[ImageEpisode], rows: int, steps: int, options: int) -> dict[str, np.ndarray]:
        """A host batch [rows, ...]: state inputs [rows * steps, ...] (padding repeats the first state),
        option_index / option_mask [rows, options], step_mask / labels [rows, steps]."""
        index = np.full((rows, steps), episodes[0].first_state)
        out = {
            "option_index": np.zeros((rows, options), np.int32),
            "option_mask": np.zeros((rows, options), bool),
            "step_mask": np.zeros((rows, steps), bool),
            "labels": np.zeros((rows, steps), np.int32),
        }
        for i, e in enumerate(episodes):
            n, m = e.num_steps, e.num_options
            index[i, :n] = e.first_state + np.arange(n)
            out["option_index"][i, :m] = e.options
            out["option_mask"][i, :m] = True
            out["step_mask"][i, :n] = True
            out["labels"][i, :n] = np.where(e.labels == m, options, e.labels)
        out.update({STATE_PREFIX + k: v[index.reshape(-1)] for k, v in self.states.items()})
        return out


def prepare_inputs(
    encoder: Any, images: Sequence[Any], texts: Sequence[str], text_length: int, batch_size: int = 64, progress=True
) -> dict[str, np.ndarray]:
    """HF's processor over (image loader, text) pairs -> encoder inputs [N, ...], text padded to text_length."""
    parts = []
    for start in tqdm(range(0, len(images), batch_size), disable=not progress, desc="prepare"):
        chunk = slice(start, start + batch_size)
        parts.append(encoder.preprocess([load() for load in images[chunk]], texts[chunk], (text_length,)))
    shapes = {k: {p[k].shape[1:] for p in parts} for k in parts[0]}
    mixed = {k: sorted(s) for k, s in shapes.items() if len(s) > 1}
    if mixed:
        raise ValueError(f"fine-tuning needs one image size after preprocessing; the inputs have shapes {mixed}")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def refuse_unfit_inputs(encoder: Any, image: Any, text: str, text_length: int, count: int) -> None:
    """An ArgumentError naming --finetune when the encoder inputs of `count` images (held in host memory
    for the whole run) would not fit in what the host has available, before any is loaded."""

    one = sum(v.nbytes for v in encoder.preprocess([image()], [text], (text_length,)).values())
    needed, available = one * count, memory.host_available_bytes()
    if needed > available:
        raise ArgumentError(
            f"--finetune: the encoder inputs of {count} images need {needed / 2**30:.2f} GiB of host memory "
            f"({one / 2**20:.2f} MiB each) but {available / 2**30:.2f} GiB is available; lower --max-episodes"
        )


def finetune_model(
    encoder: Any,
    policy_config: PolicyConfig,
    splits: Sequence[tuple[Any, Sequence[int], Sequence[int]]],
    stats: Any,
    reencode_every: int = 0,
    progress: bool = True,
) -> tuple[FinetuneModel, list[ImageEpisode], list[ImageEpisode]]:
    """(model, train, val) from (Dataset, train indices, val indices) triples and the token statistics
    (TokenStats of the initial encoder's tokens; None to feed raw tokens)."""
    if reencode_every < 0:
        raise ValueError(f"reencode_every must be >= 0 (0: with gradient every step), got {reencode_every}")
    option_items, state_items, texts, option_texts = [], [], [], []
    train, val = [], []
    for dataset, train_ids, val_ids in splits:
        rows = tuple(range(len(option_items), len(option_items) + len(dataset.options)))
        option_items += [o.image for o in dataset.options]
        option_texts += [o.description for o in dataset.options]
        for ids, out in ((train_ids, train), (val_ids, val)):
            for i in ids:
                e = dataset.episodes[i]
                first = len(state_items)
                state_items += [lambda e=e, t=t: e.image(t) for t in range(len(e.state_paths))]
                texts += [e.prompt] * len(e.state_paths)
                out.append(ImageEpisode(first, rows, np.asarray(e.actions, np.int32)))
    longest = max(len(ids) for ids in encoder.processor.tokenizer([*texts, *option_texts])["input_ids"])
    text_length = min(longest, encoder.config.max_position_embeddings)
    refuse_unfit_inputs(encoder, state_items[0], texts[0], text_length, len(state_items) + len(option_items))
    states = prepare_inputs(encoder, state_items, texts, text_length, progress=progress)
    options = prepare_inputs(encoder, option_items, option_texts, text_length, progress=progress)
    if {k: v.shape[1:] for k, v in states.items()} != {k: v.shape[1:] for k, v in options.items()}:
        raise ValueError("option and state images differ in size after preprocessing; fine-tuning needs one size")
    d = encoder.dim
    mean = stats.mean if stats is not None else np.zeros(d, np.float32)
    std = stats.std if stats is not None else np.ones(d, np.float32)
    dtype = jnp.dtype(policy_config.dtype)
    module = EncoderPolicy(encoder.kind, encoder.config, policy_config, encoder.embedding, dtype)
    model = FinetuneModel(module, encoder.params, states, options, mean, std, reencode_every)
    return model, train, val
