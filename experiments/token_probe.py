"""How much of the prompt a random encoder's token holds, for each way of building it (the token probe).

For every recipe variant (tokenizer; init of the embedding tables; init of the kernels) and a few
seeds, the probe of `jaxnav.encoders.probe` on 16 state images of an office-real collection: one-word
and word-order prompt pairs of the scene's tasks (their token distance over the spread across views),
the three reference pairs of notes/policy-training.md, and a linear probe's held-out accuracy over
every prompt. The recipe `random:<preset>` builds (`Recipe()`) is the one this table chose.

    python experiments/token_probe.py            # vilt-small and flava-small, 3 seeds, ~10 minutes
    python experiments/token_probe.py --tiny     # the suite's size (vilt-tiny, 1 seed)
"""

import argparse
import dataclasses
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import EVAL_SEED, save_json, save_table, train_fresh  # noqa: E402

from jaxnav.data.episodes import collect  # noqa: E402
from jaxnav.data.probe import probe_inputs  # noqa: E402
from jaxnav.encoders import load_encoder  # noqa: E402
from jaxnav.encoders.probe import probe_encoder  # noqa: E402
from jaxnav.encoders.random_init import Recipe, write_random_encoder  # noqa: E402
from jaxnav.eval.closed_loop import EvalConfig, evaluate_closed_loop  # noqa: E402
from jaxnav.sim.tasks import builtin_scene_texts  # noqa: E402

REFERENCE_PAIRS = [
    ("Go to the left hall.", "Go to the right hall."),
    ("Go to the fridge, then go to the left hall.", "Go to the left hall, then go to the fridge."),
    ("Go to the fridge, then go to the right hall.", "Go to the right hall, then go to the fridge."),
]
OLD = Recipe(tokenizer="words", embedding_std="unit", patch_std="table", max_positions=40)
VARIANTS = {
    "words, unit tables, patch as a table (the old default)": OLD,
    "words, unit tables, fan_in patch": dataclasses.replace(OLD, patch_std="fan_in"),
    "chars, unit tables, patch as a table": Recipe(embedding_std="unit", patch_std="table"),
    "chars, fan_out tables, patch as a table": Recipe(embedding_std="fan_out", patch_std="table"),
    "chars, fan_out tables, fan_in patch": Recipe(embedding_std="fan_out"),
    "chars, unit tables, fan_in patch": Recipe(embedding_std="unit", image_gain=1.0),
    "chars, unit tables, fan_in patch x0.5": Recipe(embedding_std="unit", image_gain=0.5),
    "chars, unit tables, fan_in patch x0.2": Recipe(embedding_std="unit", image_gain=0.2),
    "chars, unit tables, HF's 0.02 kernels": Recipe(embedding_std="unit", kernel_std="hf"),
}
# The variants also trained and driven in closed loop (`--closed-loop`), beside the old default.
CLOSED_LOOP = (
    "words, unit tables, patch as a table (the old default)",
    "chars, unit tables, fan_in patch",
    "chars, unit tables, fan_in patch x0.5",
)


def probe_variant(preset: str, recipe: Recipe, seed: int, images, prompts, folder: str) -> dict:
    path = write_random_encoder(preset, os.path.join(folder, "enc"), seed, builtin_scene_texts(), recipe)
    enc = load_encoder(path, require_processor=True)
    scene = probe_encoder(enc, images, prompts)
    reference = probe_encoder(
        enc, images, sorted({p for pair in REFERENCE_PAIRS for p in pair}), {"ref": REFERENCE_PAIRS}
    )
    return {**scene.pair_ratio, "reference": reference.pair_ratio["ref"], "linear": scene.linear_accuracy}


def rate(by: dict, templates: list[str]) -> float:
    """Success over the episodes of `templates` in a report's by_template."""
    n = sum(by[t]["episodes"] for t in templates if t in by)
    return sum(by[t]["success_rate"] * by[t]["episodes"] for t in templates if t in by) / max(n, 1)


def closed_loop(preset: str, name: str, seeds: list[int], data: str, folder: str, episodes: int, tiny: bool) -> dict:
    """Policies trained with the CLI's defaults on the collection, one per encoder seed, each driven on
    `episodes` held-out seeds: success overall, on the unconditional and on the conditional tasks."""
    runs = []
    for seed in seeds:
        enc = write_random_encoder(
            preset, os.path.join(folder, f"enc-{seed}"), seed, builtin_scene_texts(), VARIANTS[name]
        )
        run = os.path.join(folder, f"run-{seed}")
        small = {"d_model": 32, "layers": 1, "heads": 2, "epochs": 6} if tiny else {}
        train_fresh(run, data=(data,), encoder=enc, **small)
        ev = EvalConfig(
            run=run,
            scene="office-real",
            episodes=episodes,
            seed=EVAL_SEED,
            workers=2,
            agents=("policy",),
            progress=False,
        )
        by = evaluate_closed_loop(ev)["policy"]["by_template"]

        runs.append(
            {
                "seed": seed,
                "overall": rate(by, list(by)),
                "unconditional": rate(by, ["goto", "sequence"]),
                "conditional": rate(by, ["cone", "door"]),
                "by_template": by,
            }
        )
    return {
        "preset": preset,
        "variant": name,
        "runs": runs,
        "mean_std": {
            k: (float(np.mean([r[k] for r in runs])), float(np.std([r[k] for r in runs])))
            for k in ("overall", "unconditional", "conditional")
        },
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="vilt-tiny, one seed, 8 episodes: the suite's size")
    parser.add_argument("--data", default="checkpoints/token_probe/office-real", help="the office-real collection")
    parser.add_argument("--closed-loop", action="store_true", help="also train and drive policies on CLOSED_LOOP")
    parser.add_argument("--train-data", default="checkpoints/token_probe/real150", help="their 150 episodes")
    args = parser.parse_args(argv)
    presets, seeds, episodes = (["vilt-tiny"], [0], 4) if args.tiny else (["vilt-small", "flava-small"], [0, 1, 2], 40)
    variants, loop_variants = (CLOSED_LOOP[::2], CLOSED_LOOP[2:]) if args.tiny else (list(VARIANTS), CLOSED_LOOP)
    dataset = collect("office-real", episodes, args.data, seed=0, workers=2, progress=False)
    images, prompts = probe_inputs(dataset, 8 if args.tiny else 16)
    rows, results = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in presets:
            for name in variants:
                recipe = VARIANTS[name]
                runs = [probe_variant(preset, recipe, s, images, prompts, tmp) for s in seeds]
                summary = {
                    k: (float(np.mean([r[k] for r in runs])), float(np.std([r[k] for r in runs]))) for k in runs[0]
                }
                results.append(
                    {
                        "preset": preset,
                        "variant": name,
                        "recipe": dataclasses.asdict(recipe),
                        "seeds": seeds,
                        "runs": runs,
                        "mean_std": summary,
                    }
                )
                cells = " | ".join(f"{m:.3f} +- {s:.3f}" for m, s in summary.values())
                rows.append(f"| {preset} | {name} | {cells} |")
                print(rows[-1], flush=True)
    lines = [
        f"Token probe on {len(images)} office-real state images, {len(prompts)} prompts of the scene's tasks; "
        f"mean +- std over seeds {seeds}. Pair columns: mean token distance of the pair over the spread across "
        "views; linear: held-out accuracy of a ridge probe over every prompt "
        f"(chance {1 / len(prompts):.3f}). Default now: `{Recipe()}`.",
        "",
        "| preset | recipe | one word | order | reference pairs | linear |",
        "|---|---|---|---|---|---|",
        *rows,
    ]
    loops = []
    if args.closed_loop:
        n_train, n_eval, loop_seeds = (4, 1, [0]) if args.tiny else (150, 30, [0, 1])
        train_data = (
            dataset
            if args.tiny
            else collect("office-real", n_train, args.train_data, seed=0, workers=2, progress=False)
        )
        with tempfile.TemporaryDirectory() as tmp:
            for name in loop_variants:
                loops.append(closed_loop(presets[0], name, loop_seeds, train_data.root, tmp, n_eval, args.tiny))
                print(loops[-1]["mean_std"], flush=True)
        lines += [
            "",
            f"Closed loop: {presets[0]}, a policy trained with the CLI's defaults on {n_train} office-real "
            f"episodes per encoder seed {loop_seeds}, each driven on {n_eval} held-out seeds from {EVAL_SEED}; "
            "success mean +- std over the encoder seeds.",
            "",
            "| recipe | overall | unconditional | conditional |",
            "|---|---|---|---|",
            *(
                f"| {r['variant']} | " + " | ".join(f"{m:.2f} +- {s:.2f}" for m, s in r["mean_std"].values()) + " |"
                for r in loops
            ),
        ]
    name = "token_probe_tiny" if args.tiny else "token_probe"
    save_table(name, lines)
    out = {
        "images": len(images),
        "prompts": prompts,
        "default": dataclasses.asdict(Recipe()),
        "results": results,
        "closed_loop": loops,
    }
    save_json(name, out)
    return out


if __name__ == "__main__":
    main()
