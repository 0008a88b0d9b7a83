"""What in-domain pretraining gives a frozen encoder: the token probe and closed-loop success, against
the random encoder it started from.

For each seed s: `random:vilt-small:s` is pretrained with the size's settings (quick: `mlm`, `itm` and
`pooled_text` at a peak lr of 3e-4 for 300 steps, the first recipe measured; the flags change them, and
`jaxnav encoder pretrain`'s defaults fill the rest) on the image-text pairs of a collection of the
size's scene (office-real; office-virtual for --demo-virtual); both encoders are probed on 16 of its
state images and each trains a policy with the CLI's defaults on the same episodes, driven on held-out
seeds. The table gives mean +- std over the seeds.

    python experiments/pretrain_in_domain.py            # --quick: 150 episodes, 3 seeds, 30 evaluation episodes
    python experiments/pretrain_in_domain.py --demo     # the demo's 600 episodes and 40 evaluation episodes
    python experiments/pretrain_in_domain.py --demo-virtual   # the demo's office-virtual settings
    python experiments/pretrain_in_domain.py --tiny     # the suite's size
    python experiments/pretrain_in_domain.py --objectives mlm,itm --no-closed-loop   # without pooled_text
    python experiments/pretrain_in_domain.py --steps 100     # fewer pretraining steps than the size's
    python experiments/pretrain_in_domain.py --lr 1e-4       # another peak learning rate
    python experiments/pretrain_in_domain.py --objectives mlm,itm,pooled_text,view_caption   # the view too
    python experiments/pretrain_in_domain.py --objectives mlm,itm,pooled_text,anchor --lr 1e-3 --steps 200
                                                   # jaxnav encoder pretrain's defaults

The pretrained encoders stay in --out, a folder per setting (the result's name without `_probe`), so a
closed-loop run reuses the encoders a probe-only run of the same setting pretrained. The random arm is
the same for every setting: it is measured once per size and seed (--out/random-<size>/) and reused.

Sizes: jaxnav/configs/experiments/pretrain_in_domain.yaml.
"""

import argparse
import dataclasses
import json
import os
import sys
import time
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import (  # noqa: E402
    CONDITIONAL,
    EVAL_SEED,
    drive,
    experiment_size,
    in_domain_encoder,
    save_json,
    save_table,
    size_flags,
    task_success,
    train_fresh,
)

from jaxnav.atomic import write_json  # noqa: E402
from jaxnav.data.episodes import collect  # noqa: E402
from jaxnav.data.probe import probe_inputs  # noqa: E402
from jaxnav.encoders import load_encoder  # noqa: E402
from jaxnav.encoders.pretrain import DEFAULT_OBJECTIVES, PretrainArgumentError, PretrainConfig  # noqa: E402
from jaxnav.encoders.probe import probe_encoder  # noqa: E402

ARMS = ("random", "pretrained")


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/pretrain_in_domain.yaml)."""

    preset: str  # the random encoder of each seed: random:<preset>:<seed>
    episodes: int  # episodes collected (the corpus and the policies' demonstrations)
    seeds: tuple[int, ...]  # encoder, pretraining and policy seeds
    probe_images: int  # state images the token probe compares prompts on
    eval_episodes: int  # closed-loop episodes on held-out seeds
    pretrain: dict[str, Any]  # PretrainConfig settings over the defaults (each size pins those it was measured with)
    run: dict[str, Any] = dataclasses.field(default_factory=dict)  # RunConfig settings of each policy
    scene: str = "office-real"  # the built-in scene collected and driven


def closed_loop(encoder: str, data: str, run: str, sized: Size) -> dict:
    trained = train_fresh(run, data=(data,), encoder=encoder, **sized.run)
    by = drive(run, sized.scene, sized.eval_episodes, workers=2)["policy"]["by_template"]
    val = trained.fit.history[-1].get("val", {}).get("step_accuracy", float("nan"))
    return {**task_success(by), "val_step_accuracy": val, "by_template": by}


def measure_arm(encoder: str, dataset, sized: Size, closed: bool, run: str) -> dict:
    """One encoder's token probe and, if `closed`, its policy's closed-loop success."""
    images, prompts = probe_inputs(dataset, sized.probe_images)
    probe = probe_encoder(load_encoder(encoder, require_processor=True), images, prompts)
    arm = {**probe.pair_ratio, "linear": probe.linear_accuracy}
    return {**arm, **closed_loop(encoder, dataset.root, run, sized)} if closed else arm


def random_arm(seed: int, dataset, sized: Size, closed: bool, folder: str) -> dict:
    """The random encoder's arm. It is the same for every pretraining setting (same encoder, data and
    policy settings), so it is kept once in `folder` (<out>/random-<size>/) and reused while what it was
    measured on is unchanged; a closed-loop measure also serves a probe-only run."""
    spec = f"random:{sized.preset}:{seed}"
    on = {"encoder": spec, "data": os.path.abspath(dataset.root), "episodes": len(dataset.episodes),
          "probe_images": sized.probe_images, "eval_episodes": sized.eval_episodes, "run": sized.run}  # fmt: skip
    path = os.path.join(folder, f"seed-{seed}.json")
    if os.path.exists(path):
        with open(path) as f:
            kept = json.load(f)
        if kept["on"] == on and (kept["closed_loop"] or not closed):
            return kept["arm"]
    arm = measure_arm(spec, dataset, sized, closed, os.path.join(folder, f"run-{seed}"))
    os.makedirs(folder, exist_ok=True)
    write_json(path, {"on": on, "closed_loop": closed, "arm": arm})
    return arm


def one_seed(
    seed: int, dataset, sized: Size, closed: bool, folders: tuple[str, str], objectives: tuple[str, ...]
) -> dict:
    """Pretrain seed `seed` into folders[0] and measure both arms (the random one kept in folders[1])."""
    folder, random_folder = folders
    out, pretrain = os.path.join(folder, f"pretrained-{seed}"), {**sized.pretrain, "objectives": objectives}
    t0 = time.perf_counter()
    pretrained = in_domain_encoder(f"random:{sized.preset}:{seed}", [dataset.root], out, pretrain, seed=seed)
    out = {"seed": seed, "pretrain_s": time.perf_counter() - t0}
    out["random"] = random_arm(seed, dataset, sized, closed, random_folder)
    out["pretrained"] = measure_arm(pretrained, dataset, sized, closed, os.path.join(folder, f"run-pretrained-{seed}"))
    for arm in ARMS:
        print(seed, arm, {k: v for k, v in out[arm].items() if k != "by_template"}, flush=True)
    return out


def result_name(
    size: str, objectives: tuple[str, ...], overrides: dict[str, Any], closed: bool, baseline: tuple[str, ...]
) -> str:
    """pretrain_in_domain_<size>, plus what a run changed from the size (`objectives` other than the size's
    `baseline`; `overrides`: PretrainConfig fields set by a flag): a rerun of other settings never
    overwrites another's results."""
    parts = [f"pretrain_in_domain_{size}"]
    parts += [] if objectives == baseline else ["-".join(objectives)]
    parts += [f"{k}{v:g}" for k, v in overrides.items()]
    parts += [] if closed else ["probe"]
    return "_".join(parts)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    size_flags(parser, "pretrain_in_domain")
    parser.add_argument("--data", help="the size's collection (default: checkpoints/token_probe/<real|virtual><N>)")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "pretrain"),
                        help="where each setting's pretrained encoders and policy runs are kept")  # fmt: skip
    parser.add_argument("--no-closed-loop", dest="closed_loop", action="store_false")
    parser.add_argument("--objectives", help="the pretraining objectives, comma-separated (default: the size's)")
    parser.add_argument("--steps", type=int, help="pretraining steps (default: the size's)")
    parser.add_argument("--lr", type=float, help="pretraining's peak learning rate (default: the size's)")
    parser.add_argument("--anchor-weight", type=float, help="the anchor objective's weight (default: PretrainConfig's)")
    args = parser.parse_args(argv)
    size, sized = experiment_size("pretrain_in_domain", Size, args)
    baseline = tuple(sized.pretrain.get("objectives", DEFAULT_OBJECTIVES))
    objectives = tuple(o for o in args.objectives.split(",") if o) if args.objectives else baseline
    flags = (("steps", args.steps), ("lr", args.lr), ("anchor_weight", args.anchor_weight))
    overrides = {k: v for k, v in flags if v is not None}
    sized = dataclasses.replace(sized, pretrain={**sized.pretrain, **overrides})
    try:  # PretrainConfig's own checks, before anything is collected or pretrained
        checked = PretrainConfig(**{**sized.pretrain, "objectives": objectives})
    except PretrainArgumentError as err:
        parser.error(str(err))
    lr = checked.lr
    seeds = list(sized.seeds)
    data = args.data or os.path.join("checkpoints", "token_probe", f"{sized.scene.split('-')[-1]}{sized.episodes}")
    dataset = collect(sized.scene, sized.episodes, data, seed=0, workers=2, progress=False)
    folders = (
        os.path.join(args.out, result_name(size, objectives, overrides, True, baseline)),
        os.path.join(args.out, f"random-{size}"),
    )
    runs = [one_seed(s, dataset, sized, args.closed_loop, folders, objectives) for s in seeds]
    keys = ["one_word", "order", "linear"]
    if args.closed_loop:  # "conditional" only for a scene that has such tasks
        conditional = any(t in r[arm]["by_template"] for r in runs for arm in ARMS for t in CONDITIONAL)
        keys += ["val_step_accuracy", "overall", "unconditional"] + (["conditional"] if conditional else [])
    summary = {arm: {k: (float(np.mean([r[arm][k] for r in runs])), float(np.std([r[arm][k] for r in runs])))
                     for k in keys} for arm in ARMS}  # fmt: skip
    gain = {k: float(np.mean([r["pretrained"][k] / r["random"][k] for r in runs])) for k in ("one_word", "order")}
    lines = [
        f"{sized.scene}, {sized.episodes} episodes; `random:{sized.preset}:<seed>` and the same pretrained "
        f"{checked.steps} steps (peak lr {lr:g}) on the "
        f"collection's pairs ({', '.join(objectives)}), seeds {seeds}; "
        "mean +- std. "
        "Probe: token distance of one-word / reordered prompt pairs over the spread across views, and a linear "
        "probe's held-out accuracy"
        + (f"; closed loop on {sized.eval_episodes} held-out seeds from {EVAL_SEED}." if args.closed_loop else "."),
        "",
        "| encoder | " + " | ".join(keys) + " |",
        "|---|" + "---|" * len(keys),
        *(f"| {arm} | " + " | ".join(f"{m:.3f} +- {s:.3f}" for m, s in summary[arm].values()) + " |" for arm in ARMS),
        "",
        f"Pretrained over random, mean ratio over seeds: one word {gain['one_word']:.1f}x, order {gain['order']:.1f}x. "
        f"Pretraining took {np.mean([r['pretrain_s'] for r in runs]):.0f} s a seed (min "
        f"{np.min([r['pretrain_s'] for r in runs]):.0f} s).",
    ]
    name = result_name(size, objectives, overrides, args.closed_loop, baseline)
    save_table(name, lines)
    result = {"size": size, "scene": sized.scene, "episodes": sized.episodes, "steps": checked.steps,
              "lr": lr, "seeds": seeds,
              "objectives": list(objectives),
              "anchor_weight": checked.anchor_weight if "anchor" in objectives else None,
              "runs": runs, "summary": summary, "gain": gain}  # fmt: skip
    save_json(name, result)
    return result


if __name__ == "__main__":
    main()
