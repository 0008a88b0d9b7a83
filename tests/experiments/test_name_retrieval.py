"""experiments/name_retrieval.py: the leave-one-name-out retrieval finds what a linear code shares, and
nothing where there is none (a held-out name that leaked into the fit would be found there too)."""

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "experiments"))

from name_retrieval import NAMES, retrieval  # noqa: E402


def _tokens(shared: bool, n: int = 12, frames: int = 3, d: int = 40, seed: int = 0):
    rng = np.random.default_rng(seed)
    codes = rng.normal(size=(n, 8))  # one code per name
    to_state, to_option = rng.normal(size=(8, d)), rng.normal(size=(8, d))
    states = (codes @ to_state)[:, None] + 0.1 * rng.normal(size=(n, frames, d))
    if not shared:  # states that say nothing about their option
        states = rng.normal(size=(n, frames, d))
    options = codes @ to_option + 0.1 * rng.normal(size=(n, d))
    decoys = np.roll(options, 1, axis=0)  # each option's picture under another name's code
    return states, options, decoys


def test_a_shared_linear_code_is_found_for_every_held_out_name():
    found = retrieval(*_tokens(shared=True), ridge=1.0)
    assert found["retrieval"] == 1.0 and found["against the same image"] == 1.0


def test_unrelated_tokens_are_found_at_chance():
    runs = [retrieval(*_tokens(shared=False, seed=s), ridge=1.0) for s in range(5)]
    assert np.mean([r["retrieval"] for r in runs]) < 0.25  # chance 1/12; a leak would find them all
    assert 0.2 < np.mean([r["against the same image"] for r in runs]) < 0.8  # chance 1/2


def test_the_names_hold_the_held_out_places_and_no_duplicate():
    assert {"desk", "shelf"} <= set(NAMES) and len(set(NAMES)) == len(NAMES)


@pytest.mark.slow
def test_the_tiny_size_measures_both_arms(tmp_path, virtual_dataset_folder):
    pytest.importorskip("transformers")
    from test_tables import run_script

    result = run_script("name_retrieval", tmp_path, "--data", virtual_dataset_folder, "--out", str(tmp_path / "out"),
                        size="tiny")  # fmt: skip
    assert [r["encoder"] for r in result["rows"]] == ["random", "in-domain"]
    for r in result["rows"]:
        assert all(0.0 <= r[k] <= 1.0 for k in ("retrieval", "against the same image", "raw cosine"))
    assert result["setting"]["names"] == len(NAMES)
