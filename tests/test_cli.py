"""The command line as a user runs it: subprocesses in a temporary folder."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("transformers")


def jaxnav(*args, cwd, check=True, **kw):
    env = {**os.environ, "JAXNAV_CACHE": str(cwd / "cache"), **kw.pop("env", {})}
    proc = subprocess.run(
        [sys.executable, "-m", "jaxnav.cli", *args], cwd=cwd, env=env, capture_output=True, text=True, **kw
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"jaxnav {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


TRAIN = [
    "train",
    "--data",
    "data",
    "--encoder",
    "random:vilt-tiny",
    "--epochs",
    "30",
    "--warmup",
    "2",
    "--layers",
    "1",
    "--d-model",
    "32",
    "--batch-size",
    "2",
    "--checkpoint-every",
    "5",
]


def _rows(run):
    """metrics.jsonl's rows without their timings (which differ between runs)."""
    with open(run / "metrics.jsonl") as f:
        return [{k: v for k, v in json.loads(line).items() if k != "system"} for line in f]


def _subcommands(parser) -> dict:
    """{command path: its options' strings}, for every (nested) subcommand of an argparse parser."""
    import argparse

    out = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out[name] = sorted(s for a in sub._actions for s in a.option_strings)
                out |= {f"{name} {k}": v for k, v in _subcommands(sub).items()}
    return out


def test_a_command_built_alone_has_the_flags_of_the_whole_parser_and_collect_imports_no_jax():
    from jaxnav.cli import build_parser, command_of

    whole = _subcommands(build_parser())
    for path in whole:
        command = path.split()[0]
        assert command_of(["--debug", *path.split(), "--x", "1"]) == command
        assert _subcommands(build_parser(command))[path] == whole[path], path
    assert sum(len(v) for v in _subcommands(build_parser("")).values()) < sum(len(v) for v in whole.values())
    code = (
        "import sys\n"
        "from jaxnav.cli import build_parser\n"
        "args = build_parser('collect').parse_args(['collect', '--episodes', '2', '--out', 'x'])\n"
        "heavy = sorted(m for m in ('jax', 'torch', 'transformers') if m in sys.modules)\n"
        "assert not heavy and args.episodes == 2, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
def test_collect_encode_train_kill_resume_and_eval(tmp_path):
    jaxnav("collect", "--scene", "office-virtual", "--episodes", "5", "--out", "data", cwd=tmp_path)
    out = jaxnav("encode", "--data", "data", "--encoder", "random:vilt-tiny", cwd=tmp_path).stdout
    assert "2 options" in out and os.listdir(tmp_path / "data" / "tokens")
    jaxnav(*TRAIN, "--out", "straight", cwd=tmp_path)

    env = {**os.environ, "JAXNAV_CACHE": str(tmp_path / "cache")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxnav.cli", *TRAIN, "--out", "killed"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    last = tmp_path / "killed" / "last"
    deadline = time.time() + 300
    while time.time() < deadline and not (last.is_dir() and any(n.isdigit() for n in os.listdir(last))):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL  # killed mid-run, not finished
    steps = sorted(int(n) for n in os.listdir(last) if n.isdigit())
    assert steps and steps[-1] < 60
    jaxnav(*TRAIN, "--out", "killed", "--resume", cwd=tmp_path)
    assert _rows(tmp_path / "killed") == _rows(tmp_path / "straight")
    assert [r["epoch"] for r in _rows(tmp_path / "killed")] == list(range(30))

    memory = (tmp_path / "killed" / "memory.json").stat().st_mtime_ns
    refused = jaxnav(*TRAIN, "--out", "killed", "--resume", "--layers", "2", cwd=tmp_path, check=False)
    assert refused.returncode != 0 and "policy_config.n_layers: 1 -> 2" in refused.stderr
    again = jaxnav(*TRAIN, "--out", "killed", cwd=tmp_path, check=False)
    assert again.returncode != 0 and "already holds a run" in again.stderr
    assert (tmp_path / "killed" / "memory.json").stat().st_mtime_ns == memory  # refused before any compile

    ev = jaxnav(
        "eval",
        "--run",
        "straight",
        "--scene",
        "office-virtual",
        "--episodes",
        "2",
        "--seed",
        "3",
        "--out",
        "eval.json",
        "--pictures",
        "pictures",
        "--logger",
        "tensorboard",
        cwd=tmp_path,
    )
    assert "also seeded training episodes" in ev.stderr  # seeds 3, 4 were collected
    report = json.load(open(tmp_path / "eval.json"))
    assert {"scene", "episodes", "seed", "policy", "random", "expert"} <= set(report)
    assert report["run"]["which"] == "last" and report["run"]["step"] == 60  # what was evaluated
    assert report["run"]["encoder"] == "random:vilt-tiny" and report["run"]["seed_overlap"] == [3, 4]
    for agent in ("policy", "random", "expert"):
        assert {"success_rate", "spl", "decision_ms", "by_template"} <= set(report[agent])
        for t in report[agent]["by_template"].values():
            assert set(t) == {"episodes", "success_rate"}
    lines = open(tmp_path / "eval.episodes.jsonl").read().splitlines()
    assert len(lines) == 6 and {"seed", "prompt", "choices", "expert_plan", "success"} <= set(json.loads(lines[0]))
    assert any(p.endswith("_decisions.png") for p in os.listdir(tmp_path / "pictures"))
    assert (tmp_path / "straight" / "curves.png").is_file()
    # The report, in TensorBoard at the evaluated checkpoint's step (the run's last: 30 epochs x 2 steps).
    from tracking_readers import tensorboard_scalars

    logged = tensorboard_scalars(str(tmp_path / "straight" / "tensorboard" / "eval-office-virtual-last"))
    for agent in ("policy", "random", "expert"):
        assert logged[(f"eval/office-virtual/{agent}/success_rate", 60)] == report[agent]["success_rate"]
        assert logged[(f"eval/office-virtual/{agent}/spl", 60)] == pytest.approx(report[agent]["spl"])


@pytest.mark.slow
def test_encoder_init_and_bad_input_messages(tmp_path):
    bad = jaxnav("encoder", "init", "--preset", "vilt-huge", "--out", "x", cwd=tmp_path, check=False)
    assert bad.returncode != 0 and "unknown encoder preset 'vilt-huge'" in bad.stderr
    missing = jaxnav(
        "train", "--data", "nowhere", "--out", "run", "--encoder", "random:vilt-tiny", cwd=tmp_path, check=False
    )
    assert missing.returncode != 0 and "nowhere/manifest.json: missing" in missing.stderr
    # One line, `jaxnav <command>: error: <message>`, exit 1 (2 for a bad argument), no traceback...
    for proc, command in ((bad, "encoder init"), (missing, "train")):
        assert proc.returncode == 1 and "Traceback" not in proc.stderr
        (line,) = [x for x in proc.stderr.splitlines() if x.startswith("jaxnav ")]
        assert line.startswith(f"jaxnav {command}: error: ")
    view = jaxnav("view", "nowhere", "--out", "a.rrd", cwd=tmp_path, check=False)
    assert view.returncode == 1 and "jaxnav view: error: nowhere: no such dataset folder" in view.stderr
    epochs = jaxnav("train", "--data", "nowhere", "--out", "run", "--epochs", "2", cwd=tmp_path, check=False)
    shown = "jaxnav train: error: --epochs (train.epochs) 2 must exceed --warmup (train.optimizer.schedule.warmup) 5"
    assert epochs.returncode == 2 and shown in epochs.stderr
    logger = jaxnav("train", "--data", "x", "--out", "run", "--logger", "tb", cwd=tmp_path, check=False)
    assert logger.returncode == 2 and "invalid choice: 'tb'" in logger.stderr  # argparse's own line
    # ... and the traceback under --debug or JAXNAV_DEBUG=1.
    debug = jaxnav("--debug", "view", "nowhere", "--out", "a.rrd", cwd=tmp_path, check=False)
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "ViewError" in debug.stderr
    debug = jaxnav("view", "nowhere", "--out", "a.rrd", cwd=tmp_path, check=False, env={"JAXNAV_DEBUG": "1"})
    assert "Traceback" in debug.stderr


@pytest.mark.slow
def test_fine_tune_memory_and_eval_of_a_fine_tuned_run(tmp_path, monkeypatch):
    jaxnav("collect", "--scene", "office-virtual", "--episodes", "4", "--out", "data", cwd=tmp_path)
    small = ["--epochs", "3", "--warmup", "1", "--layers", "1", "--d-model", "32", "--batch-size", "2"]
    tune = [*TRAIN[:5], *small, "--finetune", "--grad-accum", "2", "--reencode-options", "2", "--encoder-lr", "1e-3"]
    tune += ["--dtype", "bfloat16"]
    memory = jaxnav(*tune, "--out", "run", "--memory", cwd=tmp_path).stdout
    assert all(f"{name}:" in memory for name in ("arguments", "outputs", "temporaries", "total"))
    assert "fits: " in memory and "MiB available a device" in memory
    assert not (tmp_path / "run" / "last").exists()  # --memory trains nothing

    jaxnav(*tune, "--out", "run", cwd=tmp_path)
    logged = json.load(open(tmp_path / "run" / "memory.json"))
    assert {"arguments", "outputs", "temporaries", "total"} <= set(logged)
    assert json.load(open(tmp_path / "run" / "config.json"))["run"]["finetuned"] is True
    ev = jaxnav(
        "eval",
        "--run",
        "run",
        "--scene",
        "office-virtual",
        "--episodes",
        "1",
        "--seed",
        "50",
        "--agents",
        "policy",
        "--no-pictures",
        "--out",
        "eval.json",
        cwd=tmp_path,
    )
    assert json.load(open(tmp_path / "eval.json"))["policy"]["decision_ms"] > 0, ev.stdout

    import jax.numpy as jnp

    from jaxnav.encoders import load_encoder
    from jaxnav.eval.closed_loop import PolicyAgent

    monkeypatch.setenv("JAXNAV_CACHE", str(tmp_path / "cache"))
    agent = PolicyAgent(str(tmp_path / "run"), "last")
    initial = load_encoder("random:vilt-tiny")
    kernel = ("encoder", "layer_0", "attention", "attention", "query", "kernel")

    def pick(params):
        for k in kernel:
            params = params[k]
        return params

    assert float(abs(pick(agent.policy.encoder.params) - pick(initial.params)).max()) > 1e-5  # the fine-tuned weights
    assert agent.policy.encoder.module.dtype == jnp.bfloat16  # computed as in training (fp32 loses up to 0.31)


@pytest.mark.slow
def test_encoder_probe_reports_pairs_and_the_linear_probe(tmp_path, virtual_dataset_folder):
    proc = jaxnav(
        "encoder", "probe", "--data", virtual_dataset_folder, "--encoder", "random:vilt-tiny", "--images", "6",
        "--out", "probe.json", cwd=tmp_path,
    )  # fmt: skip
    assert "linear probe" in proc.stdout
    report = json.loads((tmp_path / "probe.json").read_text())
    assert report["images"] == 6 and report["prompts"] >= 4 and report["encoder"] == "random:vilt-tiny"
    assert report["pairs"]["order"], report["pairs"]  # "A, then B" against "B, then A"
    for kind, pairs in report["pairs"].items():
        assert all(p["ratio"] > 0 for p in pairs)
        if pairs:
            assert abs(report["pair_ratio"][kind] - sum(p["ratio"] for p in pairs) / len(pairs)) < 1e-9
    assert 0 <= report["linear_accuracy"] <= 1 and report["chance"] == 1 / report["prompts"]
    bad = jaxnav(
        "encoder", "probe", "--data", virtual_dataset_folder, "--encoder", "random:vilt-tiny", "--images", "1",
        cwd=tmp_path, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "argument --images: must be an integer >= 2" in bad.stderr


@pytest.mark.slow
def test_collect_pretrain_encode_train_eval(tmp_path):
    """The in-domain path as a user runs it: the pretrained folder is the encoder of everything after."""
    jaxnav("collect", "--scene", "office-virtual", "--episodes", "4", "--out", "data", cwd=tmp_path)
    out = jaxnav(
        "encoder", "pretrain", "--data", "data", "--encoder", "random:vilt-tiny", "--out", "enc", "--steps", "4",
        "--warmup", "1", "--batch-size", "4", "--eval-every", "2", cwd=tmp_path,
    ).stdout  # fmt: skip
    assert "pretrained random:vilt-tiny" in out
    files = set(os.listdir(tmp_path / "enc"))
    assert {"config.json", "model.safetensors", "tokenizer.json"} <= files and files & {
        "preprocessor_config.json",
        "processor_config.json",
    }
    again = jaxnav("encoder", "pretrain", "--data", "data", "--out", "enc", cwd=tmp_path, check=False)
    assert again.returncode != 0 and "--resume" in again.stderr
    jaxnav("encode", "--data", "data", "--encoder", "enc", cwd=tmp_path)
    train = [a if a != "random:vilt-tiny" else "enc" for a in TRAIN]
    train[train.index("30")] = "6"
    jaxnav(*train, "--out", "run", cwd=tmp_path)
    ev = jaxnav(
        "eval", "--run", "run", "--scene", "office-virtual", "--episodes", "1", "--seed", "100", "--out", "eval.json",
        "--no-pictures", cwd=tmp_path,
    )  # fmt: skip
    report = json.load(open(tmp_path / "eval.json"))
    assert report["policy"]["by_template"] and "policy" in ev.stdout
