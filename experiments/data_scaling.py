"""Closed-loop success against the number of demonstration episodes (frozen random-init encoder).

python experiments/data_scaling.py            # office-real, 75/150/300/600 episodes: ~15 min on 2 cores
python experiments/data_scaling.py --full     # 10/30/100/300/1000 episodes (the range the paper asks for): ~1 h
python experiments/data_scaling.py --quick    # a smoke-test size (a minute)
python experiments/data_scaling.py --tiny     # 2 and 4 episodes, one closed-loop episode: the test suite's size

Writes experiments/results/data_scaling.{md,json}. Every size trains on the first N episodes of one
collection (seeds 0..N-1; 80/20 split), with the demo's policy settings, and is evaluated on the same
held-out seeds (10000...) against the expert. The encoder is random-init (no weights can be
downloaded here), so the token carries the prompt only as well as a random ViLT mixes it in.
"""

import argparse
import json
import os
import platform
import shutil

from common import save_json, save_table

from jaxnav.data.episodes import collect
from jaxnav.eval.closed_loop import EvalConfig, evaluate_closed_loop
from jaxnav.train.config import RunConfig
from jaxnav.train.demonstrations import train_on_demonstrations


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tiny", action="store_true", help="a seconds-long size, for the test suite")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--scene", default="office-real")
    parser.add_argument("--encoder", default="random:vilt-small")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "data_scaling"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    size = "tiny" if args.tiny else "quick" if args.quick else "full" if args.full else "default"
    sizes, epochs, episodes = ((10, 20), 10, 4) if args.quick else ((75, 150, 300, 600), 120, 40)
    if args.tiny:
        sizes, epochs, episodes = (2, 4), 6, 1
    if args.full:
        sizes = (10, 30, 100, 300, 1000)
    encoder = "random:vilt-tiny" if args.quick or args.tiny else args.encoder
    data = os.path.join(args.out, "data", args.scene)
    collect(args.scene, max(sizes), data, seed=0, workers=args.workers, progress=not args.tiny)
    small = {"d_model": 32, "layers": 1, "heads": 2} if args.tiny else {}
    rows = []
    for n in sizes:
        run = os.path.join(args.out, f"run-{n}")
        shutil.rmtree(run, ignore_errors=True)
        cfg = RunConfig.of(
            data=(data,), encoder=encoder, out=run, epochs=epochs, max_episodes=n, progress=False, **small
        )
        trained = train_on_demonstrations(cfg)
        ev = EvalConfig(run=run, scene=args.scene, episodes=episodes, seed=10_000, workers=args.workers, progress=False)
        report = evaluate_closed_loop(ev)
        by = report["policy"]["by_template"]
        unconditional = [t for t in ("goto", "sequence") if t in by]
        n_unc = sum(by[t]["episodes"] for t in unconditional)
        rows.append(
            {
                "episodes": n,
                "train_episodes": trained.train_episodes,
                "val_step_accuracy": trained.fit.history[-1].get("val", {}).get("step_accuracy"),
                "success_rate": report["policy"]["success_rate"],
                "unconditional_success": (
                    sum(by[t]["success_rate"] * by[t]["episodes"] for t in unconditional) / n_unc if n_unc else None
                ),
                "by_template": by,
            }
        )
        print(rows[-1], flush=True)
    setting = {
        "size": size,
        "scene": args.scene,
        "encoder": encoder,
        "policy": "d 32, 1 layer, 2 heads" if args.tiny else "demo defaults (d 128, 3 layers, 4 heads)",
        "epochs": epochs,
        "eval_episodes": episodes,
        "eval_seed": 10_000,
        "device": f"CPU {platform.machine()}, {os.cpu_count()} cores",
    }
    templates = sorted({t for r in rows for t in r["by_template"]})
    lines = [
        f"Setting: {json.dumps(setting)}",
        "",
        "| episodes | val step acc | success | unconditional (goto + sequence) | " + " | ".join(templates) + " |",
        "|---|---|---|---|" + "---|" * len(templates),
    ]
    for r in rows:
        cells = [f"{r['by_template'][t]['success_rate']:.2f}" if t in r["by_template"] else "-" for t in templates]
        lines.append(
            f"| {r['episodes']} | {_fmt(r['val_step_accuracy'], 3)} | {r['success_rate']:.2f} | "
            f"{_fmt(r['unconditional_success'], 2)} | " + " | ".join(cells) + " |"
        )
    name = "data_scaling" + ("" if size == "default" else f"_{size}")
    save_table(name, lines)
    save_json(name, {"setting": setting, "rows": rows})


def _fmt(x: float | None, digits: int) -> str:
    """x to `digits` decimals, or "-" where there was nothing to measure (no validation episode, say)."""
    return "-" if x is None else f"{x:.{digits}f}"


if __name__ == "__main__":
    main()
