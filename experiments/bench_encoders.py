"""Encoder speed: the jitted Flax forward against HF PyTorch eager on the same inputs and weights.

    python experiments/bench_encoders.py   # default ViLT config; writes experiments/results/bench_encoders.md

Each (framework, batch) runs in its own subprocess so that peak memory (max RSS) is its own. Inputs:
384x384 images and 40 text tokens; random weights saved once with save_pretrained.
"""

import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
BATCHES = (1, 8)
REPEATS = 10


def inputs(batch):
    rng = np.random.default_rng(0)
    return {
        "input_ids": rng.integers(1000, 30000, size=(batch, 40)),
        "attention_mask": np.ones((batch, 40), np.int64),
        "token_type_ids": np.zeros((batch, 40), np.int64),
        "pixel_values": rng.normal(size=(batch, 3, 384, 384)).astype(np.float32),
        "pixel_mask": np.ones((batch, 384, 384), np.int64),
    }


def run_torch(folder, batch):
    import torch
    from transformers import ViltModel

    torch.set_num_threads(os.cpu_count())
    model = ViltModel.from_pretrained(folder).eval()
    x = {k: torch.from_numpy(v) for k, v in inputs(batch).items()}
    times = []
    with torch.no_grad():
        t0 = time.perf_counter()
        out = model(**x).pooler_output.numpy()
        first = time.perf_counter() - t0
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            model(**x)
            times.append(time.perf_counter() - t0)
    return {"median_ms": 1e3 * np.median(times), "first_call_s": first, "pooler": out.tolist()}


def run_jax(folder, batch, dtype):
    import jax
    import jax.numpy as jnp

    from jaxnav.encoders import load_encoder

    enc = load_encoder(folder, dtype=jnp.bfloat16 if dtype == "bfloat16" else jnp.float32)
    x = inputs(batch)
    t0 = time.perf_counter()
    out = jax.block_until_ready(enc.forward(**x))["pooler_output"]
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        jax.block_until_ready(enc.forward(**x))
        times.append(time.perf_counter() - t0)
    return {
        "median_ms": 1e3 * np.median(times),
        "first_call_s": compile_s,
        "pooler": np.asarray(out, np.float32).tolist(),
    }


def child(kind, folder, batch):
    result = run_torch(folder, batch) if kind == "torch" else run_jax(folder, batch, kind.split("-")[1])
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(result))


def main():
    import torch
    from transformers import ViltConfig, ViltModel

    folder = tempfile.mkdtemp()
    torch.manual_seed(0)
    ViltModel(ViltConfig()).save_pretrained(folder)
    results = {}
    for batch in BATCHES:
        for kind in ("torch", "jax-float32", "jax-bfloat16"):
            out = subprocess.run(
                [sys.executable, __file__, kind, folder, str(batch)], capture_output=True, text=True, check=True
            )
            results[(kind, batch)] = json.loads(out.stdout.strip().splitlines()[-1])
    lines = [
        f"CPU: {platform.machine()}, {os.cpu_count()} cores; ViLT default config (d=768, 12 layers), 384x384 + 40 "
        f"tokens; median of {REPEATS}",
        "",
        "| batch | HF PyTorch eager | Flax jit fp32 | Flax jit bf16 | Flax fp32 / PyTorch | compile fp32 "
        "| peak RSS torch / jax fp32 | bf16 max abs error (pooler) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for batch in BATCHES:
        t, f, h = (results[(k, batch)] for k in ("torch", "jax-float32", "jax-bfloat16"))
        err32 = np.abs(np.array(f["pooler"]) - np.array(t["pooler"])).max()
        err16 = np.abs(np.array(h["pooler"]) - np.array(f["pooler"])).max()
        lines.append(
            f"| {batch} | {t['median_ms']:.0f} ms | {f['median_ms']:.0f} ms | {h['median_ms']:.0f} ms "
            f"| {f['median_ms'] / t['median_ms']:.2f} | {f['first_call_s']:.1f} s "
            f"| {t['peak_rss_mb']:.0f} / {f['peak_rss_mb']:.0f} MB | {err16:.1e} (fp32 vs torch {err32:.1e}) |"
        )
    table = "\n".join(lines)
    print(table)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "bench_encoders.md"), "w") as f:
        f.write(table + "\n")


if __name__ == "__main__":
    if len(sys.argv) == 4:
        child(sys.argv[1], sys.argv[2], int(sys.argv[3]))
    else:
        main()
