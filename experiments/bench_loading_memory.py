"""Memory added by loading the default ViLT and running its first forward: jaxnav's load_encoder against
transformers' ViltModel.from_pretrained, each in a fresh process.

    python experiments/bench_loading_memory.py      # -> results/bench_loading_memory.md

transformers memory-maps safetensors, so its weights become resident only on the first forward: both
sides are measured after one forward (batch 1, 384x384, 40 tokens). Added memory = the process's peak
RSS (VmHWM) at the end minus its RSS once the libraries are imported (and JAX's CPU backend started).
jaxnav three ways: compiling the forward (no compilation cache), compiling it into a fresh persistent
cache (`jaxnav.enable_compilation_cache`: a machine's first run), and loading it from that cache (every
later run). The kinds alternate, ROUNDS processes each; min and median reported.
"""

import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from common import save_table

ROUNDS = 3
KINDS = {
    "torch": "transformers `ViltModel.from_pretrained` + forward",
    "jax": "jaxnav `load_encoder` + forward, compiled",
    "jax-writes-cache": "the same, compiled into a fresh compilation cache (a machine's first run)",
    "jax-cached": "the same, the forward loaded from that cache (later runs)",
}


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


def child(kind: str, folder: str, cache: str) -> None:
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

        from jaxnav import enable_compilation_cache
        from jaxnav.encoders import load_encoder

        if kind != "jax":
            enable_compilation_cache(cache)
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
    # The children compile with nothing cached, or with the cache named here: none inherited from outside.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION", "JAX_PERSISTENT", "JAXNAV_"))}
    added = {kind: [] for kind in KINDS}
    for _ in range(ROUNDS):
        with tempfile.TemporaryDirectory() as cache:
            for kind in added:  # jax-writes-cache fills the round's fresh cache, and jax-cached reads it
                out = subprocess.run(
                    [sys.executable, __file__, "--child", kind, folder, cache],
                    capture_output=True,
                    text=True,
                    check=True,
                    env=env,
                )
                added[kind].append(json.loads(out.stdout.strip().splitlines()[-1])["added_mb"])
    t = np.array(added["torch"])
    lines = [
        f"Default ViLT ({weights_mb:.0f} MB of float32 safetensors), load + first forward (batch 1, 384x384, 40 "
        f"tokens), {os.cpu_count()} cores; MB of peak RSS added after the imports, min / median of {ROUNDS} fresh "
        "processes each, alternating",
        "",
        "| loader | added peak RSS (min / median) | ratio to transformers (min, median) |",
        "|---|---|---|",
    ]
    for kind, label in KINDS.items():
        a = np.array(added[kind])
        lines.append(
            f"| {label} | {a.min():.0f} / {np.median(a):.0f} MB | {a.min() / t.min():.2f}, "
            f"{np.median(a) / np.median(t):.2f} |"
        )
    save_table("bench_loading_memory", lines)


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        child(*sys.argv[2:])
    else:
        main()
