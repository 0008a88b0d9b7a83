"""Data parallelism through `jax.sharding`: one mesh axis ("data") over the devices, the batch split on
its batch axis, parameters and optimizer state replicated.

    mesh = data_mesh()                    # every visible device; data_mesh(2) for the first two
    state = replicate(state, mesh)
    batch = shard_batch(host_batch, mesh)  # arrays [A, B, ...]: A micro-batches of B rows each

jit then runs the same program on every device; sums over the batch (loss, gradients, metrics) become
all-reduces that XLA inserts, so a step on N devices computes what it computes on one.

Several hosts: call `initialize_distributed()` first (it does nothing unless the usual variables are
set), then every process builds the same global batch order and passes only the rows its own devices
hold (`local_rows`); `shard_batch` assembles the global array from each process's part.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

DATA_AXIS = "data"

# Set by the launcher (SLURM, Kubernetes, a hand-written script); read here and passed to jax.distributed.
DISTRIBUTED_ENV = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")


def initialize_distributed() -> bool:
    """jax.distributed.initialize() when JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID are
    set (a multi-host launch); returns whether it did. A single process needs nothing."""
    if not all(os.environ.get(k) for k in DISTRIBUTED_ENV):
        return False
    # CPU processes need a collectives backend to all-reduce across hosts; accelerators bring their own.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=os.environ["JAX_COORDINATOR_ADDRESS"],
        num_processes=int(os.environ["JAX_NUM_PROCESSES"]),
        process_id=int(os.environ["JAX_PROCESS_ID"]),
    )
    return True


def data_mesh(devices: int | None = None) -> Mesh:
    """A 1-D mesh over the first `devices` visible devices (all of them by default)."""
    available = jax.devices()
    n = len(available) if devices is None else devices
    if not 1 <= n <= len(available):
        raise ValueError(f"asked for {devices} devices but {len(available)} are visible: {available}")
    return Mesh(np.asarray(available[:n]), (DATA_AXIS,))


def replicate(tree: Any, mesh: Mesh) -> Any:
    """Every leaf on every device of the mesh."""
    return jax.device_put(tree, NamedSharding(mesh, PartitionSpec()))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Arrays [A, B, ...]: micro-batch axis A whole on every device, batch axis B split over the mesh."""
    return NamedSharding(mesh, PartitionSpec(None, DATA_AXIS))


def round_to_devices(rows: int, mesh: Mesh) -> int:
    """The smallest multiple of the mesh's device count that holds `rows`."""
    n = mesh.devices.size
    return -(-rows // n) * n


def local_rows(rows: int, mesh: Mesh) -> slice:
    """The rows of a batch axis of `rows` that this process's devices hold (all of them on one host)."""
    per_device = rows // mesh.devices.size
    mine = [i for i, d in enumerate(mesh.devices.flat) if d.process_index == jax.process_index()]
    return slice(mine[0] * per_device, (mine[-1] + 1) * per_device)


def shard_batch(
    batch: dict[str, np.ndarray], mesh: Mesh, global_rows: int | None = None, local_rows: int | None = None
) -> dict[str, jax.Array]:
    """Host arrays [A, B_local * k, ...] -> global arrays [A, B * k, ...] split on axis 1 over the mesh.

    Most arrays have one entry per row (k = 1); a fine-tuning batch's state inputs have one per row and
    step (k = T, rows' steps contiguous), so each device still gets the entries of its own rows. On one
    host B_local = B; on several, each process passes its share of the rows (`local_rows`, of this
    module's function of that name) and `global_rows` = B."""
    sharding = batch_sharding(mesh)
    if jax.process_count() == 1:
        return jax.device_put(batch, sharding)
    if global_rows is None or local_rows is None or global_rows % local_rows:
        raise ValueError(f"several processes need global_rows and local_rows, got {global_rows}, {local_rows}")
    processes = global_rows // local_rows  # every process holds an equal share of the rows
    return {
        k: jax.make_array_from_process_local_data(sharding, v, (v.shape[0], v.shape[1] * processes, *v.shape[2:]))
        for k, v in batch.items()
    }
