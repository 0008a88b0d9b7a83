"""Encoder speed: the jitted Flax forward beside HF PyTorch eager, interleaved in one process.

    python experiments/bench_encoders.py        # ViLT and FLAVA, default configs -> results/bench_encoders.md
    python experiments/bench_encoders.py --xla  # XLA CPU flags against torch (ViLT) -> results/bench_encoder_flags.md

Per model, one process loads the same random weights (save_pretrained once) into torch fp32, torch bf16
(the model cast to bfloat16: AMX on CPUs that have it), Flax fp32 and Flax bf16 (bf16 compute, fp32
parameters), then runs them in turn, round after round, so that whatever else the machine does falls on
all of them alike. Reported: min and median over the rounds, the first call (compile for Flax), the
largest difference from torch fp32, and the load average before and after. Inputs: 40 text tokens and
384x384 images (ViLT) or 224x224 (FLAVA).
"""

import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np
from common import save_table

BATCHES = (1, 8)
ROUNDS = 7
SIDE = {"vilt": 384, "flava": 224}
XLA_VARIANTS = {
    "default": "",
    "oneDNN": "--xla_cpu_use_onednn=true",
    "oneDNN dot fusions": "--xla_cpu_use_onednn=true --xla_cpu_experimental_onednn_fusion_type=LIBRARY_FUSION_TYPE_DOT",
    "no XNNPACK": "--xla_cpu_use_xnnpack=false",
    "XNNPACK": "--xla_cpu_use_xnnpack=true",
    "XNNPACK dot fusions": "--xla_cpu_experimental_xnn_fusion_type=LIBRARY_FUSION_TYPE_DOT",
    "XNNPACK greedy graph fusion": "--xla_cpu_experimental_xnn_graph_fusion_mode=XNN_GRAPH_FUSION_MODE_GREEDY",
    "YNNPACK dot fusions": "--xla_cpu_experimental_ynn_fusion_type=LIBRARY_FUSION_TYPE_DOT",
    "fast-runtime preset": "--xla_cpu_opt_preset=CPU_OPT_PRESET_FAST_RUNTIME",
    "512-bit vectors": "--xla_cpu_prefer_vector_width=512",
}


def inputs(model: str, batch: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    x = {
        "input_ids": rng.integers(1000, 30000, size=(batch, 40)),
        "attention_mask": np.ones((batch, 40), np.int64),
        "token_type_ids": np.zeros((batch, 40), np.int64),
        "pixel_values": rng.normal(size=(batch, 3, SIDE[model], SIDE[model])).astype(np.float32),
    }
    if model == "vilt":
        x["pixel_mask"] = np.ones((batch, SIDE[model], SIDE[model]), np.int64)
    return x


def token(model: str, out) -> np.ndarray:
    """ViLT's pooler_output, FLAVA's multimodal_embeddings[:, 0], as float32 numpy."""
    value = out["pooler_output"] if model == "vilt" else out["multimodal_embeddings"][:, 0]
    return np.asarray(value.float().numpy() if hasattr(value, "float") else value, np.float32)


def variants(model: str, folder: str, names: tuple[str, ...]):
    """name -> call(inputs) -> token [B, d] as float32 numpy, for each variant named."""
    import jax
    import jax.numpy as jnp
    import torch
    from transformers import FlavaModel, ViltModel

    from jaxnav.encoders import load_encoder

    torch.set_num_threads(os.cpu_count())
    out = {}
    hf = {"vilt": ViltModel, "flava": FlavaModel}[model]
    for name in names:
        if name.startswith("torch"):
            dtype = torch.bfloat16 if name.endswith("bf16") else torch.float32
            net = hf.from_pretrained(folder, dtype=dtype).eval()

            def call(x, net=net, dtype=dtype):
                t = {
                    k: torch.from_numpy(v).to(dtype) if v.dtype == np.float32 else torch.from_numpy(v)
                    for k, v in x.items()
                }
                with torch.no_grad():
                    return token(model, net(**t))

        else:
            enc = load_encoder(folder, dtype=jnp.bfloat16 if name.endswith("bf16") else jnp.float32)

            def call(x, enc=enc):
                return token(model, jax.block_until_ready(enc.forward(**x)))

        out[name] = call
    return out


def measure(model: str, folder: str, names: tuple[str, ...]) -> dict:
    calls = variants(model, folder, names)
    load = [os.getloadavg()[0]]
    rows = {}
    for batch in BATCHES:
        x = inputs(model, batch)
        first, tokens = {}, {}
        for name, call in calls.items():
            t0 = time.perf_counter()
            tokens[name] = call(x)
            first[name] = time.perf_counter() - t0
        times = {name: [] for name in calls}
        for _ in range(ROUNDS):
            for name, call in calls.items():
                t0 = time.perf_counter()
                call(x)
                times[name].append(1e3 * (time.perf_counter() - t0))
        ref = tokens[names[0]]
        rows[batch] = {
            name: {
                "min_ms": min(times[name]),
                "median_ms": float(np.median(times[name])),
                "first_s": first[name],
                "max_abs_diff": float(np.abs(tokens[name] - ref).max()),
            }
            for name in calls
        }
    load.append(os.getloadavg()[0])
    return {"rows": rows, "load": load}


def child(model: str, folder: str, names: str) -> None:
    print(json.dumps(measure(model, folder, tuple(names.split(",")))))


def run_child(model: str, folder: str, names: tuple[str, ...], xla_flags: str = "") -> dict:
    env = {**os.environ, "XLA_FLAGS": xla_flags}
    out = subprocess.run(
        [sys.executable, __file__, "--child", model, folder, ",".join(names)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def save_default(model: str) -> str:
    import torch
    from transformers import FlavaConfig, FlavaModel, ViltConfig, ViltModel

    folder = tempfile.mkdtemp()
    torch.manual_seed(0)
    cfg, cls = {"vilt": (ViltConfig, ViltModel), "flava": (FlavaConfig, FlavaModel)}[model]
    cls(cfg()).save_pretrained(folder)
    return folder


def cell(r: dict) -> str:
    return f"{r['min_ms']:.0f} / {r['median_ms']:.0f}"


def main() -> None:
    names = ("torch fp32", "torch bf16", "flax fp32", "flax bf16")
    lines = [
        f"CPU: {platform.machine()}, {os.cpu_count()} cores; default configs (ViLT 384x384, FLAVA 224x224), 40 text "
        f"tokens; ms as min / median of {ROUNDS} interleaved rounds; compared: ViLT pooler_output, FLAVA "
        "multimodal_embeddings[:, 0]; diff = max |x - torch fp32|",
        "",
        "| model | batch | torch fp32 | torch bf16 | Flax fp32 | Flax bf16 | Flax fp32 / torch fp32 (min, median) "
        "| Flax compile | diff Flax fp32 / torch bf16 / Flax bf16 | load avg before, after |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for model in ("vilt", "flava"):
        res = run_child(model, save_default(model), names)
        for batch, r in res["rows"].items():
            t, tb, f, fb = (r[n] for n in names)
            lines.append(
                f"| {model} | {batch} | {cell(t)} | {cell(tb)} | {cell(f)} | {cell(fb)} "
                f"| {f['min_ms'] / t['min_ms']:.2f}, {f['median_ms'] / t['median_ms']:.2f} | {f['first_s']:.1f} s "
                f"| {f['max_abs_diff']:.1e} / {tb['max_abs_diff']:.1e} / {fb['max_abs_diff']:.1e} "
                f"| {res['load'][0]:.2f}, {res['load'][1]:.2f} |"
            )
    save_table("bench_encoders", lines)


def main_flags() -> None:
    """XLA CPU flag variants, a process each, against torch fp32 on the default ViLT."""
    folder = save_default("vilt")
    lines = [
        f"CPU: {platform.machine()}, {os.cpu_count()} cores; the default ViLT, 384x384, 40 text tokens; ms as min / "
        f"median of {ROUNDS} rounds, torch fp32 and Flax fp32 interleaved in each variant's own process",
        "",
        "| XLA_FLAGS | batch | torch fp32 | Flax fp32 | Flax / torch (min, median) | diff | load avg |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, flags in XLA_VARIANTS.items():
        try:
            res = run_child("vilt", folder, ("torch fp32", "flax fp32"), flags)
        except subprocess.CalledProcessError as e:
            reason = (e.stderr.strip().splitlines() or ["no message"])[-1][:100]
            lines.append(f"| {label} `{flags}` | | | | fails: {reason} | | |")
            continue
        for batch, r in res["rows"].items():
            t, f = r["torch fp32"], r["flax fp32"]
            lines.append(
                f"| {label} `{flags}` | {batch} | {cell(t)} | {cell(f)} "
                f"| {f['min_ms'] / t['min_ms']:.2f}, {f['median_ms'] / t['median_ms']:.2f} "
                f"| {f['max_abs_diff']:.1e} | {res['load'][0]:.2f}, {res['load'][1]:.2f} |"
            )
    save_table("bench_encoder_flags", lines)


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        child(*sys.argv[2:])
    else:
        main_flags() if "--xla" in sys.argv else main()
