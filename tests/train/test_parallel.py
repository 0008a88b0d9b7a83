"""Data parallelism and gradient accumulation change nothing but float rounding: the same losses and
parameters (<= 1e-5) on 1 device, on 3 or 4 forced CPU devices, over micro-batches, and over two
processes of two devices each (jax.distributed on localhost), for frozen-token and fine-tuned runs.

Key biases are left out of the comparisons: the attention-score head's and those of the fine-tuned
encoder's self-attention layers. A key bias adds q.b to every logit of a query, which the softmax
ignores, so its gradient is zero in exact arithmetic; Adam divides that gradient's float noise by its own
tiny magnitude and moves the bias by up to the learning rate in a direction set by the rounding. The
losses, which they cannot change, are compared.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = os.path.join(os.path.dirname(__file__), "distributed_fit.py")
sys.path.insert(0, os.path.dirname(__file__))

import distributed_fit  # noqa: E402

NOISE_ONLY = ("head/key/bias", "attention/attention/key/bias")  # see the module docstring
FROZEN, FINETUNE = "frozen-d1-b8-a1", "finetune-d1-b4-a1"


def _env(devices: int, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") and k != "XLA_FLAGS"}
    env.update(JAX_PLATFORMS="cpu", JAX_DEFAULT_MATMUL_PRECISION="highest")
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    return {**env, **extra}


def _results(result) -> dict[str, np.ndarray]:
    from flax import traverse_util

    out = {"losses": np.asarray([r["train"]["loss"] for r in result.history])}
    out.update({k: np.asarray(v) for k, v in traverse_util.flatten_dict(result.state.params, sep="/").items()})
    return out


@pytest.fixture(scope="module")
def one_device(tmp_path_factory, tiny_encoder_folder, virtual_dataset_folder):
    """The reference runs, in this (one-device) process."""
    root = tmp_path_factory.mktemp("one")
    return {
        v: _results(distributed_fit.run(v, str(root / v), tiny_encoder_folder, virtual_dataset_folder))
        for v in (FROZEN, FINETUNE)
    }


def assert_same_run(reference: dict[str, np.ndarray], results: np.lib.npyio.NpzFile, variant: str) -> None:
    np.testing.assert_allclose(results[f"{variant}/losses"], reference["losses"], rtol=1e-5, atol=1e-6)
    compared = [k for k in reference if k != "losses" and not k.endswith(NOISE_ONLY)]
    assert len(compared) > 10
    for k in compared:
        np.testing.assert_allclose(results[f"{variant}/{k}"], reference[k], atol=1e-5, rtol=0, err_msg=k)


@pytest.mark.slow
def test_forced_cpu_devices_and_micro_batches_match_one_device(
    one_device, tmp_path, tiny_encoder_folder, virtual_dataset_folder
):
    # b8 on 3 devices pads to 9 rows a step (masked); a2/a4 split each step into micro-batches.
    frozen = ["frozen-d4-b8-a1", "frozen-d3-b8-a1", "frozen-d4-b8-a2"]
    finetune = ["finetune-d2-b4-a2"]
    out = tmp_path / "four.npz"
    subprocess.run(
        [sys.executable, SCRIPT, str(out), ",".join(frozen + finetune), tiny_encoder_folder, virtual_dataset_folder],
        env=_env(4),
        check=True,
        capture_output=True,
    )
    results = np.load(out)
    for variant in frozen:
        assert_same_run(one_device[FROZEN], results, variant)
    for variant in finetune:
        assert_same_run(one_device[FINETUNE], results, variant)


@pytest.mark.slow
def test_two_processes_match_one_device(one_device, tmp_path, tiny_encoder_folder, virtual_dataset_folder):
    out = tmp_path / "two.npz"
    port = 20000 + os.getpid() % 20000
    common = dict(JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES="2")
    # All 4 devices of the 2 processes: the frozen run over 2 micro-batches; the fine-tuned one, whose
    # state inputs hold rows x T entries on the batch axis, each process holding its rows' states.
    variant, tuned = "frozen-dall-b8-a2", "finetune-dall-b4-a1"
    procs = [
        subprocess.Popen(
            [sys.executable, SCRIPT, str(out), f"{variant},{tuned}", tiny_encoder_folder, virtual_dataset_folder],
            env=_env(2, JAX_PROCESS_ID=str(i), **common),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        for i in range(2)
    ]
    errors = [p.communicate(timeout=300)[1].decode()[-2000:] for p in procs]
    assert all(p.returncode == 0 for p in procs), errors
    assert_same_run(one_device[FROZEN], np.load(out), variant)
    assert_same_run(one_device[FINETUNE], np.load(out), tuned)
    assert sorted(os.listdir(tmp_path / "runs" / variant / "last")) == ["6"]  # one checkpoint, written together


def test_distributed_initialization_reads_the_three_launch_variables(monkeypatch):
    """In process, with jax.distributed.initialize recorded rather than run (the two-process test runs it
    for real, in subprocesses)."""
    import jax

    from jaxnav.train.sharding import initialize_distributed

    calls = []
    monkeypatch.setattr(jax.distributed, "initialize", lambda **kwargs: calls.append(kwargs))
    monkeypatch.setattr(jax.config, "update", lambda *args: calls.append(args))
    for k in ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID"):
        monkeypatch.delenv(k, raising=False)
    assert initialize_distributed() is False and calls == []
    monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "10.0.0.1:1234")
    monkeypatch.setenv("JAX_NUM_PROCESSES", "3")
    assert initialize_distributed() is False  # one variable missing: a single process
    monkeypatch.setenv("JAX_PROCESS_ID", "2")
    assert initialize_distributed() is True
    assert calls == [
        ("jax_cpu_collectives_implementation", "gloo"),
        {"coordinator_address": "10.0.0.1:1234", "num_processes": 3, "process_id": 2},
    ]
