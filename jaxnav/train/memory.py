"""How much memory a training step needs, by XLA's analysis of the compiled step (no training).

    figures = step_memory(model, policy_config, train_config, episodes)
    print(format_memory(figures))

The step is compiled for the largest batch the episodes make (the batch_size longest), on the
configured mesh, with the parameters and optimizer state as abstract shapes. XLA reports per device:
arguments (parameters, optimizer state, batch), outputs (the new state, aliased with the donated
arguments), temporaries (activations kept for the backward pass, gradients, workspace). The total is
what is live at once: arguments + outputs + temporaries - aliased. `flops` is XLA's count of the
step's floating-point work.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from typing import Any

import jax
from jax.sharding import NamedSharding, PartitionSpec

from jaxnav.errors import ArgumentError
from jaxnav.policy import Policy, PolicyConfig
from jaxnav.train.loop import TrainConfig, capped_buckets, step_batches
from jaxnav.train.optim import make_optimizer
from jaxnav.train.sharding import data_mesh
from jaxnav.train.steps import TokenPolicy, TrainState, train_step

FIGURES = ("arguments", "outputs", "temporaries", "total")


def largest_batch(model: Any, policy_config: PolicyConfig, config: TrainConfig, episodes: Sequence[Any]) -> dict:
    """The optimizer-step batch [A, B/A, ...] of the config.batch_size longest episodes, on the mesh."""
    if not episodes:
        raise ValueError("step_memory needs at least one episode to shape the batch")
    largest = sorted(episodes, key=lambda e: (e.num_steps, e.num_options), reverse=True)[: config.batch_size]
    buckets = (capped_buckets(config.step_buckets, policy_config.max_steps), config.option_buckets)
    one_batch = dataclasses.replace(config, seed=None)
    return next(step_batches(model, largest, one_batch, 0, buckets, data_mesh(config.devices)))


def initial_state(model: Any, config: TrainConfig, batch: dict) -> TrainState:
    """The train state fit would start from for this model (parameters drawn from key 0)."""
    params = model.init(jax.tree.map(lambda x: x[0], batch), jax.random.key(0))
    return TrainState.create(
        apply_fn=model,
        params=params,
        tx=make_optimizer(config.optimizer, params),
        model_state=model.init_state(params),
        loss_average=config.loss_average,
        frozen=config.optimizer.frozen,
    )


def compile_step(model: Any, config: TrainConfig, batch: dict, state: Any = None) -> tuple[Any, Any]:
    """(train_step compiled for `batch` (largest_batch's), the state it takes).

    Without `state`, the state is abstract (shapes only: nothing is allocated); with one (initial_state
    of the same batch), the compiled step runs on it."""
    if state is None:
        replicated = NamedSharding(data_mesh(config.devices), PartitionSpec())
        state = jax.tree.map(
            lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=replicated, weak_type=s.weak_type),
            jax.eval_shape(lambda: initial_state(model, config, batch)),
        )
    return train_step.lower(state, batch, jax.random.key(0)).compile(), state


def step_memory(
    model: Any, policy_config: PolicyConfig, config: TrainConfig, episodes: Sequence[Any]
) -> dict[str, int]:
    """XLA's memory analysis (bytes per device) of train_step for the largest batch of `episodes`."""
    model = model or TokenPolicy(Policy(policy_config))
    batch = largest_batch(model, policy_config, config, episodes)
    compiled, state = compile_step(model, config, batch)
    return memory_figures(compiled, batch, state)


def memory_figures(compiled: Any, batch: dict, abstract: Any) -> dict[str, Any]:
    """The figures of a step compiled by compile_step (bytes per device, XLA's flops, the batch's shape)."""
    example = jax.tree.map(lambda x: x[0], batch)
    analysis = compiled.memory_analysis()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost  # older JAX: one dict per computation
    figures = {
        "arguments": int(analysis.argument_size_in_bytes),
        "outputs": int(analysis.output_size_in_bytes),
        "temporaries": int(analysis.temp_size_in_bytes),
        "aliased": int(analysis.alias_size_in_bytes),
        "parameters": int(sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(abstract.params))),
    }
    figures["total"] = figures["arguments"] + figures["outputs"] + figures["temporaries"] - figures["aliased"]
    figures["flops"] = float(cost.get("flops", 0.0))
    figures["batch"] = {"rows": int(example["step_mask"].shape[0]), "steps": int(example["step_mask"].shape[1])}
    return figures


def free_memory(devices: Sequence[Any]) -> tuple[int, str]:
    """(bytes each of `devices` can still allocate, what the figure is). An accelerator's allocator
    states its limit and use; CPU devices share the host's available memory, split between those of
    this process."""
    stats = devices[0].memory_stats() or {}
    if "bytes_limit" in stats:
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0)), f"free on {devices[0].platform}"
    mine = [d for d in devices if d.process_index == jax.process_index()] or list(devices)
    return host_available_bytes() // len(mine), f"of the host's available memory, split over {len(mine)} devices"


def host_available_bytes() -> int:
    """What the kernel says can be allocated without swapping (Linux: MemAvailable), else free pages."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def refuse_unfit_step(figures: dict[str, Any], devices: Sequence[Any], available: int | None = None) -> None:
    """An ArgumentError naming --batch-size when the step needs more than a device has free (by XLA's
    analysis, before the step allocates anything). `available`: bytes per device (default: free_memory)."""
    where = "per device"
    if available is None:
        available, where = free_memory(devices)
    if figures["total"] > available:
        rows = figures["batch"]["rows"]
        raise ArgumentError(
            f"--batch-size: the training step needs {figures['total'] / 2**30:.2f} GiB a device by XLA's analysis "
            f"(batch of {rows} rows x {figures['batch']['steps']} steps) but {available / 2**30:.2f} GiB is "
            f"available ({where}); lower --batch-size, split it with --grad-accum, use --dtype bfloat16 or "
            "more --devices"
        )


def format_memory(figures: dict[str, Any]) -> str:
    """One line per figure, in MiB."""
    rows = [f"{name:>12}: {figures[name] / 2**20:10.1f} MiB" for name in (*FIGURES, "parameters")]
    return "\n".join(rows)
