"""The paper's Table 4: the attention-score head against the cosine head, on both scenes, several seeds.

    python experiments/table4_heads.py --quick   # vilt-tiny, 40/20 episodes, 3 seeds: ~10 min on 2 cores
    python experiments/table4_heads.py --tiny    # office-virtual, 4 episodes, 1 seed: the test suite's size
    python experiments/table4_heads.py --full --encoder dandelin/vilt-b32-mlm   # the paper's sizes (GPU, hub)

Writes experiments/results/table4_heads[_quick|_tiny].{md,json}. Heads: "attention" (ours: q K^T / sqrt(d_k)
with trainable projections), "cosine (raw)" (raw cosines as logits, as the paper's code), "cosine
(learned temperature)" (the fair baseline). Each (scene, head, seed) trains on the same frozen-encoder
tokens (the token cache) with the seed deciding the split, the init and the order, and is scored
teacher-forced on its validation episodes (the paper's accuracy) and in closed loop on held-out seeds.
Mean and standard deviation over the seeds. Every head also runs on the "in-domain" encoder: the same
one first pretrained (`jaxnav encoder pretrain`, self-supervised) on the scene's own image-text pairs.
"""

import argparse
import dataclasses
import os
import platform
from typing import Any

import jax
import numpy as np
from common import drive, experiment_size, in_domain_encoder, save_json, save_table, size_flags, train_fresh

from jaxnav.data.episodes import collect

HEADS = {
    "attention": {"head": "attention"},
    "cosine (raw)": {"head": "cosine", "cosine_learned_temperature": False},
    "cosine (learned temperature)": {"head": "cosine"},
}


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/table4_heads.yaml)."""

    encoder: str  # random:<preset>, a folder or a hub id
    episodes: dict[str, int]  # collected per scene
    seeds: int  # training seeds per (scene, head): each decides the split, the init and the order
    eval_episodes: int  # closed-loop episodes on held-out seeds
    run: dict[str, Any]  # RunConfig settings of every run
    pretrain: dict[str, Any] | None = None  # PretrainConfig settings of the in-domain arm (None: no such arm)


def main() -> None:
    parser = argparse.ArgumentParser()
    size_flags(parser, "table4_heads")
    parser.add_argument("--encoder", help="overrides the size's encoder (a folder or hub id for --full)")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "table4"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    size, sized = experiment_size("table4_heads", Size, args)
    encoder, episodes, eval_episodes = args.encoder or sized.encoder, sized.episodes, sized.eval_episodes
    seeds = sized.seeds
    rows = []
    for scene, n in episodes.items():
        data = os.path.join(args.out, "data", scene)
        collect(scene, n, data, seed=0, workers=args.workers, progress=False)
        arms = {"random": encoder}
        if sized.pretrain is not None:
            folder = os.path.join(args.out, f"encoder-{scene}-in-domain")
            arms["in-domain"] = in_domain_encoder(encoder, [data], folder, sized.pretrain)
        for arm, weights in arms.items():
            for head, fields in HEADS.items():
                for seed in range(seeds):
                    run = os.path.join(args.out, f"{scene}-{arm}-{fields['head']}-{len(fields)}-seed{seed}")
                    trained = train_fresh(run, data=(data,), encoder=weights, seed=seed, **sized.run, **fields)
                    val = trained.fit.history[-1].get("val", {})
                    report = drive(run, scene, eval_episodes, args.workers)["policy"]
                    rows.append(
                        {
                            "scene": scene,
                            "encoder": arm,
                            "head": head,
                            "seed": seed,
                            "val_step_accuracy": val.get("step_accuracy"),
                            "val_episode_accuracy": val.get("episode_accuracy"),
                            "success_rate": report["success_rate"],
                        }
                    )
                    print(rows[-1], flush=True)
    setting = {
        "size": size,
        "encoder": encoder,
        "in-domain pretraining": sized.pretrain,
        "episodes": episodes,
        "epochs": sized.run["epochs"],
        "seeds": seeds,
        "closed_loop_episodes": eval_episodes,
        "eval_seed": 10_000,
        "policy": f"d {sized.run['d_model']}, {sized.run['layers']} layers",
        "device": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "paper": "ViLT + attention vs + cosine; the paper reports validation accuracy only",
    }
    name = "table4_heads" + ("" if size == "full" else f"_{size}")
    save_json(name, {"setting": setting, "rows": rows})
    lines = [
        "| scene | encoder | head | val step accuracy | val episode accuracy | closed-loop success |",
        "|---|---|---|---|---|---|",
    ]
    for scene, arm, head in dict.fromkeys((r["scene"], r["encoder"], r["head"]) for r in rows):
        rs = [r for r in rows if (r["scene"], r["encoder"], r["head"]) == (scene, arm, head)]
        cells = [_mean_std([r[k] for r in rs]) for k in ("val_step_accuracy", "val_episode_accuracy", "success_rate")]
        lines.append(f"| {scene} | {arm} | {head} | " + " | ".join(cells) + " |")
    lines += ["", "Mean +- std over seeds. Setting: " + "; ".join(f"{k}: {v}" for k, v in setting.items()) + "."]
    save_table(name, lines)


def _mean_std(values) -> str:
    x = np.asarray([v for v in values if v is not None], float)
    return f"{x.mean():.3f} +- {x.std():.3f}" if len(x) else "-"


if __name__ == "__main__":
    main()
