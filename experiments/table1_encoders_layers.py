"""The paper's Table 1: ViLT and FLAVA x 6/7/8 GPT layers on office-real, plus closed-loop success.

    python experiments/table1_encoders_layers.py --quick   # tiny random encoders, 150 episodes: ~10 min
    python experiments/table1_encoders_layers.py --tiny    # ViLT, 1 and 2 layers, 4 episodes: the test suite's size
    python experiments/table1_encoders_layers.py --full --vilt dandelin/vilt-b32-mlm --flava facebook/flava-full

Writes experiments/results/table1_encoders_layers[_quick|_tiny].{md,json}. Each (encoder, depth) trains the
policy on the same frozen-encoder tokens of one collection (80/20 split by episode) and reports what the
paper reports, train and validation accuracy per step and per whole episode, and what it did not:
closed-loop success on held-out seeds. --quick uses random-init tiny encoders (no hub here), so it
measures the pipeline and the trend with depth, not what pretrained weights give.
"""

import argparse
import os
import platform

import jax
from common import drive, save_json, save_table, train_fresh

from jaxnav.data.episodes import collect

SIZES = {  # encoders, GPT layers, episodes, epochs, policy width, heads, closed-loop episodes
    "tiny": ({"ViLT": "random:vilt-tiny"}, (1, 2), 4, 6, 32, 2, 1),
    "quick": ({"ViLT": "random:vilt-tiny", "FLAVA": "random:flava-tiny"}, (6, 7, 8), 150, 120, 128, 4, 20),
    "full": ({"ViLT": "dandelin/vilt-b32-mlm", "FLAVA": "facebook/flava-full"}, (6, 7, 8), 77, 120, 768, 12, 40),
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tiny", action="store_true", help="a seconds-long size, for the test suite")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--vilt")
    parser.add_argument("--flava")
    parser.add_argument("--data", help="an office-real collection (default: collect the size's episodes)")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "table1"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    size = "full" if args.full else "tiny" if args.tiny else "quick"
    encoders, depths, episodes, epochs, width, heads, eval_episodes = SIZES[size]
    overrides = {"ViLT": args.vilt, "FLAVA": args.flava}
    encoders = {name: overrides[name] or weights for name, weights in encoders.items()}
    data = args.data or os.path.join(args.out, "data", "office-real")
    if not args.data:
        collect("office-real", episodes, data, seed=0, workers=args.workers, progress=False)
    rows = []
    for name, encoder in encoders.items():
        for layers in depths:
            run = os.path.join(args.out, f"{name}-{layers}")
            trained = train_fresh(
                run,
                data=(data,),
                encoder=encoder,
                epochs=epochs,
                max_episodes=episodes,
                layers=layers,
                d_model=width,
                heads=heads,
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
        "layers": list(depths),
        "episodes": episodes,
        "epochs": epochs,
        "policy": f"d {width}, {heads} heads, batch 8, lr 2e-3, standardized frozen tokens",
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
