"""Training step time against the number of devices and the compute dtype (policy on cached tokens).

    python experiments/bench_train.py            # ~5 min on 2 cores; writes experiments/results/bench_train.md
    python experiments/bench_train.py --quick    # a smoke-test size

The process forces 4 CPU devices (XLA_FLAGS, set before JAX starts) and times the same jitted
train_step on a 1-device mesh and on the 4-device mesh, fp32 and bf16, interleaved: every repeat runs
each variant once, in turn, so a change in the machine's load hits all of them alike. A second,
plain process (no forced devices) times the 1-device fp32 step as a reference. Times are per optimizer
step and per example (episode); min and median over the repeats. The load average is printed before
and after, to show nothing else ran.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time

if "--plain" not in sys.argv:
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxnav.data import synthetic_episodes  # noqa: E402
from jaxnav.policy import Policy, PolicyConfig  # noqa: E402
from jaxnav.train import OptimizerConfig, TokenPolicy, TrainConfig, TrainState, make_optimizer  # noqa: E402
from jaxnav.train.loop import step_batches  # noqa: E402
from jaxnav.train.sharding import data_mesh, replicate  # noqa: E402
from jaxnav.train.steps import train_step  # noqa: E402

# (name, policy width, layers, heads, batch): the demo's policy, and the paper's at two batch sizes.
SETTINGS = [("demo d128 L3", 128, 3, 4, 8), ("demo d128 L3", 128, 3, 4, 64), ("paper d768 L7", 768, 7, 12, 8)]
QUICK = [("tiny d32 L1", 32, 1, 4, 8)]
STEPS, OPTIONS = 8, 8  # the batch's padded shape: T = 8 steps, K = 8 options


def make_step(width: int, layers: int, heads: int, batch: int, devices: int, dtype: str):
    """A zero-argument function running one train step (and waiting for it) on this setting."""
    policy_config = PolicyConfig(d_model=width, n_layers=layers, n_heads=heads, max_steps=STEPS, dtype=dtype)
    config = TrainConfig(batch_size=batch, devices=devices, step_buckets=(STEPS,), option_buckets=(OPTIONS,))
    episodes = synthetic_episodes(batch, 0, dim=width, options=(OPTIONS, OPTIONS), targets=(STEPS - 1, STEPS - 1))
    model = TokenPolicy(Policy(policy_config))
    mesh = data_mesh(devices)
    batch_arrays = next(step_batches(model, episodes, config, 0, (config.step_buckets, config.option_buckets), mesh))
    params = model.init(jax.tree.map(lambda x: x[0], batch_arrays), jax.random.key(0))
    state = TrainState.create(apply_fn=model, params=params, tx=make_optimizer(OptimizerConfig(), params))
    holder = {"state": replicate(state, mesh)}
    key = jax.random.key(1)

    def step():
        holder["state"], metrics = train_step(holder["state"], batch_arrays, key)
        jax.block_until_ready(metrics)

    step()  # compile
    return step


def time_variants(variants: dict, repeats: int) -> dict[str, list[float]]:
    times = {name: [] for name in variants}
    for _ in range(repeats):
        for name, step in variants.items():
            t0 = time.perf_counter()
            step()
            times[name].append(time.perf_counter() - t0)
    return times


def plain_reference(settings, repeats: int) -> dict[str, list[float]]:
    """The 1-device fp32 step in a process without forced devices."""
    out = subprocess.run(
        [sys.executable, __file__, "--plain", "--repeats", str(repeats), *(["--quick"] if settings is QUICK else [])],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--plain", action="store_true", help="(internal) the plain-process reference")
    parser.add_argument("--repeats", type=int, default=None)
    args = parser.parse_args()
    settings = QUICK if args.quick else SETTINGS
    repeats = args.repeats or (3 if args.quick else 15)
    if args.plain:
        variants = {f"{s[0]} b{s[4]}": make_step(*s[1:], devices=1, dtype="float32") for s in settings}
        print(json.dumps(time_variants(variants, repeats)))
        return
    load_before = os.getloadavg()
    plain = plain_reference(settings, repeats)
    rows = [
        "| setting | batch | variant | step ms (min / median) | per example ms (median) | vs 1 device fp32 |",
        "|---|---|---|---|---|---|",
    ]
    for name, width, layers, heads, batch in settings:
        variants = {
            (devices, dtype): make_step(width, layers, heads, batch, devices, dtype)
            for devices in (1, 4)
            for dtype in ("float32", "bfloat16")
        }
        times = time_variants(variants, repeats)
        times[("plain", "float32")] = plain[f"{name} b{batch}"]
        base = np.median(times[(1, "float32")])
        for (devices, dtype), t in times.items():
            label = "1 device, plain process" if devices == "plain" else f"{devices} device{'s' * (devices > 1)}"
            ms = 1e3 * np.asarray(t)
            rows.append(
                f"| {name} | {batch} | {label}, {dtype} | {ms.min():.1f} / {np.median(ms):.1f} | "
                f"{np.median(ms) / batch:.2f} | {np.median(t) / base:.2f}x |"
            )
    load_after = os.getloadavg()
    rows += [
        "",
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}; "
        f"{repeats} interleaved repeats; T = {STEPS} steps, K = {OPTIONS} options; "
        f"load average {load_before[0]:.2f} before, {load_after[0]:.2f} after.",
    ]
    from common import save_table

    save_table("bench_train", rows)


if __name__ == "__main__":
    main()
