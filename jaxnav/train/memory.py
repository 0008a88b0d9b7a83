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
from collections.abc import Sequence
from typing import Any

import jax
from jax.sharding import NamedSharding, PartitionSpec

from jaxnav.policy import Policy, PolicyConfig
from jaxnav.train.loop import TrainConfig, capped_buckets, step_batches
from jaxnav.train.optim import make_optimizer
from jaxnav.train.sharding import data_mesh
from jaxnav.train.steps import TokenPolicy, TrainState, train_step

FIGURES = ("arguments", "outputs", "temporaries", "total")


def step_memory(
    model: Any, policy_config: PolicyConfig, config: TrainConfig, episodes: Sequence[Any]
) -> dict[str, int]:
    """XLA's memory analysis (bytes per device) of train_step for the largest batch of `episodes`."""
    if not episodes:
        raise ValueError("step_memory needs at least one episode to shape the batch")
    model = model or TokenPolicy(Policy(policy_config))
    mesh = data_mesh(config.devices)
    largest = sorted(episodes, key=lambda e: (e.num_steps, e.num_options), reverse=True)[: config.batch_size]
    buckets = (capped_buckets(config.step_buckets, policy_config.max_steps), config.option_buckets)
    one_batch = dataclasses.replace(config, seed=None)
    batch = next(step_batches(model, largest, one_batch, 0, buckets, mesh))
    example = jax.tree.map(lambda x: x[0], batch)

    def make_state() -> TrainState:
        params = model.init(example, jax.random.key(0))
        return TrainState.create(
            apply_fn=model,
            params=params,
            tx=make_optimizer(config.optimizer, params),
            model_state=model.init_state(params),
            loss_average=config.loss_average,
            frozen=config.optimizer.frozen,
        )

    replicated = NamedSharding(mesh, PartitionSpec())
    abstract = jax.tree.map(
        lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=replicated, weak_type=s.weak_type),
        jax.eval_shape(make_state),
    )
    compiled = train_step.lower(abstract, batch, jax.random.key(0)).compile()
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


def format_memory(figures: dict[str, Any]) -> str:
    """One line per figure, in MiB."""
    rows = [f"{name:>12}: {figures[name] / 2**20:10.1f} MiB" for name in (*FIGURES, "parameters")]
    return "\n".join(rows)
