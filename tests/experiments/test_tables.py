"""The paper-table scripts at their tiny --quick sizes, into a temporary results folder."""

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("transformers")

EXPERIMENTS = os.path.join(os.path.dirname(__file__), "..", "..", "experiments")


def run_script(name: str, tmp_path, *args: str, size: str = "quick") -> dict:
    env = {**os.environ, "JAXNAV_RESULTS": str(tmp_path / "results"), "JAXNAV_CACHE": str(tmp_path / "cache")}
    subprocess.run(
        [sys.executable, os.path.join(EXPERIMENTS, f"{name}.py"), f"--{size}", *args],
        cwd=EXPERIMENTS,
        env=env,
        check=True,
        capture_output=True,
    )
    assert (tmp_path / "results" / f"{name}_{size}.md").is_file()
    return json.load(open(tmp_path / "results" / f"{name}_{size}.json"))


def test_table5_counts_equal_transformers_and_the_estimate_where_it_is_exact(tmp_path):
    rows = {r["module"]: r for r in run_script("table5_parameters", tmp_path)["rows"]}
    for encoder in ("ViLT", "FLAVA"):
        assert rows[encoder]["ours"] == rows[encoder]["transformers"]  # our port has HF's parameters, no more
    d = 64
    for n in (1, 2):  # a block is 12 d^2 plus its biases and LayerNorms (13 d): the estimate leaves those out
        assert rows[f"GPT, {n} layers"]["ours"] == n * (12 * d * d + 13 * d)
    assert rows["attention-score head"]["ours"] == 2 * d * d + 2 * d


def test_table3_memory_grows_with_fine_tuning(tmp_path, virtual_dataset_folder):
    args = ("--data", virtual_dataset_folder, "--out", str(tmp_path))
    rows = run_script("table3_memory", tmp_path, *args, size="tiny")["rows"]
    assert [(r["encoder"], r["finetuned"], r["dtype"]) for r in rows] == [
        ("ViLT", False, "float32"),
        ("ViLT", True, "float32"),
    ]
    for r in rows:
        assert r["total"] == r["arguments"] + r["outputs"] + r["temporaries"] - r["aliased"] > 0
    frozen, tuned = rows
    assert tuned["parameters"] > 10 * frozen["parameters"] and tuned["total"] > frozen["total"]
