"""Memory added by loading the default ViLT and running its first forward: jaxnav's load_encoder against
transformers' ViltModel.from_pretrained, each in a fresh process.

    python experiments/bench_loading_memory.py      # -> results/bench_loading_memory.md

transformers memory-maps safetensors, so its weights become resident only on the first forward: both
sides are measured after one forward (batch 1, 384x384, 40 tokens). Added memory = the process's peak
RSS (VmHWM) at the end minus its RSS once the libraries are imported (and JAX's CPU backend started).
The two kinds alternate, ROUNDS processes each; min and median reported.
"""

import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from common import save_table

ROUNDS = 3


def rss_mb(field: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {field} in /proc/self/status")


def inputs() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "input_ids": rng.integers(1000, 30000, size=(1, 40)),
        "pixel_values": rng.normal(size=(1, 3, 384, 384)).astype(np.float32),
    }


def child(kind: str, folder: str) -> None:
    if kind == "torch":
        import torch
        from transformers import ViltModel

        torch.set_num_threads(os.cpu_count())
        before = rss_mb("VmRSS")
        model = ViltModel.from_pretrained(folder).eval()
        with torch.no_grad():
            model(**{k: torch.from_numpy(v) for k, v in inputs().items()})
    else:
        import jax

        from jaxnav.encoders import load_encoder

        jax.devices()  # the backend started, as torch's is by its import: no model memory in either
        before = rss_mb("VmRSS")
        enc = load_encoder(folder)
        jax.block_until_ready(enc.forward(**inputs()).pooler_output)
    print(json.dumps({"added_mb": rss_mb("VmHWM") - before, "before_mb": before}))


def main() -> None:
    import torch
    from transformers import ViltConfig, ViltModel

    folder = tempfile.mkdtemp()
    torch.manual_seed(0)
    ViltModel(ViltConfig()).save_pretrained(folder)
    weights_mb = os.path.getsize(os.path.join(folder, "model.safetensors")) / 2**20
    added = {"torch": [], "jax": []}
    for _ in range(ROUNDS):
        for kind in added:
            out = subprocess.run(
                [sys.executable, __file__, "--child", kind, folder], capture_output=True, text=True, check=True
            )
            added[kind].append(json.loads(out.stdout.strip().splitlines()[-1])["added_mb"])
    t, j = (np.array(added[k]) for k in ("torch", "jax"))
    lines = [
        f"Default ViLT ({weights_mb:.0f} MB of float32 safetensors), load + first forward (batch 1, 384x384, 40 "
        f"tokens), {os.cpu_count()} cores; MB of peak RSS added after the imports, min / median of {ROUNDS} fresh "
        "processes each, alternating",
        "",
        "| loader | added peak RSS (min / median) | ratio to transformers (min, median) |",
        "|---|---|---|",
        f"| transformers `ViltModel.from_pretrained` + forward | {t.min():.0f} / {np.median(t):.0f} MB | 1.00 |",
        f"| jaxnav `load_encoder` + forward | {j.min():.0f} / {np.median(j):.0f} MB "
        f"| {j.min() / t.min():.2f}, {np.median(j) / np.median(t):.2f} |",
    ]
    save_table("bench_loading_memory", lines)


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        child(sys.argv[2], sys.argv[3])
    else:
        main()
