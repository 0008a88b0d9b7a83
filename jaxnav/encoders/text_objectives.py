"""Text side of pretraining: whole-word masks and hard negatives. NumPy only; every draw takes a Generator.

    ids, labels = whole_word_mask(input_ids, attention_mask, is_continuation, mask_id, rng)
    negatives = hard_negatives("Go to the fridge, then go to the left hall.", known_texts)

Whole-word masking (BERT's and ViLT's): a word is a first piece and its "##" continuations; each word
is chosen with probability `p` (at least one per text), and every piece of a chosen word is replaced by
[MASK] (80%), a random piece (10%) or kept (10%), as HF's DataCollatorForWholeWordMask does. Labels are
-100 everywhere else.

Hard negatives are what the policy confuses: a text one word away (left/right, open/closed, another
waypoint's name) or the same words in another order ("A, then B" against "B, then A").
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from jaxnav.encoders.probe import prompt_pairs

IGNORE = -100
SWAPS = {"left": "right", "right": "left", "open": "closed", "closed": "open", "first": "last", "last": "first"}


def word_starts(input_ids: np.ndarray, attention_mask: np.ndarray, is_continuation: np.ndarray, special: np.ndarray):
    """[B, T] word index of each piece (-1 for special and padding pieces)."""
    real = (attention_mask > 0) & ~special[input_ids]
    starts = real & ~is_continuation[input_ids]
    words = np.cumsum(starts, axis=1) - 1
    return np.where(real, words, -1)


def whole_word_mask(
    input_ids: np.ndarray,  # [B, T]
    attention_mask: np.ndarray,  # [B, T]
    is_continuation: np.ndarray,  # [V] bool: piece id -> starts with "##"
    special: np.ndarray,  # [V] bool: [CLS], [SEP], [PAD], ...
    mask_id: int,
    rng: np.random.Generator,
    p: float = 0.15,
) -> tuple[np.ndarray, np.ndarray]:
    """(masked input_ids, labels) [B, T]; see the module docstring."""
    words = word_starts(input_ids, attention_mask, is_continuation, special)
    ids, labels = input_ids.copy(), np.full_like(input_ids, IGNORE)
    vocab = len(is_continuation)
    for b in range(len(ids)):
        n = int(words[b].max()) + 1
        if n <= 0:
            continue
        chosen = rng.random(n) < p
        chosen[rng.integers(n)] = True  # at least one word a text
        rows = np.flatnonzero((words[b] >= 0) & chosen[np.maximum(words[b], 0)])
        labels[b, rows] = input_ids[b, rows]
        how = rng.random(len(rows))
        ids[b, rows[how < 0.8]] = mask_id
        randoms = rows[(how >= 0.8) & (how < 0.9)]
        ids[b, randoms] = rng.integers(0, vocab, len(randoms))
    return ids, labels


def _tokens(text: str) -> list[str]:
    return re.findall(r"\w+|[^\w\s]", text)


def _join(tokens: Sequence[str]) -> str:
    return re.sub(r" ([^\w\s])", r"\1", " ".join(tokens))


def swapped_clauses(text: str) -> str | None:
    """'Go to A, then go to B.' -> 'Go to B, then go to A.' (None when the text has no ', then ')."""
    body, end = (text[:-1], text[-1]) if text.endswith(".") else (text, "")
    parts = body.split(", then ")
    if len(parts) != 2:
        return None
    first, second = parts
    if not (first.lower().startswith("go to ") and second.lower().startswith("go to ")):
        return None
    return f"{first[:6]}{second[6:]}, then {second[:6]}{first[6:]}{end}"


def hard_negatives(text: str, known: Sequence[str] = ()) -> list[str]:
    """Texts that differ from `text` by one swapped word (SWAPS), by clause order, or that are a known
    text (a scene's) one word or one reordering away; sorted, distinct, never `text` itself."""

    out = set()
    tokens = _tokens(text)
    for i, tok in enumerate(tokens):
        if tok.lower() in SWAPS:
            swap = SWAPS[tok.lower()]
            out.add(_join([*tokens[:i], swap.capitalize() if tok[0].isupper() else swap, *tokens[i + 1 :]]))
    swapped = swapped_clauses(text)
    if swapped:
        out.add(swapped)
    for pairs in prompt_pairs([text, *known]).values():
        out.update(b if a == text else a for a, b in pairs if text in (a, b))
    out.discard(text)
    return sorted(out)
