"""The token probe: its pair finder against a brute force over words, its ratios and linear probe
against hand computations, and a real encoder pair (the new recipe against the old) on state images."""

import itertools
import json
import re

import numpy as np
import pytest

from jaxnav.encoders.probe import format_probe, linear_probe_accuracy, pair_ratio, probe_tokens, prompt_pairs, spread

SCENE_LIKE = [
    "Go to the left hall.",
    "Go to the right hall.",
    "Go to the fridge.",
    "Go to the fridge, then go to the left hall.",
    "Go to the left hall, then go to the fridge.",
    "Go to the fridge, then go to the right hall.",
    "Go to the hall outside the lab.",
    "Go outside the office, but if the door is closed, go back to the start.",
]


def _brute_kind(a: str, b: str) -> str | None:
    wa, wb = (re.sub(r"[^a-z0-9' ]", " ", s.lower()).split() for s in (a, b))
    if wa == wb:
        return None
    if len(wa) == len(wb) and sum(x != y for x, y in zip(wa, wb, strict=True)) == 1:
        return "one_word"
    return "order" if sorted(wa) == sorted(wb) else None


def test_pairs_are_exactly_the_one_word_and_reordered_prompts():
    pairs = prompt_pairs(SCENE_LIKE + SCENE_LIKE[:2])  # duplicates do not pair with themselves
    found = {(a, b): k for k, ps in pairs.items() for a, b in ps}
    expected = {}
    for a, b in itertools.combinations(sorted(set(SCENE_LIKE)), 2):
        kind = _brute_kind(a, b)
        if kind:
            expected[(a, b)] = kind
    assert found == expected
    assert ("Go to the left hall.", "Go to the right hall.") in pairs["one_word"]
    assert ("Go to the fridge, then go to the left hall.", "Go to the left hall, then go to the fridge.") in pairs[
        "order"
    ]
    # Two words apart is neither kind.
    assert all("Go to the fridge." not in p for p in pairs["one_word"])


def test_ratio_and_spread_against_a_hand_computation():
    ta = np.array([[0.0, 0.0], [2.0, 0.0]])  # mean (1, 0): distances 1 and 1 -> spread 1
    tb = np.array([[0.0, 3.0], [2.0, 3.0]])  # the same spread, 3 away on every image
    assert spread(ta) == pytest.approx(1.0)
    assert pair_ratio(ta, tb) == pytest.approx(3.0)
    tc = np.array([[0.0, 0.0], [4.0, 0.0]])  # spread 2; pair distance |(0,0)-(0,0)|=0 and |(2,0)-(4,0)|=2
    assert pair_ratio(ta, tc) == pytest.approx(1.0 / 1.5)


def test_linear_probe_reads_a_prompt_direction_and_not_noise():
    rng = np.random.default_rng(0)
    views = 0.3 * rng.normal(size=(1, 20, 16))  # what the images do, shared by every prompt
    directions = rng.normal(size=(4, 1, 16))
    assert linear_probe_accuracy(views + directions) == 1.0
    noise = rng.normal(size=(4, 20, 16))  # nothing of the prompt: near chance (0.25)
    assert linear_probe_accuracy(noise) < 0.6
    with pytest.raises(ValueError, match="at least 2 prompts"):
        linear_probe_accuracy(noise[:1])


def test_report_means_per_kind_and_formats():
    rng = np.random.default_rng(1)
    tokens = {p: rng.normal(size=(6, 8)) for p in SCENE_LIKE}
    pairs = prompt_pairs(SCENE_LIKE)
    report = probe_tokens(tokens, pairs)
    for kind, ps in pairs.items():
        assert report.pair_ratio[kind] == pytest.approx(np.mean([pair_ratio(tokens[a], tokens[b]) for a, b in ps]))
    assert report.chance == pytest.approx(1 / len(SCENE_LIKE)) and report.images == 6
    json.dumps(report.to_dict())
    assert "one_word" in format_probe(report) and "linear probe" in format_probe(report)


@pytest.mark.slow
def test_the_chosen_recipe_holds_more_of_the_prompt_than_the_old_one(tmp_path):
    """On real office-real state images, a one-word pair and a reordered pair sit further apart (relative
    to the spread across views) with the default recipe than with the old one (word-level vocabulary,
    the patch projection drawn as an embedding table)."""
    pytest.importorskip("transformers")
    from jaxnav.data.episodes import collect
    from jaxnav.data.probe import probe_inputs
    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.probe import probe_encoder
    from jaxnav.encoders.random_init import Recipe, write_random_encoder
    from jaxnav.sim.tasks import builtin_scene_texts

    data = collect("office-real", 3, str(tmp_path / "real"), seed=0, progress=False)
    images, _ = probe_inputs(data, 6)
    pairs = {"one_word": [SCENE_LIKE[:2]], "order": [tuple(SCENE_LIKE[3:5])]}
    prompts = [p for ps in pairs.values() for pair in ps for p in pair]
    old = Recipe(tokenizer="words", embedding_std="unit", patch_std="table", max_positions=40)
    ratios = {}
    for name, recipe in (("old", old), ("new", Recipe())):
        folder = write_random_encoder("vilt-tiny", str(tmp_path / name), 0, builtin_scene_texts(), recipe)
        ratios[name] = probe_encoder(load_encoder(folder, require_processor=True), images, prompts, pairs).pair_ratio
    for kind in pairs:
        assert ratios["new"][kind] > 3 * ratios["old"][kind], ratios
