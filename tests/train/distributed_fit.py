"""Runs fits on however many devices this process sees and writes their losses and parameters.

    python tests/train/distributed_fit.py OUT.npz VARIANT[,VARIANT...] [ENCODER_FOLDER DATASET_FOLDER]

Runs go under runs/<variant> beside OUT.npz (every process of a multi-host run writes one folder).
A variant is "<kind>-d<devices>-b<batch>-a<grad_accum>", kind "frozen" (cached-token policy on synthetic
episodes) or "finetune" (a random vilt-tiny encoder and the policy on a collected dataset). Run by
tests/train/test_parallel.py in subprocesses, so that XLA_FLAGS (forced CPU devices) and
jax.distributed (several processes) take effect before JAX starts.
"""

import os
import sys

from jaxnav.train.sharding import initialize_distributed

initialize_distributed()

import jax  # noqa: E402
import numpy as np  # noqa: E402
from flax import traverse_util  # noqa: E402

from jaxnav.data import synthetic_episodes  # noqa: E402
from jaxnav.policy import PolicyConfig  # noqa: E402
from jaxnav.train import OptimizerConfig, ScheduleConfig, TrainConfig, fit  # noqa: E402

POLICY = PolicyConfig(d_model=32, n_layers=2, n_heads=4, max_steps=8)


def train_config(batch: int, accum: int, devices: int | None) -> TrainConfig:
    return TrainConfig(
        batch_size=batch,
        grad_accum=accum,
        devices=devices,
        epochs=2,
        optimizer=OptimizerConfig(schedule=ScheduleConfig(peak_lr=3e-3, warmup=1, cosine=2)),
        step_buckets=(4, 8),
        option_buckets=(8,),
        progress=False,
        seed=5,
    )


def run(variant: str, run_dir: str, encoder_folder: str | None, data_folder: str | None):
    kind, d, b, a = variant.split("-")
    devices = None if d == "dall" else int(d[1:])
    cfg = train_config(int(b[1:]), int(a[1:]), devices)
    if kind == "frozen":
        train = synthetic_episodes(22, 0, dim=16, options=(2, 6), targets=(1, 4))
        return fit(POLICY, cfg, train, [], run_dir)
    from jaxnav.data.episodes import read_dataset
    from jaxnav.encoders import load_encoder
    from jaxnav.train.finetune import finetune_model

    encoder = load_encoder(encoder_folder, require_processor=True)
    dataset = read_dataset(data_folder)
    model, train, _ = finetune_model(encoder, POLICY, [(dataset, range(len(dataset.episodes)), [])], None, 0, False)
    schedule = ScheduleConfig(peak_lr=3e-3, warmup=1, cosine=2)
    cfg = TrainConfig(
        **{**cfg.__dict__, "optimizer": OptimizerConfig(schedule=schedule, group_lr=(("encoder", 1e-3),))}
    )
    return fit(POLICY, cfg, train, [], run_dir, model=model)


def main(argv: list[str]) -> None:
    out, variants, *folders = argv
    folders_or_none = folders if folders else (None, None)
    results = {}
    for variant in variants.split(","):
        result = run(variant, os.path.join(os.path.dirname(os.path.abspath(out)), "runs", variant), *folders_or_none)
        results[f"{variant}/losses"] = np.asarray([r["train"]["loss"] for r in result.history])
        params = traverse_util.flatten_dict(jax.device_get(result.state.params), sep="/")
        results.update({f"{variant}/{k}": np.asarray(v) for k, v in params.items()})
    if jax.process_index() == 0:
        np.savez(out, **results)


if __name__ == "__main__":
    main(sys.argv[1:])
