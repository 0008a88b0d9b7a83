"""The matrix products of a ViLT layer, alone: XLA's CPU GEMM (what the Flax encoder runs) beside torch's
and NumPy's, interleaved in one process.

    python experiments/bench_gemm.py      # -> results/bench_gemm.md

The Flax encoder trails torch fp32 on this CPU (experiments/bench_encoders.py); this isolates how much
of that is the GEMM library. Shapes: the default ViLT's 185 tokens (40 text + 145 image) x batch rows,
hidden 768, MLP 3072; a layer multiplies by four 768x768 weights (query, key, value, output) and the
two MLP weights. torch runs F.linear with the weight in its [out, in] layout; XLA and NumPy multiply
by the [in, out] kernel. The libraries take turns in blocks (a pause, an untimed call, then BLOCK timed
ones), ROUNDS rounds: taking turns call by call, one library's worker threads, still spinning, slowed
the next library's product; min and median over every timed call.
"""

import os
import platform
import time

import numpy as np
from common import save_table

ROUNDS = 5
BLOCK = 3
PAUSE_S = 0.5  # lets the last library's threads stop spinning
TOKENS, HIDDEN, MLP, LAYERS = 185, 768, 3072, 12
# (in, out, how many times a layer multiplies by a weight of that shape)
WEIGHTS = ((HIDDEN, HIDDEN, 4), (HIDDEN, MLP, 1), (MLP, HIDDEN, 1))


def products(rows: int, k: int, n: int) -> dict:
    """library -> a call computing x [rows, k] @ W [k, n], its result ready."""
    import jax
    import jax.numpy as jnp
    import torch

    rng = np.random.default_rng(0)
    x, w = rng.normal(size=(rows, k)).astype(np.float32), rng.normal(size=(k, n)).astype(np.float32)
    jx, jw = jnp.asarray(x), jnp.asarray(w)
    matmul = jax.jit(jnp.matmul)
    tx, tw = torch.from_numpy(x), torch.from_numpy(np.ascontiguousarray(w.T))
    return {
        "XLA (jax.jit)": lambda: matmul(jx, jw).block_until_ready(),
        "torch F.linear": lambda: torch.nn.functional.linear(tx, tw),
        "NumPy": lambda: x @ w,
    }


def main() -> None:
    import torch

    torch.set_num_threads(os.cpu_count())
    load = [os.getloadavg()[0]]
    lines = [
        f"CPU: {platform.machine()}, {os.cpu_count()} cores; fp32; ms as min / median of {ROUNDS} rounds of "
        f"{BLOCK} calls, the libraries in turn; a forward's total = a layer's six products x 12 layers (from the "
        "minima)",
        "",
        "| batch | x [rows, in] @ W [in, out] | XLA (jax.jit) | torch F.linear | NumPy | XLA / torch (min) |",
        "|---|---|---|---|---|---|",
    ]
    for batch in (1, 8):
        rows = TOKENS * batch
        total = {}
        for k, n, count in WEIGHTS:
            calls = products(rows, k, n)
            for call in calls.values():
                call()  # compiles XLA's, warms the others
            times = {name: [] for name in calls}
            for _ in range(ROUNDS):
                for name, call in calls.items():
                    time.sleep(PAUSE_S)
                    call()
                    for _ in range(BLOCK):
                        t0 = time.perf_counter()
                        call()
                        times[name].append(1e3 * (time.perf_counter() - t0))
            cells = " | ".join(f"{min(t):.2f} / {np.median(t):.2f}" for t in times.values())
            ratio = min(times["XLA (jax.jit)"]) / min(times["torch F.linear"])
            lines.append(f"| {batch} | [{rows}, {k}] @ [{k}, {n}] (x{count} a layer) | {cells} | {ratio:.2f} |")
            for name, t in times.items():
                total[name] = total.get(name, 0.0) + count * LAYERS * min(t)
        cells = " | ".join(f"{t:.0f}" for t in total.values())
        ratio = total["XLA (jax.jit)"] / total["torch F.linear"]
        lines.append(f"| {batch} | a forward's products, total | {cells} | {ratio:.2f} |")
    load.append(os.getloadavg()[0])
    lines += ["", f"Load average before, after: {load[0]:.2f}, {load[1]:.2f}"]
    save_table("bench_gemm", lines)


if __name__ == "__main__":
    main()
