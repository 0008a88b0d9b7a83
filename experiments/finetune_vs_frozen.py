"""Fine-tuning the encoder with the policy against a frozen encoder, and bf16 against fp32, in closed loop.

    python experiments/finetune_vs_frozen.py           # office-real, 150 episodes: ~25 min on 2 cores
    python experiments/finetune_vs_frozen.py --quick   # a smoke-test size (a few minutes)

Writes experiments/results/finetune_vs_frozen.{md,json,png}. Every arm trains on the same first N
episodes of one collection (80/20 split) with the demo's policy settings and is evaluated on the same
held-out seeds (10000...). The encoder is a random-init vilt-tiny (no weights can be downloaded here,
and a larger one is too slow to fine-tune on 2 cores). The conditional tasks (a cone, a closed door)
need the state token to show what the camera sees: the question is whether training the encoder
makes it look. The "in-domain" arms start from the same encoder pretrained first (`jaxnav encoder
pretrain`, self-supervised) on the same episodes' image-text pairs: does pretraining alone, without
the policy's labels, do what fine-tuning does?
"""

import argparse
import dataclasses
import json
import os
import platform
import time
from typing import Any

import jax
from common import (
    CONDITIONAL,
    RESULTS,
    drive,
    experiment_size,
    in_domain_encoder,
    line_plot,
    save_json,
    save_table,
    size_flags,
    template_success,
    train_fresh,
)

from jaxnav.data.episodes import collect

ARMS = {
    "frozen, fp32": {},
    "frozen, bf16": {"dtype": "bfloat16"},
    "fine-tuned, fp32": {"finetune": True},
    "fine-tuned, bf16": {"finetune": True, "dtype": "bfloat16"},
    "in-domain, frozen, fp32": {"in_domain": True},
    "in-domain, fine-tuned, fp32": {"in_domain": True, "finetune": True},
}


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/finetune_vs_frozen.yaml)."""

    encoder: str  # random:<preset>, a folder or a hub id
    episodes: int  # demonstrations collected, the first N of one collection
    eval_episodes: int  # closed-loop episodes on held-out seeds
    run: dict[str, Any]  # RunConfig settings of every arm's run
    pretrain: dict[str, Any] | None = None  # PretrainConfig settings of the in-domain arms (None: no such arms)


def main() -> None:
    parser = argparse.ArgumentParser()
    size_flags(parser, "finetune_vs_frozen")
    parser.add_argument("--scene", default="office-real")
    parser.add_argument("--encoder", help="overrides the size's encoder")
    parser.add_argument("--episodes", type=int, help="overrides the size's episodes")
    parser.add_argument("--eval-episodes", type=int, help="overrides the size's closed-loop episodes")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "finetune"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    size, sized = experiment_size("finetune_vs_frozen", Size, args, default="default")
    args.encoder = args.encoder or sized.encoder
    args.episodes = args.episodes or sized.episodes
    args.eval_episodes = args.eval_episodes or sized.eval_episodes
    data = os.path.join(args.out, "data", args.scene)
    collect(args.scene, args.episodes, data, seed=0, workers=args.workers, progress=False)
    in_domain = None
    if sized.pretrain is not None:
        folder = os.path.join(args.out, "encoder-in-domain")
        in_domain = in_domain_encoder(args.encoder, [data], folder, sized.pretrain, args.episodes)
    rows, histories = [], {}
    for arm, changes in ARMS.items():
        changes = dict(changes)
        pretrained = changes.pop("in_domain", False)
        if pretrained and in_domain is None:
            continue
        encoder = in_domain if pretrained else args.encoder
        rows.append(one_arm(args, sized, data, arm, encoder, changes))
        histories[arm] = rows[-1].pop("train_loss_curve")
        print(rows[-1], flush=True)
    setting = {
        "scene": args.scene,
        "encoder": args.encoder,
        "in-domain pretraining": sized.pretrain,
        "episodes": args.episodes,
        "epochs": sized.run["epochs"],
        "encoder_lr": sized.run["encoder_lr"],
        "eval_episodes": args.eval_episodes,
        "eval_seed": 10_000,
        "policy": "demo defaults: d 128, 3 layers, 4 heads, batch 8, lr 2e-3, standardized tokens",
        "reencode_options": 0,
        "device": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
    }
    name = "finetune_vs_frozen" + ("" if size == "default" else f"_{size}")
    save_json(name, {"setting": setting, "rows": rows, "train_loss": histories})
    line_plot(histories, "epoch", "training loss", os.path.join(RESULTS, f"{name}.png"), log_y=True)
    templates = sorted({t for r in rows for t in r["by_template"]})
    lines = [
        "| arm | val step acc | success | conditional (cone, door) | "
        + " | ".join(templates)
        + " | train time | step memory |",
        "|---|---|---|---|" + "---|" * len(templates) + "---|---|",
    ]
    for r in rows:
        per = " | ".join(f"{r['by_template'].get(t, {}).get('success_rate', float('nan')):.2f}" for t in templates)
        lines.append(
            f"| {r['arm']} | {r['val_step_accuracy']:.3f} | {r['success_rate']:.2f} | {_num(r['conditional_success'])} "
            f"| {per} | {r['train_seconds']:.0f} s | {r['memory_total_mib']:.0f} MiB |"
        )
    lines += ["", "Setting: " + "; ".join(f"{k} {v}" for k, v in setting.items()) + "."]
    save_table(name, lines)


def one_arm(args: argparse.Namespace, sized: Size, data: str, arm: str, encoder: str, changes: dict) -> dict:
    """One arm trained on the first episodes and driven on the held-out seeds: its row (and its loss curve)."""
    run = os.path.join(args.out, arm.replace(", ", "-").replace(" ", "_"))
    t0 = time.perf_counter()
    trained = train_fresh(run, data=(data,), encoder=encoder, max_episodes=args.episodes, **sized.run, **changes)
    train_s = time.perf_counter() - t0
    report = drive(run, args.scene, args.eval_episodes, args.workers)["policy"]
    by = report["by_template"]
    last = trained.fit.history[-1]
    return {
        "arm": arm,
        "train_episodes": trained.train_episodes,
        "train_loss": last["train"]["loss"],
        "val_loss": last.get("val", {}).get("loss"),
        "val_step_accuracy": last.get("val", {}).get("step_accuracy"),
        "success_rate": report["success_rate"],
        "conditional_success": template_success(by, list(CONDITIONAL)) if set(CONDITIONAL) & set(by) else None,
        "by_template": by,
        "train_seconds": train_s,
        "memory_total_mib": json.load(open(os.path.join(run, "memory.json")))["total"] / 2**20,
        "train_loss_curve": [r["train"]["loss"] for r in trained.fit.history],
    }


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


if __name__ == "__main__":
    main()
