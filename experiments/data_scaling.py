"""Closed-loop success against the number of demonstration episodes: a frozen random-init encoder, and
the same encoder pretrained in-domain on those episodes' image-text pairs.

python experiments/data_scaling.py            # office-real, 75/150/300/600 episodes: ~15 min on 2 cores
python experiments/data_scaling.py --full     # 10/30/100/300/1000 episodes (the range the paper asks for): ~1 h
python experiments/data_scaling.py --quick    # a smoke-test size (a minute)
python experiments/data_scaling.py --tiny     # 2 and 4 episodes, one closed-loop episode: the test suite's size

Writes experiments/results/data_scaling.{md,json}. Every size trains on the first N episodes of one
collection (seeds 0..N-1; 80/20 split), with the demo's policy settings, and is evaluated on the same
held-out seeds (10000...) against the expert. The encoder is random-init (no weights can be
downloaded here), so the token carries the prompt only as well as a random ViLT mixes it in; the
"in-domain" arm first pretrains it (`jaxnav encoder pretrain`, self-supervised) on the pairs of the same
N episodes and every waypoint, so no arm sees more of the building than its demonstrations.
"""

import argparse
import dataclasses
import json
import os
import platform
import shutil
from typing import Any

from common import experiment_size, in_domain_encoder, save_json, save_table, size_flags, task_success

from jaxnav.data.episodes import collect
from jaxnav.eval.closed_loop import EvalConfig, evaluate_closed_loop
from jaxnav.train.config import RunConfig
from jaxnav.train.demonstrations import train_on_demonstrations


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/data_scaling.yaml)."""

    encoder: str  # random:<preset>, a folder or a hub id
    sizes: tuple[int, ...]  # the numbers of episodes trained on, each the first N of one collection
    eval_episodes: int  # closed-loop episodes on held-out seeds
    run: dict[str, Any]  # RunConfig settings of every run
    pretrain: dict[str, Any] | None = None  # PretrainConfig settings of the in-domain arm (None: no such arm)


def main() -> None:
    parser = argparse.ArgumentParser()
    size_flags(parser, "data_scaling")
    parser.add_argument("--scene", default="office-real")
    parser.add_argument("--encoder", help="overrides the size's encoder")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "data_scaling"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    size, sized = experiment_size("data_scaling", Size, args, default="default")
    sizes, episodes, encoder = sized.sizes, sized.eval_episodes, args.encoder or sized.encoder
    data = os.path.join(args.out, "data", args.scene)
    collect(args.scene, max(sizes), data, seed=0, workers=args.workers, progress=size != "tiny")
    rows = []
    for n in sizes:
        arms = {"random": encoder}
        if sized.pretrain is not None:
            folder = os.path.join(args.out, f"encoder-in-domain-{n}")
            arms["in-domain"] = in_domain_encoder(encoder, [data], folder, sized.pretrain, episodes=n)
        for arm, weights in arms.items():
            rows.append({"encoder": arm, **one_size(args, sized, data, weights, n, f"run-{arm}-{n}")})
            print(rows[-1], flush=True)
    cfg = RunConfig.of(data=(data,), **sized.run)
    setting = {
        "size": size,
        "scene": args.scene,
        "encoder": encoder,
        "in-domain pretraining": sized.pretrain,
        "policy": f"d {cfg.policy.d_model}, {cfg.policy.n_layers} layer{'s' * (cfg.policy.n_layers != 1)}, "
        f"{cfg.policy.n_heads} heads",
        "epochs": cfg.train.epochs,
        "eval_episodes": episodes,
        "eval_seed": 10_000,
        "device": f"CPU {platform.machine()}, {os.cpu_count()} cores",
    }
    templates = sorted({t for r in rows for t in r["by_template"]})
    lines = [
        f"Setting: {json.dumps(setting)}",
        "",
        "| encoder | episodes | val step acc | success | unconditional (goto + sequence) | "
        + " | ".join(templates)
        + " |",
        "|---|---|---|---|---|" + "---|" * len(templates),
    ]
    for r in rows:
        cells = [f"{r['by_template'][t]['success_rate']:.2f}" if t in r["by_template"] else "-" for t in templates]
        lines.append(
            f"| {r['encoder']} | {r['episodes']} | {_fmt(r['val_step_accuracy'], 3)} | {r['success_rate']:.2f} | "
            f"{_fmt(r['unconditional_success'], 2)} | " + " | ".join(cells) + " |"
        )
    name = "data_scaling" + ("" if size == "default" else f"_{size}")
    save_table(name, lines)
    save_json(name, {"setting": setting, "rows": rows})


def one_size(args: argparse.Namespace, sized: Size, data: str, encoder: str, n: int, name: str) -> dict:
    """A policy trained on the first n episodes with `encoder`, driven on the held-out seeds."""
    run = os.path.join(args.out, name)
    shutil.rmtree(run, ignore_errors=True)
    cfg = RunConfig.of(data=(data,), encoder=encoder, out=run, max_episodes=n, progress=False, **sized.run)
    trained = train_on_demonstrations(cfg)
    ev = EvalConfig(
        run=run, scene=args.scene, episodes=sized.eval_episodes, seed=10_000, workers=args.workers, progress=False
    )
    by = evaluate_closed_loop(ev)["policy"]["by_template"]
    success = task_success(by)
    return {
        "episodes": n,
        "weights": encoder,
        "train_episodes": trained.train_episodes,
        "val_step_accuracy": trained.fit.history[-1].get("val", {}).get("step_accuracy"),
        "success_rate": success["overall"],
        "unconditional_success": success["unconditional"] if {"goto", "sequence"} & set(by) else None,
        "by_template": by,
    }


def _fmt(x: float | None, digits: int) -> str:
    """x to `digits` decimals, or "-" where there was nothing to measure (no validation episode, say)."""
    return "-" if x is None else f"{x:.{digits}f}"


if __name__ == "__main__":
    main()
