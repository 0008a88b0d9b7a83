"""How much of the prompt a random encoder's token holds, for each way of building it (the token probe).

For every recipe variant (tokenizer; init of the embedding tables; init of the kernels) and a few
seeds, the probe of `jaxnav.encoders.probe` on 16 state images of an office-real collection: one-word
and word-order prompt pairs of the scene's tasks (their token distance over the spread across views),
the three reference pairs of notes/policy-training.md, and a linear probe's held-out accuracy over
every prompt. The recipe `random:<preset>` builds (`Recipe()`) is the one this table chose.

    python experiments/token_probe.py            # --quick: vilt-small and flava-small, 3 seeds, ~10 minutes
    python experiments/token_probe.py --tiny     # the suite's size (vilt-tiny, 1 seed)

Sizes: jaxnav/configs/experiments/token_probe.yaml.
"""

import argparse
import dataclasses
import os
import sys
import tempfile
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import (  # noqa: E402
    EVAL_SEED,
    drive,
    experiment_size,
    save_json,
    save_table,
    size_flags,
    task_success,
    train_fresh,
)

from jaxnav.data.episodes import collect  # noqa: E402
from jaxnav.data.probe import probe_inputs  # noqa: E402
from jaxnav.encoders import load_encoder  # noqa: E402
from jaxnav.encoders.probe import probe_encoder  # noqa: E402
from jaxnav.encoders.random_init import Recipe, write_random_encoder  # noqa: E402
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


@dataclasses.dataclass(frozen=True)
class Loop:
    """The closed-loop arm (`--closed-loop`)."""

    variants: tuple[str, ...]  # recipes trained and driven
    seeds: tuple[int, ...]  # encoder seeds, one policy each
    train_episodes: int  # office-real episodes the policies train on (0: the probe's collection)
    eval_episodes: int  # closed-loop episodes on held-out seeds
    run: dict[str, Any] = dataclasses.field(default_factory=dict)  # RunConfig settings of each policy


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/token_probe.yaml)."""

    presets: tuple[str, ...]  # random presets probed (the closed loop uses the first)
    seeds: tuple[int, ...]  # encoder seeds per recipe
    episodes: int  # office-real episodes collected for the probe's images
    probe_images: int  # state images the probe compares prompts on
    variants: tuple[str, ...] | None  # recipes probed (None: every one of VARIANTS)
    loop: Loop


def probe_variant(preset: str, recipe: Recipe, seed: int, images, prompts, folder: str) -> dict:
    path = write_random_encoder(preset, os.path.join(folder, "enc"), seed, builtin_scene_texts(), recipe)
    enc = load_encoder(path, require_processor=True)
    scene = probe_encoder(enc, images, prompts)
    reference = probe_encoder(
        enc, images, sorted({p for pair in REFERENCE_PAIRS for p in pair}), {"ref": REFERENCE_PAIRS}
    )
    return {**scene.pair_ratio, "reference": reference.pair_ratio["ref"], "linear": scene.linear_accuracy}


def closed_loop(preset: str, name: str, loop: Loop, data: str, folder: str) -> dict:
    """Policies trained on the collection, one per encoder seed, each driven on held-out seeds: success
    overall, on the unconditional and on the conditional tasks."""
    runs = []
    for seed in loop.seeds:
        enc = write_random_encoder(
            preset, os.path.join(folder, f"enc-{seed}"), seed, builtin_scene_texts(), VARIANTS[name]
        )
        run = os.path.join(folder, f"run-{seed}")
        train_fresh(run, data=(data,), encoder=enc, **loop.run)
        by = drive(run, "office-real", loop.eval_episodes, workers=2)["policy"]["by_template"]
        runs.append({"seed": seed, **task_success(by), "by_template": by})
    keys = ("overall", "unconditional", "conditional")
    mean_std = {k: (float(np.mean([r[k] for r in runs])), float(np.std([r[k] for r in runs]))) for k in keys}
    return {"preset": preset, "variant": name, "runs": runs, "mean_std": mean_std}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    size_flags(parser, "token_probe")
    parser.add_argument("--data", default="checkpoints/token_probe/office-real", help="the office-real collection")
    parser.add_argument("--closed-loop", action="store_true", help="also train and drive policies (the size's loop)")
    parser.add_argument("--train-data", default="checkpoints/token_probe/real150", help="their training episodes")
    args = parser.parse_args(argv)
    size, sized = experiment_size("token_probe", Size, args)
    presets, seeds, loop = list(sized.presets), list(sized.seeds), sized.loop
    unknown = sorted((set(sized.variants or ()) | set(loop.variants)) - set(VARIANTS))
    if unknown:
        raise SystemExit(f"token_probe.yaml ({size}): unknown variants {unknown}; the script's are {list(VARIANTS)}")
    variants = list(sized.variants or VARIANTS)
    dataset = collect("office-real", sized.episodes, args.data, seed=0, workers=2, progress=False)
    images, prompts = probe_inputs(dataset, sized.probe_images)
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
        train_data = dataset
        if loop.train_episodes:
            train_data = collect("office-real", loop.train_episodes, args.train_data, seed=0, workers=2, progress=False)
        with tempfile.TemporaryDirectory() as tmp:
            for name in loop.variants:
                loops.append(closed_loop(presets[0], name, loop, train_data.root, tmp))
                print(loops[-1]["mean_std"], flush=True)
        lines += [
            "",
            f"Closed loop: {presets[0]}, a policy trained with the CLI's defaults on {len(train_data.episodes)} "
            f"office-real episodes per encoder seed {list(loop.seeds)}, each driven on {loop.eval_episodes} held-out "
            f"seeds from {EVAL_SEED}; "
            "success mean +- std over the encoder seeds.",
            "",
            "| recipe | overall | unconditional | conditional |",
            "|---|---|---|---|",
            *(
                f"| {r['variant']} | " + " | ".join(f"{m:.2f} +- {s:.2f}" for m, s in r["mean_std"].values()) + " |"
                for r in loops
            ),
        ]
    name = f"token_probe_{size}"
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
