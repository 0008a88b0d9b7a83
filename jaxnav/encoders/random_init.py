"""Random-init encoders of named sizes, written as folders that `transformers` itself loads.

    folder = write_random_encoder("vilt-small", "out/vilt-small", seed=0)
    enc = load_encoder("random:vilt-small")      # the same, cached under ~/.cache/jaxnav (or $JAXNAV_CACHE)

Nothing can be downloaded here, so a random encoder brings its own tokenizer. What it builds is a
`Recipe`, chosen with the token probe (`experiments/token_probe.py`; the policy reads the prompt back
from one pooled token, so the token must move with the prompt's words at least as much as with the view):
- a character vocabulary: every word is spelled out piece by piece, so "left" and "right" enter the
  model as different sequences, and no corpus is needed (the "words" recipe trains a WordPiece
  vocabulary on texts the caller passes);
- every dense kernel N(0, 1/fan_in) and the patch projection N(0, (gain^2)/fan_in) over its
  C x p x p inputs, so image patches enter at the scale of the text embeddings (gain 0.5); drawn as
  an embedding table (N(0, 1)), as the first recipe did, the patches were ~55x the text and the
  pooled token barely moved with the prompt;
- embedding tables and the free token / position arrays N(0, 1), biases 0, LayerNorms (1, 0).
HF's own init (normal, std 0.02) makes the residual stream so small against the LayerNorms that the
pooled output is nearly the same for every input.
The cache folder's name holds `Recipe.key`, so a changed recipe or corpus never reuses a stale folder.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import string
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import traverse_util

from jaxnav.encoders.checkpoint import write_checkpoint
from jaxnav.encoders.families import KINDS, init_params

SPECIAL_TOKENS = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"]

# Words a navigation prompt is likely to use beyond the built-in scenes' own.
BASE_WORDS = """
a an the to go drive move turn stop wait then and or but if else otherwise when while until there here is are
be not no yes of in on at into onto out outside inside from by near next behind front back left right
forward backward straight ahead around through past along toward towards up down first second third last
again once twice room office lab kitchen hall hallway corridor door doors window wall floor desk table chair
sofa bed shelf rack fridge sink bin box cone cones person people robot charger station elevator stairs exit
entrance start home goal position place spot corner end side middle center facing face open closed red
green blue yellow pink orange purple black white grey gray brown small big large one two three four five
this that these those it its me you please find reach visit return come stay with without
""".split()


def _tower(hidden: int, layers: int, heads: int, **extra: Any) -> dict[str, Any]:
    return dict(
        hidden_size=hidden, num_hidden_layers=layers, num_attention_heads=heads, intermediate_size=4 * hidden, **extra
    )


# HF config fields per preset; "base" is HF's default config (and its 30522-row vocabulary).
PRESETS: dict[str, tuple[str, dict[str, Any]]] = {
    "vilt-tiny": ("vilt", _tower(64, 2, 4, image_size=224, patch_size=32)),
    "vilt-small": ("vilt", _tower(192, 3, 3, image_size=224, patch_size=32)),
    "vilt-base": ("vilt", {}),
    "flava-tiny": ("flava", {"tower": _tower(64, 2, 4), "image": dict(image_size=224, patch_size=32), "mm_layers": 1}),
    "flava-small": (
        "flava",
        {"tower": _tower(192, 3, 3), "image": dict(image_size=224, patch_size=32), "mm_layers": 2},
    ),
    "flava-base": ("flava", {}),
}


@dataclasses.dataclass(frozen=True)
class Recipe:
    """How a random encoder is built: its tokenizer and the init of each kind of weight. The default
    was chosen with the token probe (`experiments/token_probe.py`, results in
    `experiments/results/token_probe_quick.md`): the one that keeps one-word and word-order prompt pairs
    furthest apart relative to how far the view moves the token."""

    tokenizer: str = "chars"  # "chars": one WordPiece piece per character; "words": WordPiece trained on texts
    embedding_std: str = "unit"  # token/position/type tables and free arrays: "unit" N(0, 1), "fan_out" N(0, 1/d)
    kernel_std: str = "fan_in"  # dense kernels: "fan_in" N(0, 1/fan_in), "hf" N(0, 0.02^2)
    patch_std: str = "fan_in"  # the patch projection (torch layout [d, C, p, p]): "fan_in", or "table" as tables
    image_gain: float = 0.5  # the patch projection's std as a multiple of 1/sqrt(fan_in) (with "fan_in")
    max_positions: int = 256  # text positions; characters need more than words (the longest prompt ~150)

    def __post_init__(self):
        choices = {
            "tokenizer": TOKENIZERS,
            "embedding_std": ("unit", "fan_out"),
            "kernel_std": ("fan_in", "hf"),
            "patch_std": ("fan_in", "table"),
        }
        for field, allowed in choices.items():
            if getattr(self, field) not in allowed:
                raise ValueError(f"Recipe.{field} must be one of {list(allowed)}, got {getattr(self, field)!r}")
        if not (math.isfinite(self.image_gain) and self.image_gain > 0):
            raise ValueError(f"Recipe.image_gain must be a positive number, got {self.image_gain}")
        if self.max_positions < 8:
            raise ValueError(f"Recipe.max_positions must be at least 8, got {self.max_positions}")

    def key(self, texts: Sequence[str] | None) -> str:
        """A short hash of what decides the folder's contents: the recipe, its version and the corpus."""
        corpus = sorted(texts) if self.tokenizer == "words" and texts is not None else []
        blob = json.dumps([RECIPE_VERSION, dataclasses.asdict(self), corpus]).encode()
        return hashlib.sha256(blob).hexdigest()[:12]


TOKENIZERS = ("chars", "words")
RECIPE_VERSION = 2  # bump when the same recipe would build different weights or files


def _alphabet() -> list[str]:
    return sorted(set(string.printable.lower()) - set(string.whitespace))


def char_wordpiece():
    """A lower-casing BERT WordPiece `tokenizers.Tokenizer` whose pieces are single characters (a word's
    first character, then ##-continuations), so every word is spelled out and none is [UNK]."""
    from tokenizers import Tokenizer, models

    alphabet = _alphabet()
    pieces = [*SPECIAL_TOKENS, *alphabet, *(f"##{c}" for c in alphabet)]
    tok = Tokenizer(models.WordPiece({p: i for i, p in enumerate(pieces)}, unk_token="[UNK]"))
    return _bert_pipeline(tok)


def train_wordpiece(texts: list[str], vocab_size: int = 2000):
    """A lower-casing BERT WordPiece `tokenizers.Tokenizer` trained on texts + BASE_WORDS."""
    from tokenizers import Tokenizer, models, trainers

    tok = Tokenizer(models.WordPiece(unk_token="[UNK]"))
    trainer = trainers.WordPieceTrainer(
        vocab_size=vocab_size, min_frequency=1, special_tokens=SPECIAL_TOKENS, initial_alphabet=_alphabet()
    )
    tok = _bert_pipeline(tok, post=False)
    # Repeating each text makes every one of its words frequent enough to become a whole token.
    tok.train_from_iterator([*texts * 3, " ".join(BASE_WORDS)] * 2, trainer)
    return _bert_pipeline(tok)


def _bert_pipeline(tok, post: bool = True):
    """BERT's normalizer and pre-tokenizer, and (with `post`) its [CLS] ... [SEP] template."""
    from tokenizers import normalizers, pre_tokenizers, processors

    tok.normalizer = normalizers.BertNormalizer(lowercase=True)
    tok.pre_tokenizer = pre_tokenizers.BertPreTokenizer()
    if post:
        cls, sep = tok.token_to_id("[CLS]"), tok.token_to_id("[SEP]")
        tok.post_processor = processors.TemplateProcessing(
            single="[CLS] $A [SEP]", pair="[CLS] $A [SEP] $B:1 [SEP]:1", special_tokens=[("[CLS]", cls), ("[SEP]", sep)]
        )
    return tok


def _hf_config(preset: str, vocab_size: int, max_positions: int = 40):
    """A transformers config object for a preset (its family builds it)."""
    kind, fields = PRESETS[preset]
    return KINDS[kind].random_config(fields, vocab_size, max_positions)


def informative_params(params: Any, key: jax.Array, recipe: Recipe = Recipe()) -> Any:
    """Redraw a parameter tree with the recipe's init; each leaf gets its own key. Biases and mask
    tokens 0, LayerNorms (1, 0), FLAVA's contrastive temperature log(1 / 0.07) as HF (and CLIP) set it."""
    flat = traverse_util.flatten_dict(params)
    out = {}
    for i, (path, value) in enumerate(sorted(flat.items())):
        leaf, shape = path[-1], np.shape(value)
        k = jax.random.fold_in(key, i)
        if leaf == "kernel":
            std = 0.02 if recipe.kernel_std == "hf" else 1 / math.sqrt(math.prod(shape[:-1]))
            out[path] = jax.random.normal(k, shape) * std
        elif leaf == "bias" or leaf == "mask_token":
            out[path] = jnp.zeros(shape)
        elif leaf == "scale":
            out[path] = jnp.ones(shape)
        elif leaf == "logit_scale":
            out[path] = jnp.full(shape, math.log(1 / 0.07))
        elif leaf == "weight" and recipe.patch_std == "fan_in":  # a conv kept in torch's [d, C, p, p] layout
            out[path] = jax.random.normal(k, shape) * recipe.image_gain / math.sqrt(math.prod(shape[1:]))
        else:  # embedding tables and free token / position arrays: [..., d]
            std = 1 / math.sqrt(shape[-1]) if recipe.embedding_std == "fan_out" else 1.0
            out[path] = jax.random.normal(k, shape) * std
    return traverse_util.unflatten_dict(out)


def make_tokenizer(recipe: Recipe, texts: Sequence[str] | None = None):
    """HF's fast BERT tokenizer for a recipe; "words" trains on `texts` (required) + BASE_WORDS."""
    from transformers import BertTokenizerFast

    if recipe.tokenizer == "words" and not texts:
        raise ValueError("Recipe(tokenizer='words') needs the texts to train its WordPiece vocabulary on")
    backend = char_wordpiece() if recipe.tokenizer == "chars" else train_wordpiece(list(texts))
    return BertTokenizerFast(
        tokenizer_object=backend,
        unk_token="[UNK]",
        pad_token="[PAD]",
        cls_token="[CLS]",
        sep_token="[SEP]",
        mask_token="[MASK]",
        do_lower_case=True,
        model_max_length=recipe.max_positions,
    )


def write_random_encoder(
    preset: str, folder: str, seed: int = 0, texts: Sequence[str] | None = None, recipe: Recipe = Recipe()
) -> str:
    """Write a random-init encoder of a preset as a save_pretrained folder (config, safetensors weights,
    tokenizer and image-processor files); returns the folder. Written beside it and renamed into place.
    `texts` is the corpus of a "words" tokenizer (the default "chars" one needs none)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown encoder preset {preset!r}; choose from {sorted(PRESETS)}")
    import shutil


    kind = PRESETS[preset][0]
    tokenizer = make_tokenizer(recipe, texts)
    hf_config = _hf_config(preset, len(tokenizer), recipe.max_positions)
    if len(tokenizer) > KINDS[kind].vocab_size(hf_config):
        raise ValueError(f"the tokenizer has {len(tokenizer)} tokens, more than the preset's vocabulary")
    config = KINDS[kind].config_from_hf(hf_config.to_dict())
    abstract = jax.eval_shape(lambda: init_params(kind, config))
    params = informative_params(abstract, jax.random.key(seed), recipe)

    tmp = f"{folder.rstrip('/')}.partial{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    write_checkpoint(tmp, params, hf_config.to_diff_dict())
    KINDS[kind].random_processor(config, tokenizer).save_pretrained(tmp)
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)
    return folder


def cache_root() -> str:
    return os.environ.get("JAXNAV_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "jaxnav")


def parse_random_spec(spec: str) -> tuple[str, int]:
    """'random:vilt-small' -> ('vilt-small', 0); 'random:vilt-small:3' -> ('vilt-small', 3)."""
    parts = spec.split(":")
    if parts[0] != "random" or len(parts) not in (2, 3) or parts[1] not in PRESETS:
        raise ValueError(
            f"a random encoder is 'random:<preset>[:<seed>]' with a preset in {sorted(PRESETS)}, got {spec!r}"
        )
    try:
        seed = int(parts[2]) if len(parts) == 3 else 0
    except ValueError as e:
        raise ValueError(f"the seed of {spec!r} must be an integer") from e
    return parts[1], seed


def random_encoder_folder(spec: str, recipe: Recipe = Recipe(), texts: Sequence[str] | None = None) -> str:
    """The folder of a 'random:<preset>[:<seed>]' encoder, written into the cache the first time. The
    folder's name holds the recipe's key, so a changed recipe (or corpus) never reuses a stale folder."""
    preset, seed = parse_random_spec(spec)
    folder = os.path.join(cache_root(), "encoders", f"{preset}-seed{seed}-{recipe.key(texts)}")
    if not os.path.isfile(os.path.join(folder, "model.safetensors")):
        os.makedirs(os.path.dirname(folder), exist_ok=True)
        write_random_encoder(preset, folder, seed, texts, recipe)
    return folder
