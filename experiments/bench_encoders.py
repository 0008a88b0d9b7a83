"""Encoder speed: the jitted Flax forward against HF PyTorch eager on the same inputs and weights.

    python experiments/bench_encoders.py   # ViLT and FLAVA, default configs -> experiments/results/bench_encoders.md

Each (model, framework, batch) runs in its own subprocess so that peak memory (max RSS) is its own.
Inputs: 40 text tokens and 384x384 images (ViLT) or 224x224 (FLAVA); random weights saved once with
save_pretrained.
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
from common import save_table

BATCHES = (1, 8)
REPEATS = 10


MODELS = {"vilt": 384, "flava": 224}  # image side
OUTPUT = {"vilt": "pooler_output", "flava": "multimodal_embeddings"}  # what is compared, [:, 0] for FLAVA


def inputs(model, batch):
    rng = np.random.default_rng(0)
    side = MODELS[model]
    x = {
        "input_ids": rng.integers(1000, 30000, size=(batch, 40)),
        "attention_mask": np.ones((batch, 40), np.int64),
        "token_type_ids": np.zeros((batch, 40), np.int64),
        "pixel_values": rng.normal(size=(batch, 3, side, side)).astype(np.float32),
    }
    if model == "vilt":
        x["pixel_mask"] = np.ones((batch, side, side), np.int64)
    return x


def token(model, out):
    value = out[OUTPUT[model]] if isinstance(out, dict) else getattr(out, OUTPUT[model])
    value = np.asarray(value if not hasattr(value, "numpy") else value.numpy(), np.float32)
    return value[:, 0] if model == "flava" else value


def run_torch(model_name, folder, batch):
    import torch
    from transformers import FlavaModel, ViltModel

    torch.set_num_threads(os.cpu_count())
    model = {"vilt": ViltModel, "flava": FlavaModel}[model_name].from_pretrained(folder).eval()
    x = {k: torch.from_numpy(v) for k, v in inputs(model_name, batch).items()}
    times = []
    with torch.no_grad():
        t0 = time.perf_counter()
        out = token(model_name, model(**x))
        first = time.perf_counter() - t0
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            model(**x)
            times.append(time.perf_counter() - t0)
    return {"median_ms": 1e3 * np.median(times), "first_call_s": first, "pooler": out.tolist()}


def run_jax(model_name, folder, batch, dtype):
    import jax
    import jax.numpy as jnp

    from jaxnav.encoders import load_encoder

    enc = load_encoder(folder, dtype=jnp.bfloat16 if dtype == "bfloat16" else jnp.float32)
    x = inputs(model_name, batch)
    t0 = time.perf_counter()
    out = token(model_name, jax.block_until_ready(enc.forward(**x)))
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


def child(model, kind, folder, batch):
    result = run_torch(model, folder, batch) if kind == "torch" else run_jax(model, folder, batch, kind.split("-")[1])
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(result))


def main():
    import torch
    from transformers import FlavaConfig, FlavaModel, ViltConfig, ViltModel

    lines = [
        f"CPU: {platform.machine()}, {os.cpu_count()} cores; default configs (ViLT 384x384, FLAVA 224x224), 40 text "
        f"tokens; median of {REPEATS}; compared: ViLT pooler_output, FLAVA multimodal_embeddings[:, 0]",
        "",
        "| model | batch | HF PyTorch eager | Flax jit fp32 | Flax jit bf16 | Flax fp32 / PyTorch | compile fp32 "
        "| peak RSS torch / jax fp32 | max abs error fp32 vs torch / bf16 vs fp32 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for model, (cfg_cls, model_cls) in (("vilt", (ViltConfig, ViltModel)), ("flava", (FlavaConfig, FlavaModel))):
        folder = tempfile.mkdtemp()
        torch.manual_seed(0)
        model_cls(cfg_cls()).save_pretrained(folder)
        for batch in BATCHES:
            res = {}
            for kind in ("torch", "jax-float32", "jax-bfloat16"):
                out = subprocess.run(
                    [sys.executable, __file__, model, kind, folder, str(batch)],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                res[kind] = json.loads(out.stdout.strip().splitlines()[-1])
            t, f, h = res["torch"], res["jax-float32"], res["jax-bfloat16"]
            err32 = np.abs(np.array(f["pooler"]) - np.array(t["pooler"])).max()
            err16 = np.abs(np.array(h["pooler"]) - np.array(f["pooler"])).max()
            lines.append(
                f"| {model} | {batch} | {t['median_ms']:.0f} ms | {f['median_ms']:.0f} ms | {h['median_ms']:.0f} ms "
                f"| {f['median_ms'] / t['median_ms']:.2f} | {f['first_call_s']:.1f} s "
                f"| {t['peak_rss_mb']:.0f} / {f['peak_rss_mb']:.0f} MB | {err32:.1e} / {err16:.1e} |"
            )
    save_table("bench_encoders", lines)


if __name__ == "__main__":
    if len(sys.argv) == 5:
        child(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]))
    else:
        main()
