"""The paper-table scripts at their tiny --quick sizes, into a temporary results folder."""

import argparse
import dataclasses
import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("transformers")

EXPERIMENTS = os.path.join(os.path.dirname(__file__), "..", "..", "experiments")


def run_script(name: str, tmp_path, *args: str, size: str = "quick", result: str = "") -> dict:
    """Run experiments/<name>.py at `size`: the JSON it wrote (<name>_<size><result>.json)."""
    env = {**os.environ, "JAXNAV_RESULTS": str(tmp_path / "results"), "JAXNAV_CACHE": str(tmp_path / "cache")}
    subprocess.run(
        [sys.executable, os.path.join(EXPERIMENTS, f"{name}.py"), f"--{size}", *args],
        cwd=EXPERIMENTS,
        env=env,
        check=True,
        capture_output=True,
    )
    assert (tmp_path / "results" / f"{name}_{size}{result}.md").is_file()
    return json.load(open(tmp_path / "results" / f"{name}_{size}{result}.json"))


@pytest.mark.slow
def test_table5_counts_equal_transformers_and_the_estimate_where_it_is_exact(tmp_path):
    rows = {r["module"]: r for r in run_script("table5_parameters", tmp_path)["rows"]}
    for encoder in ("ViLT", "FLAVA"):
        assert rows[encoder]["ours"] == rows[encoder]["transformers"]  # our port has HF's parameters, no more
    d = 64
    for n in (1, 2):  # a block is 12 d^2 plus its biases and LayerNorms (13 d): the estimate leaves those out
        assert rows[f"GPT, {n} layers"]["ours"] == n * (12 * d * d + 13 * d)
    assert rows["attention-score head"]["ours"] == 2 * d * d + 2 * d


@pytest.mark.slow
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


def run_tiny(name: str, tmp_path, *args: str) -> dict:
    """A script at its --tiny size, one worker, into tmp_path: the results it wrote."""
    return run_script(name, tmp_path, "--workers", "1", "--out", str(tmp_path / "out"), *args, size="tiny")


def accuracy(x) -> bool:
    return x is None or 0.0 <= x <= 1.0


def pretrained_on(folder, start: str, data, episodes: int | None = None, steps: int = 3) -> bool:
    """Whether `folder` holds a finished pretraining (`steps` steps: the tiny sizes pretrain 3) of `start` on
    the pairs of data's first `episodes` episodes (None: all) and its waypoints."""
    import dataclasses

    from jaxnav.data.episodes import read_dataset
    from jaxnav.data.pretrain_corpus import pretrain_pairs
    from jaxnav.encoders.pretrain_run import corpus_key

    ds = read_dataset(str(data))
    ds = dataclasses.replace(ds, episodes=ds.episodes[:episodes] if episodes else ds.episodes)
    stored = json.load(open(os.path.join(folder, "pretrain", "config.json")))
    rows = [json.loads(line) for line in open(os.path.join(folder, "pretrain", "metrics.jsonl"))]
    finished = os.path.isfile(os.path.join(folder, "model.safetensors")) and rows[-1]["step"] == steps
    return finished and stored["encoder"] == start and stored["corpus"] == corpus_key(pretrain_pairs([ds]))


def run_encoder(run) -> str:
    return json.load(open(os.path.join(run, "config.json")))["run"]["encoder"]


@pytest.mark.slow
def test_table1_trains_and_drives_each_depth(tmp_path):
    result = run_tiny("table1_encoders_layers", tmp_path)
    assert [(r["encoder"], r["layers"]) for r in result["rows"]] == [
        ("ViLT", 1),
        ("ViLT", 2),
        ("ViLT, in-domain", 1),
        ("ViLT, in-domain", 2),
    ]
    for r in result["rows"]:
        assert all(accuracy(r[k]) for k in ("train_step_accuracy", "val_step_accuracy", "success_rate"))
        assert sum(t["episodes"] for t in r["by_template"].values()) == result["setting"]["closed_loop_episodes"]
    assert "random-init encoders (tiny)" in result["setting"]["differs from the paper"]
    out = tmp_path / "out"
    for name in ("ViLT", "ViLT-in-domain"):
        for layers in (1, 2):  # each row's policy really has its depth
            config = json.load(open(out / f"{name}-{layers}" / "config.json"))
            assert config["policy_config"]["n_layers"] == layers
    assert run_encoder(out / "ViLT-1") == "random:vilt-tiny"
    assert run_encoder(out / "ViLT-in-domain-1") == str(out / "encoder-ViLT-in-domain")
    assert pretrained_on(out / "encoder-ViLT-in-domain", "random:vilt-tiny", out / "data" / "office-real", 4)


@pytest.mark.slow
def test_table2_starts_the_pretrained_arm_from_the_virtual_run(tmp_path):
    result = run_tiny("table2_sim_to_real", tmp_path)
    assert [r["arm"] for r in result["rows"]] == ["office-real alone", "virtual, then real"]
    assert all(accuracy(r["success_rate"]) and accuracy(r["val_step_accuracy"]) for r in result["rows"])
    assert (tmp_path / "results" / "table2_sim_to_real_tiny.png").stat().st_size > 0
    config = json.load(open(tmp_path / "out" / "virtual-real" / "config.json"))
    assert config["run"]["command"]["init_from"].endswith("virtual")
    assert set(result["val_step_accuracy"]) == {"office-real alone", "virtual, then real"}


@pytest.mark.slow
def test_table4_scores_every_head(tmp_path):
    result = run_tiny("table4_heads", tmp_path)
    heads = ["attention", "cosine (raw)", "cosine (learned temperature)"]
    expected = [(e, h) for e in ("random", "in-domain") for h in heads]
    assert [(r["encoder"], r["head"]) for r in result["rows"]] == expected
    out, encoder = tmp_path / "out", tmp_path / "out" / "encoder-office-virtual-in-domain"
    assert pretrained_on(encoder, "random:vilt-tiny", out / "data" / "office-virtual")
    assert run_encoder(out / "office-virtual-in-domain-attention-1-seed0") == str(encoder)
    assert all(accuracy(r["success_rate"]) and accuracy(r["val_step_accuracy"]) for r in result["rows"])


@pytest.mark.slow
def test_data_scaling_trains_on_the_first_n_episodes(tmp_path):
    result = run_tiny("data_scaling", tmp_path)
    assert [(r["encoder"], r["episodes"]) for r in result["rows"]] == [
        ("random", 2),
        ("in-domain", 2),
        ("random", 4),
        ("in-domain", 4),
    ]
    assert [r["train_episodes"] for r in result["rows"]] == [2, 2, 3, 3]  # an 80/20 split of 2 and of 4 episodes
    out = tmp_path / "out"
    for n in (2, 4):  # each size's encoder is pretrained on its own n episodes, no more
        assert pretrained_on(out / f"encoder-in-domain-{n}", "random:vilt-tiny", out / "data" / "office-real", n)
        assert run_encoder(out / f"run-in-domain-{n}") == str(out / f"encoder-in-domain-{n}")
    assert all(accuracy(r["success_rate"]) and accuracy(r["unconditional_success"]) for r in result["rows"])


@pytest.mark.slow
def test_latency_times_both_variants_at_every_history(tmp_path):
    result = run_script("latency", tmp_path, "--out", str(tmp_path / "out"))
    rows = result["rows"]
    for layers in (1, 2):
        compressed = {r["history"] for r in rows if r["layers"] == layers and r["variant"] == "compressed"}
        full = {r["history"] for r in rows if r["layers"] == layers and r["variant"] == "full multimodal"}
        assert compressed == {1, 4} and full == {1, 2}
    assert all(r["ms"] > 0 for r in rows) and set(result["full_ms_per_pair"]) == {"1", "2"}


@pytest.mark.slow
def test_dynamic_vocabulary_drives_every_variant_with_every_head(tmp_path):
    result = run_tiny("dynamic_vocabulary", tmp_path)
    heads = {r["head"] for r in result["rows"]}
    variants = {r["variant"] for r in result["rows"]}
    arms = {r["encoder"] for r in result["rows"]}
    assert len(result["rows"]) == len(arms) * len(heads) * len(variants) and len(heads) == 3
    assert arms == {"random", "in-domain"}
    out = tmp_path / "out"
    assert pretrained_on(out / "encoder-in-domain", "random:vilt-tiny", out / "data" / "office-real", 6)
    # Every head also trained on the size's renamed copy; pretraining saw only office-real.
    for run in os.listdir(out / "runs"):
        data = json.load(open(out / "runs" / run / "config.json"))["run"]["data"]
        assert [os.path.basename(d["path"]) for d in data] == ["office-real", "renamed_0"], run
    assert result["setting"]["renamed copies"] == {"copies": 1, "episodes": 2}
    # The tiny size drives the shifts of the quick table, less two of the three distractor counts.
    assert variants == {"base", "new waypoint", "removed waypoint", "shuffled", "paraphrased", "distractors +3"}
    assert all(r["expert_success_rate"] == 1.0 for r in result["rows"])  # every variant is drivable
    for arm in arms:
        by_head = {r["head"]: r["order_invariance_max_abs"] for r in result["rows"] if r["encoder"] == arm}
        assert by_head["attention"] < 1e-4 and by_head["fixed classes (MLP)"] > 1e-3  # only the fixed head sees order


@pytest.mark.slow
def test_token_probe_measures_each_recipe_and_drives_one(tmp_path):
    out = tmp_path / "out"
    args = ("--closed-loop", "--data", str(out / "probe"), "--train-data", str(out / "train"))
    result = run_script("token_probe", tmp_path, *args, size="tiny")
    assert [r["variant"] for r in result["results"]] == ["words, unit tables, patch as a table (the old default)",
                                                         "chars, unit tables, fan_in patch x0.5"]  # fmt: skip
    for r in result["results"]:
        assert set(r["mean_std"]) == {"one_word", "order", "reference", "linear"}
        assert all(v[0] > 0 for v in r["mean_std"].values())
    old, new = (r["mean_std"]["reference"][0] for r in result["results"])
    assert new > old  # the default keeps the reference pairs further apart
    (loop,) = result["closed_loop"]
    assert all(0 <= m <= 1 for m, _ in loop["mean_std"].values())


@pytest.mark.slow
def test_pretrain_in_domain_probes_both_arms(tmp_path):
    # The closed-loop arm trains and drives as token_probe's does (tested above); the probe is what is new.
    out = tmp_path / "out"
    args = ("--data", str(out / "data"), "--out", str(out), "--no-closed-loop", "--steps", "2", "--lr", "0.001")
    result = run_script("pretrain_in_domain", tmp_path, *args, size="tiny", result="_steps2_lr0.001_probe")
    assert result["steps"] == 2 and result["lr"] == 0.001
    assert not (tmp_path / "results" / "pretrain_in_domain_tiny.json").exists()
    (run,) = result["runs"]
    for arm in ("random", "pretrained"):
        assert run[arm]["one_word"] > 0 and run[arm]["order"] > 0 and 0 <= run[arm]["linear"] <= 1
    assert set(result["gain"]) == {"one_word", "order"} and run["pretrain_s"] > 0
    # Kept where a closed-loop run of the same setting finds it (and reuses it).
    kept = out / "pretrain_in_domain_tiny_steps2_lr0.001" / "pretrained-0"
    assert pretrained_on(kept, "random:vilt-tiny:0", out / "data", steps=2)
    # The random arm, the same for every setting, is kept once per size and reused while its inputs match.
    sys.path.insert(0, EXPERIMENTS)
    from common import experiment_size
    from pretrain_in_domain import Size, random_arm

    from jaxnav.data.episodes import read_dataset

    _, tiny = experiment_size("pretrain_in_domain", Size, argparse.Namespace(size="tiny"))
    folder, dataset = str(out / "random-tiny"), read_dataset(str(out / "data"))
    cached = out / "random-tiny" / "seed-0.json"
    written = cached.stat().st_mtime_ns
    assert random_arm(0, dataset, tiny, False, folder) == run["random"] and cached.stat().st_mtime_ns == written
    fewer = random_arm(0, dataset, dataclasses.replace(tiny, probe_images=4), False, folder)  # measured again
    assert fewer != run["random"] and json.load(open(cached))["arm"] == fewer


@pytest.mark.slow
def test_gpu_check_dry_run_measures_every_section_on_the_cpu(tmp_path, virtual_dataset_folder):
    env = {**os.environ, "JAXNAV_RESULTS": str(tmp_path / "results"), "JAXNAV_CACHE": str(tmp_path / "cache")}
    script = os.path.join(EXPERIMENTS, "gpu_check.py")
    args = ["--dry-run", "--data", virtual_dataset_folder, "--work", str(tmp_path / "work")]
    subprocess.run([sys.executable, script, *args], cwd=EXPERIMENTS, env=env, check=True, capture_output=True)
    results = json.load(open(tmp_path / "results" / "gpu_check_dry_run.json"))
    assert results["dry_run"] and set(results["seconds"]) == {"devices", "parity", "latency", "train_step", "finetune"}
    assert results["devices"]["devices"][0].startswith("cpu:0")
    for kind in ("vilt", "flava"):  # against transformers: the CPU port agrees to float rounding
        errors = results["parity"][kind]["max_abs_error"]
        assert 0 <= errors["highest"] < 1e-4 and errors["default"] < 1e-4, (kind, errors)
    assert 0 < results["latency"]["median_s"] < 60
    rows = {(r["finetuned"], r["dtype"]): r for r in results["train_step"]["rows"]}
    assert set(rows) == {(f, d) for f in (False, True) for d in ("float32", "bfloat16")}
    assert all(r["step_ms"] > 0 and r["device"] == "cpu: cpu" for r in rows.values())
    assert rows[True, "float32"]["memory_mib"] > rows[False, "float32"]["memory_mib"]  # the encoder's state too
    assert [r["finetuned"] for r in results["train_step"]["table3"]] == [False, True]
    tuned = results["finetune"]
    assert len(tuned["cpu"]) == len(tuned["accelerator"]) == 3
    assert tuned["equal_within_tolerance"] and tuned["max_relative_difference"] <= tuned["tolerance"]
    md = open(tmp_path / "results" / "gpu_check_dry_run.md").read()
    assert "dry run" in md and "max abs error" in md and "Fine-tuning" in md
    with pytest.raises(subprocess.CalledProcessError) as refused:  # the real run needs an accelerator
        subprocess.run([sys.executable, script], cwd=EXPERIMENTS, env=env, check=True, capture_output=True, text=True)
    assert "no accelerator is visible to JAX; run with --dry-run" in refused.value.stderr
