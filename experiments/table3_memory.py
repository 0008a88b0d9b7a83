"""The paper's Table 3: training memory at batch size 1, by XLA's analysis of the compiled step.

    python experiments/table3_memory.py           # ViLT and FLAVA (HF's default sizes) x 6/7/8 layers: ~10 min
    python experiments/table3_memory.py --quick   # tiny encoders, a smoke test
    python experiments/table3_memory.py --vilt dandelin/vilt-b32-mlm --flava facebook/flava-full   # real weights

Writes experiments/results/table3_memory.{md,json}. For each encoder and GPT depth (d = 768, 12 heads,
as the paper), the step `jaxnav train --memory` compiles: the policy on cached tokens (frozen encoder)
and the encoder and policy trained together (fine-tuned), in fp32 and bf16, at batch 1 with the
longest episode of a small office-real collection. The weights do not change the figures, so the
random-init presets of HF's default configs stand in for the hub checkpoints here. XLA's analysis is
of the CPU compile on this machine; a GPU compile differs in its temporaries (other fusions and
workspace), and no GPU was available to measure device memory.
"""

import argparse
import dataclasses
import os
import platform

import jax
from common import experiment_size, save_json, save_table, size_flags

from jaxnav.data.episodes import collect
from jaxnav.train.config import RunConfig
from jaxnav.train.demonstrations import training_memory

PAPER = "the paper: every setting trains at batch size 1 on one 8 GB GPU"
GIB = 2**30


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/table3_memory.yaml)."""

    encoders: dict[str, str]  # the table's name: random:<preset>, a folder or a hub id
    layers: tuple[int, ...]  # GPT depths
    d_model: int  # the policy's width
    heads: int  # the policy's attention heads
    dtypes: tuple[str, ...]  # compute dtypes of each step


def main() -> None:
    parser = argparse.ArgumentParser()
    size_flags(parser, "table3_memory")
    parser.add_argument("--vilt", help="overrides the size's ViLT")
    parser.add_argument("--flava", help="overrides the size's FLAVA")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "table3"))
    parser.add_argument("--data", help="an office-real collection to shape the batch (default: collect 4 episodes)")
    args = parser.parse_args()
    size, sized = experiment_size("table3_memory", Size, args, default="default")
    given = {"ViLT": args.vilt, "FLAVA": args.flava}
    encoders = {name: given[name] or weights for name, weights in sized.encoders.items()}
    layers, width, heads, dtypes = sized.layers, sized.d_model, sized.heads, sized.dtypes
    data = args.data or os.path.join(args.out, "data", "office-real")
    if not args.data:
        collect("office-real", 4, data, seed=0, progress=False)
    rows = []
    for name, encoder in encoders.items():
        for n_layers in layers:
            for finetune in (False, True):
                for dtype in dtypes:
                    cfg = RunConfig.of(
                        data=(data,),
                        encoder=encoder,
                        layers=n_layers,
                        d_model=width,
                        heads=heads,
                        batch_size=1,
                        finetune=finetune,
                        dtype=dtype,
                        progress=False,
                    )
                    figures = training_memory(cfg)
                    rows.append(
                        {"encoder": name, "weights": encoder, "layers": n_layers, "finetuned": finetune, "dtype": dtype}
                        | figures
                    )
                    print(rows[-1], flush=True)
    setting = {
        "policy": f"d {width}, {heads} heads",
        "batch": f"1 episode of the longest length in the collection (steps: {rows[0]['batch']['steps']})",
        "optimizer": "AdamW (two moments per trained parameter), gradient clipping",
        "device": f"XLA CPU compile, {platform.processor() or platform.machine()}, jax {jax.__version__}",
        "paper": PAPER,
    }
    name = "table3_memory" + ("" if size == "default" else f"_{size}")
    save_json(name, {"setting": setting, "rows": rows})
    save_table(name, table(rows, setting))


def table(rows: list[dict], setting: dict) -> list[str]:
    """The markdown table; "fits" compares the total with 8 GiB (a consumer "8 GB" card's 8192 MiB)."""
    lines = [
        "| encoder | GPT layers | training | dtype | parameters | arguments | temporaries | total | fits 8 GiB |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['encoder']} | {r['layers']} | {'fine-tuned' if r['finetuned'] else 'frozen (tokens)'} "
            f"| {r['dtype']} "
            f"| {r['parameters'] / GIB:.3f} GiB | {r['arguments'] / GIB:.3f} GiB | {r['temporaries'] / GIB:.3f} GiB "
            f"| {r['total'] / GIB:.3f} GiB | {'yes' if r['total'] < 8 * GIB else 'no'} |"
        )
    lines += ["", "Setting: " + "; ".join(f"{k}: {v}" for k, v in setting.items()) + "."]
    return lines


if __name__ == "__main__":
    main()
