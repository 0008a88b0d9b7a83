"""The paper's Table 1: ViLT and FLAVA x 6/7/8 GPT layers on office-real, plus closed-loop success.

    python experiments/table1_encoders_layers.py --quick   # tiny random encoders, 150 episodes: ~10 min
    python experiments/table1_encoders_layers.py --tiny    # ViLT, 1 and 2 layers, 4 episodes: the test suite's size
    python experiments/table1_encoders_layers.py --full --vilt dandelin/vilt-b32-mlm --flava facebook/flava-full

Writes experiments/results/table1_encoders_layers[_quick|_tiny].{md,json}. Each (encoder, depth) trains the
policy on the same frozen-encoder tokens of one collection (80/20 split by episode) and reports what the
paper reports, train and validation accuracy per step and per whole episode, and what it did not:
closed-loop success on held-out seeds. --quick uses random-init tiny encoders (no hub here), so it
measures the pipeline and the trend with depth, not what pretrained weights give; each encoder also
runs as "<name>, in-domain": first pretrained (`jaxnav encoder pretrain`, self-supervised) on the
collection's own image-text pairs.
"""

import argparse
import dataclasses
import os
import platform
from typing import Any

import jax
from common import drive, experiment_size, in_domain_encoder, save_json, save_table, size_flags, train_fresh

from jaxnav.data.episodes import collect


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/table1_encoders_layers.yaml)."""

    encoders: dict[str, str]  # the table's name: random:<preset>, a folder or a hub id
    depths: tuple[int, ...]  # GPT layers, one run each
    episodes: int  # office-real episodes collected (80/20 split)
    eval_episodes: int  # closed-loop episodes on held-out seeds
    run: dict[str, Any]  # RunConfig settings of every run
    pretrain: dict[str, Any] | None = None  # PretrainConfig settings of the in-domain arms (None: no such arms)


def main() -> None:
    parser = argparse.ArgumentParser()
    size_flags(parser, "table1_encoders_layers")
    parser.add_argument("--vilt")
    parser.add_argument("--flava")
    parser.add_argument("--data", help="an office-real collection (default: collect the size's episodes)")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "table1"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    size, sized = experiment_size("table1_encoders_layers", Size, args)
    encoders, depths, episodes, eval_episodes = sized.encoders, sized.depths, sized.episodes, sized.eval_episodes
    overrides = {"ViLT": args.vilt, "FLAVA": args.flava}
    encoders = {name: overrides[name] or weights for name, weights in encoders.items()}
    data = args.data or os.path.join(args.out, "data", "office-real")
    if not args.data:
        collect("office-real", episodes, data, seed=0, workers=args.workers, progress=False)
    if sized.pretrain is not None:
        encoders |= {
            f"{name}, in-domain": in_domain_encoder(
                weights, [data], os.path.join(args.out, f"encoder-{name}-in-domain"), sized.pretrain, episodes
            )
            for name, weights in encoders.items()
        }
    rows = []
    for name, encoder in encoders.items():
        for layers in depths:
            run = os.path.join(args.out, f"{name.replace(', ', '-')}-{layers}")
            trained = train_fresh(
                run,
                data=(data,),
                encoder=encoder,
                max_episodes=episodes,
                layers=layers,
                **sized.run,
            )
            last = trained.fit.history[-1]
            report = drive(run, "office-real", eval_episodes, args.workers)["policy"]
            rows.append(
                {
                    "encoder": name,
                    "weights": encoder,
                    "layers": layers,
                    **{f"train_{k}": last["train"][k] for k in ("step_accuracy", "episode_accuracy")},
                    **{f"val_{k}": last["val"][k] for k in ("step_accuracy", "episode_accuracy")},
                    "success_rate": report["success_rate"],
                    "by_template": report["by_template"],
                }
            )
            print(rows[-1], flush=True)
    setting = {
        "size": size,
        "encoders": encoders,
        "in-domain pretraining": sized.pretrain,
        "layers": list(depths),
        "episodes": episodes,
        "epochs": sized.run["epochs"],
        "policy": f"d {sized.run['d_model']}, {sized.run['heads']} heads, batch 8, lr 2e-3, standardized frozen tokens",
        "closed_loop_episodes": eval_episodes,
        "eval_seed": 10_000,
        "device": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "differs from the paper": "frozen encoder tokens, batch 8, our 80/20 split",
    }
    if size != "full":
        setting["differs from the paper"] = f"random-init encoders ({size}), " + setting["differs from the paper"]
    name = "table1_encoders_layers" + ("" if size == "full" else f"_{size}")
    save_json(name, {"setting": setting, "rows": rows})
    lines = [
        "| encoder | GPT layers | train step acc | train episode acc | val step acc | val episode acc "
        "| closed-loop success |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['encoder']} | {r['layers']} | {r['train_step_accuracy']:.3f} | {r['train_episode_accuracy']:.3f} "
            f"| {r['val_step_accuracy']:.3f} | {r['val_episode_accuracy']:.3f} | {r['success_rate']:.2f} |"
        )
    lines += ["", "Setting: " + "; ".join(f"{k}: {v}" for k, v in setting.items()) + "."]
    save_table(name, lines)


if __name__ == "__main__":
    main()
