"""The token probe: how much of the prompt an encoder's single token holds, measured before any policy.

    pairs = prompt_pairs(prompts)                    # one word apart, or the same words in another order
    report = probe_encoder(encoder, images, prompts, pairs)
    report.pair_ratio["one_word"], report.linear_accuracy

A policy reads the prompt back from the token alone, so two prompts that ask for different things
("Go to the left hall." / "Go to the right hall.") must give tokens that differ by more than the
same prompt's tokens differ across camera frames. For a pair (a, b) on the same images i:

    ratio = mean_i |t(a, i) - t(b, i)|  /  spread,   spread = (s(a) + s(b)) / 2,
    s(p) = sqrt(mean_i |t(p, i) - mean_j t(p, j)|^2)      (RMS distance from the prompt's mean token)

A ratio of 0.1 means a prompt's word moves the token a tenth as far as the view does. The linear probe
asks the complementary question over all prompts at once: a ridge classifier on the standardized
tokens of half the images, scored on the other half (chance is 1 / number of prompts).

Texts only: the prompts come from the caller (a dataset's or a scene's tasks); nothing here knows a scene.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

PAIR_KINDS = ("one_word", "order")


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z0-9']+", text.lower())


def prompt_pairs(prompts: Sequence[str]) -> dict[str, list[tuple[str, str]]]:
    """Pairs of distinct prompts that differ by exactly one word in the same place ("one_word"), or hold
    the same words in another order ("order"); punctuation and case are ignored. Sorted, deterministic."""
    unique = sorted(set(prompts))
    words = {p: _words(p) for p in unique}
    pairs: dict[str, list[tuple[str, str]]] = {k: [] for k in PAIR_KINDS}
    for i, a in enumerate(unique):
        for b in unique[i + 1 :]:
            wa, wb = words[a], words[b]
            if len(wa) == len(wb) and sum(x != y for x, y in zip(wa, wb, strict=True)) == 1:
                pairs["one_word"].append((a, b))
            elif wa != wb and sorted(wa) == sorted(wb):
                pairs["order"].append((a, b))
    return pairs


@dataclasses.dataclass(frozen=True)
class ProbeReport:
    """What the probe measured; `pair_ratio` holds the mean ratio per pair kind (NaN when none)."""

    images: int
    prompts: int
    pair_ratio: dict[str, float]  # kind -> mean ratio over its pairs
    pairs: dict[str, list[dict[str, Any]]]  # kind -> [{"a", "b", "ratio"}]
    linear_accuracy: float  # held-out accuracy of the ridge probe over `prompts` classes
    chance: float

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def spread(tokens: np.ndarray) -> float:
    """tokens [N, d] of one prompt over N images -> RMS distance from their mean."""
    return float(np.sqrt(np.mean(np.sum((tokens - tokens.mean(0)) ** 2, axis=-1))))


def pair_ratio(ta: np.ndarray, tb: np.ndarray) -> float:
    """ta, tb [N, d]: two prompts' tokens on the same N images -> mean pair distance over mean spread."""
    distance = float(np.mean(np.linalg.norm(ta - tb, axis=-1)))
    return distance / max(0.5 * (spread(ta) + spread(tb)), 1e-12)


def linear_probe_accuracy(tokens: np.ndarray, ridge: float = 1e-2) -> float:
    """tokens [P, N, d] (P prompts on the same N images) -> accuracy on the images N//2.. of a ridge
    classifier (one-hot least squares) fitted on images ..N//2, tokens standardized with the fit half's
    statistics."""
    p, n, d = tokens.shape
    if p < 2 or n < 2:
        raise ValueError(f"the linear probe needs at least 2 prompts and 2 images, got {p} and {n}")
    fit, test = tokens[:, : n // 2].reshape(-1, d), tokens[:, n // 2 :].reshape(-1, d)
    labels_fit = np.repeat(np.arange(p), n // 2)
    labels_test = np.repeat(np.arange(p), n - n // 2)
    mean, std = fit.mean(0), fit.std(0) + 1e-6
    x = np.concatenate([(fit - mean) / std, np.ones((len(fit), 1))], axis=1)
    y = np.eye(p)[labels_fit]
    w = np.linalg.solve(x.T @ x + ridge * len(fit) * np.eye(d + 1), x.T @ y)
    xt = np.concatenate([(test - mean) / std, np.ones((len(test), 1))], axis=1)
    return float(np.mean(np.argmax(xt @ w, axis=1) == labels_test))


def probe_tokens(tokens: dict[str, np.ndarray], pairs: dict[str, list[tuple[str, str]]]) -> ProbeReport:
    """tokens: prompt -> [N, d] on the same N images (every prompt of `pairs` among them)."""
    prompts = sorted(tokens)
    n = len(next(iter(tokens.values())))
    measured = {
        kind: [{"a": a, "b": b, "ratio": pair_ratio(tokens[a], tokens[b])} for a, b in kind_pairs]
        for kind, kind_pairs in pairs.items()
    }
    means = {k: float(np.mean([m["ratio"] for m in v])) if v else float("nan") for k, v in measured.items()}
    accuracy = linear_probe_accuracy(np.stack([tokens[p] for p in prompts]))
    return ProbeReport(n, len(prompts), means, measured, accuracy, 1.0 / len(prompts))


def embed_grid(encoder: Any, images: Sequence[Any], prompts: Sequence[str], batch_size: int = 32) -> dict:
    """Every prompt on every image through `encoder.embed` -> prompt -> tokens [N, d] (numpy, float64).
    Batches hold one prompt on a run of images, padded to `batch_size` so the forward compiles once."""
    out = {}
    for prompt in prompts:
        rows = []
        for start in range(0, len(images), batch_size):
            chunk = list(images[start : start + batch_size])
            pad = batch_size - len(chunk)
            tokens = np.asarray(encoder.embed(chunk + chunk[:1] * pad, [prompt] * batch_size), np.float64)
            rows.append(tokens[: len(chunk)])
        out[prompt] = np.concatenate(rows)
    return out


def probe_encoder(
    encoder: Any,
    images: Sequence[Any],
    prompts: Sequence[str],
    pairs: dict[str, list[tuple[str, str]]] | None = None,
    batch_size: int = 32,
) -> ProbeReport:
    """The probe of an `Encoder` on PIL images x prompts (pairs default to `prompt_pairs(prompts)`)."""
    prompts = sorted(set(prompts))
    if len(images) < 2:
        raise ValueError(f"the token probe needs at least 2 images, got {len(images)}")
    pairs = prompt_pairs(prompts) if pairs is None else pairs
    return probe_tokens(embed_grid(encoder, images, prompts, min(batch_size, len(images))), pairs)


def format_probe(report: ProbeReport) -> str:
    """A few lines for a terminal: each pair kind's mean ratio and count, and the linear probe."""
    lines = [
        f"  {kind}: {report.pair_ratio[kind]:.3f} (token distance over the spread across views, "
        f"{len(report.pairs[kind])} pairs)"
        for kind in report.pairs
    ]
    lines.append(
        f"  linear probe: {report.linear_accuracy:.3f} held-out accuracy over {report.prompts} prompts "
        f"(chance {report.chance:.3f}), {report.images} images"
    )
    return "\n".join(lines)
