import json
import os
import shutil

import jax
import pytest

from jaxnav.encoders import load_encoder
from jaxnav.encoders.encoder import IMAGE_PROCESSOR_FILES
from jaxnav.settings import leaves
from jaxnav.train.config import RunConfig
from jaxnav.train.demonstrations import train_on_demonstrations, training_memory


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".yml"])
def test_a_config_file_then_the_command_line(tmp_path, suffix):
    """`jaxnav train --config F`: the file's settings (short names, dotted or nested), the command line's
    on top, one dataset as a string."""
    path = tmp_path / f"train{suffix}"
    fields = {"data": "data/real", "epochs": 7, "policy": {"head": "cosine"}, "train.optimizer.schedule.peak_lr": 0.01}
    yaml_text = "data: data/real\nepochs: 7\npolicy:\n  head: cosine\ntrain.optimizer.schedule.peak_lr: 0.01\n"
    path.write_text(json.dumps(fields) if suffix == ".json" else yaml_text)
    cfg = RunConfig.from_file(str(path), epochs=9)
    assert cfg.data == ("data/real",) and cfg.train.epochs == 9 and cfg.policy.head == "cosine"
    assert cfg.train.optimizer.schedule.peak_lr == 0.01
    assert cfg.policy.n_layers == RunConfig(data=("d",)).policy.n_layers  # absent fields keep their defaults
    empty = tmp_path / f"empty{suffix}"
    empty.write_text("{}" if suffix == ".json" else "")
    assert RunConfig.from_file(str(empty), data=("d",)) == RunConfig(data=("d",))
    with pytest.raises(ValueError, match="names no dataset"):
        RunConfig.from_file(str(empty))
    path.write_text(json.dumps({"epoch": 3}) if suffix == ".json" else "epoch: 3\n")
    with pytest.raises(ValueError, match=r"unknown fields \['epoch'\]"):
        RunConfig.from_file(str(path))
    path.write_text(json.dumps({"policy": {"layers": 3}}) if suffix == ".json" else "policy:\n  layers: 3\n")
    with pytest.raises(ValueError, match=r"unknown fields \['policy.layers'\]"):
        RunConfig.from_file(str(path))


def test_the_command_reaches_the_policy_and_the_trainer():
    """Every short name `jaxnav train` has kept arrives where it belongs, each set away from its default."""
    cfg = RunConfig.of(
        data=("d",), d_model=48, layers=2, heads=3, max_steps=9, head="cosine", cosine_learned_temperature=False,
        dropout=0.1, dtype="bfloat16", batch_size=6, epochs=11, warmup=3, lr=1e-3, weight_decay=0.2,
        max_train_steps=17, seed=5, grad_accum=2, devices=1, loss_average="step", checkpoint_every=7,
        progress=False, finetune=True, encoder_lr=1e-5,
    )  # fmt: skip
    policy = cfg.policy
    assert (policy.d_model, policy.n_layers, policy.n_heads, policy.max_steps) == (48, 2, 3, 9)
    assert (policy.head, policy.cosine_learned_temperature, policy.dropout, policy.dtype) == (
        "cosine", False, 0.1, "bfloat16")  # fmt: skip
    assert RunConfig.of(data=("d",), head="fixed", fixed_classes=4).policy.fixed_classes == 4
    train = cfg.fit_config()
    assert (train.batch_size, train.epochs, train.max_train_steps, train.seed) == (6, 11, 17, 5)
    assert (train.grad_accum, train.devices, train.loss_average, train.checkpoint_every) == (2, 1, "step", 7)
    assert train.progress is False and train.optimizer.weight_decay == 0.2
    schedule = train.optimizer.schedule
    assert (schedule.peak_lr, schedule.warmup, schedule.cosine) == (1e-3, 3, 8)  # the cosine: the rest of the run
    assert train.optimizer.group_lr == (("encoder", 1e-5),)
    assert RunConfig(data=("d",)).fit_config().optimizer.group_lr == ()
    assert set(RunConfig.ALIASES.values()) <= {leaf.path for leaf in leaves(RunConfig)}  # every alias lands


def test_training_refuses_an_encoder_folder_without_its_processor(tiny_encoder_folder, tmp_path):
    """Training encodes raw images and prompts, so a weights-only folder is an error before any work."""
    weights_only = shutil.copytree(tiny_encoder_folder, tmp_path / "weights-only")
    for name in IMAGE_PROCESSOR_FILES:
        if os.path.exists(weights_only / name):
            os.remove(weights_only / name)
    cfg = RunConfig.of(data=(str(tmp_path / "no-data"),), encoder=str(weights_only), out=str(tmp_path / "run"))
    with pytest.raises(FileNotFoundError, match="no image processor"):
        train_on_demonstrations(cfg)
    assert not os.path.exists(tmp_path / "run")


def _small(folder, encoder, tmp_path, **kw):
    return RunConfig.of(
        data=(folder,), encoder=encoder, out=str(tmp_path / "run"), cache=str(tmp_path / "cache"), epochs=2,
        warmup=1, layers=1, heads=2, d_model=16, batch_size=2, max_train_steps=1, progress=False, **kw,
    )  # fmt: skip


@pytest.mark.slow
def test_memory_of_the_frozen_and_the_fine_tuned_step(virtual_dataset_folder, tiny_encoder_folder, tmp_path):
    """`jaxnav train --memory` in process: fine-tuning adds the encoder's parameters and both Adam moments
    to the step's arguments; nothing is trained or written."""
    encoder = load_encoder(tiny_encoder_folder)
    frozen = training_memory(_small(virtual_dataset_folder, tiny_encoder_folder, tmp_path))
    tuned = training_memory(_small(virtual_dataset_folder, tiny_encoder_folder, tmp_path, finetune=True))
    assert set(frozen) >= {"arguments", "outputs", "temporaries", "total"}
    encoder_bytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(encoder.params))
    assert frozen["arguments"] > 0 and tuned["arguments"] - frozen["arguments"] >= 3 * encoder_bytes
    assert not os.path.exists(tmp_path / "run")


def test_the_hosts_available_memory_is_the_kernels():
    psutil = pytest.importorskip("psutil")
    from jaxnav.train.memory import free_memory, host_available_bytes

    # Both read the kernel's MemAvailable; other processes move it a little between the two reads.
    assert host_available_bytes() == pytest.approx(psutil.virtual_memory().available, rel=0.05)
    per_device, what = free_memory(jax.devices())
    assert per_device == pytest.approx(host_available_bytes() / len(jax.devices()), rel=0.05)
    assert "host" in what


@pytest.mark.slow
@pytest.mark.parametrize("finetune", [False, True])
def test_a_step_or_inputs_that_cannot_fit_are_refused_before_anything_is_written(
    virtual_dataset_folder, tiny_encoder_folder, tmp_path, monkeypatch, finetune
):
    """With the host's available memory made tiny, training is refused naming the flag to change, before
    the run folder exists: fine-tuning's images (held for the whole run), or XLA's figure for the step."""
    from jaxnav.errors import ArgumentError
    from jaxnav.train import memory

    cfg = _small(virtual_dataset_folder, tiny_encoder_folder, tmp_path, finetune=finetune)
    monkeypatch.setattr(memory, "host_available_bytes", lambda: 1024)  # 1 KiB: less than either needs
    flag = "--finetune: the encoder inputs of" if finetune else "--batch-size: the training step needs"
    with pytest.raises(ArgumentError, match=rf"^{flag} .* but 0.00 GiB is available"):
        train_on_demonstrations(cfg)
    assert not os.path.exists(tmp_path / "run")


@pytest.mark.slow
def test_the_step_check_compares_xlas_total_with_what_is_free(tmp_path):
    from jaxnav.data import synthetic_episodes
    from jaxnav.errors import ArgumentError
    from jaxnav.policy import PolicyConfig
    from jaxnav.train import TrainConfig
    from jaxnav.train.memory import refuse_unfit_step, step_memory

    episodes = synthetic_episodes(4, 0, dim=16, options=(2, 6), targets=(1, 4))
    config = TrainConfig(batch_size=4, step_buckets=(8,), option_buckets=(8,), progress=False)
    figures = step_memory(None, PolicyConfig(d_model=32, n_layers=1, n_heads=4, max_steps=8), config, episodes)
    refuse_unfit_step(figures, jax.devices(), available=figures["total"])  # exactly fits
    with pytest.raises(ArgumentError, match=r"batch of 4 rows x 8 steps"):
        refuse_unfit_step(figures, jax.devices(), available=figures["total"] - 1)


@pytest.mark.slow
def test_a_resume_keeps_the_runs_token_statistics(virtual_dataset_folder, tiny_encoder_folder, tmp_path, monkeypatch):
    """Tokens encoded again on another machine differ by float rounding: a resume is accepted and goes on
    with the statistics the run trained with, not the fresh ones."""
    import dataclasses

    import numpy as np

    from jaxnav.data.tokens import TokenStats

    cfg = _small(virtual_dataset_folder, tiny_encoder_folder, tmp_path)
    train_on_demonstrations(cfg)
    stored = json.load(open(tmp_path / "run" / "config.json"))["run"]["token_stats"]
    real_of = TokenStats.of

    def rounded_elsewhere(episodes):  # one float32 step away, as another CPU's or a GPU's encoder gives
        s = real_of(episodes)
        return TokenStats(np.nextafter(s.mean, np.inf), np.nextafter(s.std, np.inf))

    monkeypatch.setattr(TokenStats, "of", staticmethod(rounded_elsewhere))
    train_on_demonstrations(dataclasses.replace(cfg, resume=True))
    assert json.load(open(tmp_path / "run" / "config.json"))["run"]["token_stats"] == stored
