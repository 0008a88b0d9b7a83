"""The dynamic action space, measured: change the vocabulary after training and drive, with no retraining.

    python experiments/dynamic_vocabulary.py --quick   # office-real, vilt-small tokens, 300 episodes: ~20 min
    python experiments/dynamic_vocabulary.py --tiny    # seconds-long, for the test suite

Writes experiments/results/dynamic_vocabulary[_quick].{md,json}. Three heads are trained on the same
office-real demonstrations (five waypoints): the attention-score head (ours), the cosine head with a
learned temperature, and a fixed-size classifier (an MLP over the five option positions, the usual
alternative, blind to the option tokens). Each then drives, in closed loop on held-out seeds, in
variants of the scene it never trained on:

- new waypoint: a sixth place (facing the desk), known only by its image and sentence, and tasks
  that name it ("Go to the desk.", sequences with it);
- removed waypoint: the left hall is gone (tasks that do not name it);
- shuffled: the five options in another order;
- paraphrased: every sentence rewritten;
- distractors +1/+2/+3: options no task names: a real place under another sentence, the desk, the shelf.

A size may also train on renamed copies of the scene (`renamed`): the same places under invented names
and sentences, a new set per copy, with their goto and sequence tasks (vocabulary randomization). Five
fixed sentences let a head learn five answers; names that change between episodes make it read the
name in the prompt and find it among the option sentences, which is what a new waypoint asks. No
invented name is the desk's or the shelf's. Reworded copies (`reworded`) keep the names, so every task,
under a sentence drawn from the same forms: several sentences per place, against paraphrases.

Order invariance is also checked exactly on the training tokens: permuting the options permutes the
logits (max abs difference reported). Every head also runs on the "in-domain" encoder: the same one
first pretrained (`jaxnav encoder pretrain`, self-supervised) on the collection's own image-text pairs
and the scene's five waypoints, so the desk and the shelf stay unseen by pretraining too.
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
from jaxnav.sim.scene import Waypoint, load_scene

HEADS = {
    "attention": {"head": "attention"},
    "cosine (learned temperature)": {"head": "cosine"},
    "fixed classes (MLP)": {"head": "fixed", "fixed_classes": 5},
}
DESK = Waypoint("desk", "position facing the desk in the middle of the lab", (3.0, 4.55, np.pi / 2), "the desk")
SHELF = Waypoint("shelf", "position facing the long shelf by the wall", (3.0, 1.15, -np.pi / 2), "the shelf")
# The invented places of the renamed copies (never a word of the desk's, the shelf's or the scene's own).
INVENTED = (
    "printer", "sofa", "plant", "locker", "whiteboard", "bin", "lamp", "cabinet", "sink", "heater",
    "poster", "bench", "piano", "mailbox", "coat stand", "vending machine", "fire extinguisher",
)  # fmt: skip
PLACES = ("position facing the {}", "spot next to the {}", "place in front of the {}", "position by the {}")
PARAPHRASES = {
    "fridge": "spot in front of the white fridge and the rack",
    "outside": "place just outside the lab door, looking down the hallway",
    "hall_left": "a spot in the hallway to the left",
    "hall_right": "a spot in the hallway to the right",
    "start": "the middle of the lab, where the robot starts",
}


def variants(scene) -> dict[str, tuple[list[Waypoint], list[dict]]]:
    """name -> (waypoints, task templates) of each scene variant."""
    wps, tasks = list(scene.waypoints), list(scene.tasks)
    others = [w.name for w in wps if w.name != "start"]
    new_tasks = [{"template": "goto new", "prompt": "Go to the desk.", "targets": ["desk"]}]
    for o in others:
        label = next(w.label for w in wps if w.name == o)
        new_tasks += [
            {"template": "sequence new", "prompt": f"Go to the desk, then go to {label}.", "targets": ["desk", o]},
            {"template": "sequence new", "prompt": f"Go to {label}, then go to the desk.", "targets": [o, "desk"]},
        ]

    def excluding(*names: str) -> list[dict]:
        """The scene's templates minus any naming `names`, with `names` kept out of their expansions."""
        kept = [t for t in tasks if not any(n in str(t.get("targets", [])) + str(t.get("condition")) for n in names)]
        return [
            t if "targets" in t or "condition" in t else {**t, "exclude": [*t.get("exclude", []), *names]} for t in kept
        ]

    order = np.random.default_rng(0).permutation(len(wps))
    twin = dataclasses.replace(wps[0], name="fridge_twin", description="position by the window looking outside")
    return {
        "base": (wps, tasks),
        "new waypoint": ([*wps, DESK], new_tasks),
        "removed waypoint": ([w for w in wps if w.name != "hall_left"], excluding("hall_left")),
        "shuffled": ([wps[i] for i in order], tasks),
        "paraphrased": ([dataclasses.replace(w, description=PARAPHRASES[w.name]) for w in wps], tasks),
        "distractors +1": ([*wps, twin], excluding("fridge_twin")),
        "distractors +2": ([*wps, twin, DESK], excluding("fridge_twin", "desk")),
        "distractors +3": ([*wps, twin, DESK, SHELF], excluding("fridge_twin", "desk", "shelf")),
    }


def renamed_copies(scene, copies: int, seed: int = 0) -> list[tuple[list[Waypoint], list[dict]]]:
    """(waypoints, task templates) of `copies` renamed copies: every waypoint but the start under a new
    INVENTED name and sentence (distinct within a copy), and the scene's goto and sequence templates (the
    conditional ones name the real places in their fixed prompts)."""
    rng = np.random.default_rng(seed)
    tasks = [t for t in scene.tasks if "{" in t["prompt"]]
    renamed = sum(w.name != "start" for w in scene.waypoints)
    out = []
    for _ in range(copies):
        names = iter(rng.choice(len(INVENTED), renamed, replace=False))
        wps = []
        for w in scene.waypoints:
            if w.name != "start":
                name = INVENTED[next(names)]
                place = PLACES[int(rng.integers(len(PLACES)))]
                w = dataclasses.replace(w, description=place.format(name), label=f"the {name}")
            wps.append(w)
        out.append((wps, tasks))
    return out


def reworded_copies(scene, copies: int, seed: int = 0) -> list[tuple[list[Waypoint], list[dict]]]:
    """(waypoints, task templates) of `copies` reworded copies: every waypoint keeps its name (so every
    task and prompt is the scene's own) under a sentence drawn from PLACES naming it."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(copies):
        wps = [
            dataclasses.replace(
                w, description=PLACES[int(rng.integers(len(PLACES)))].format(w.label.removeprefix("the "))
            )
            for w in scene.waypoints
        ]
        out.append((wps, list(scene.tasks)))
    return out


# Size field -> (its copies, the first seed of their collections: apart from each other, from the base
# collection's 0..N-1 and from the evaluation's 10000 on).
COPIES = {"renamed": (renamed_copies, 1000), "reworded": (reworded_copies, 5000)}


def collect_copies(scene, kind: str, copies: dict[str, int], out: str, workers: int) -> list[str]:
    """Collections of COPIES[kind]'s copies(scene, copies["copies"]), copies["episodes"] each, under out."""
    make, first_seed = COPIES[kind]
    folders = []
    for i, (wps, tasks) in enumerate(make(scene, copies["copies"])):
        variant = write_variant(scene, f"{kind} {i}", wps, tasks, os.path.join(out, "scenes", f"{kind}_{i}"))
        data = os.path.join(out, "data", f"{kind}_{i}")
        seed = first_seed + i * copies["episodes"]
        collect(variant, copies["episodes"], data, seed=seed, workers=workers, progress=False)
        folders.append(data)
    return folders


def write_variant(scene, name: str, waypoints, tasks, folder: str) -> str:
    os.makedirs(folder, exist_ok=True)
    variant = dataclasses.replace(scene, name=f"{scene.name} ({name})", waypoints=waypoints, tasks=tasks)
    variant.to_yaml(os.path.join(folder, "scene.yaml"))
    return folder


def order_invariance(run: str, data: str, encoder: str) -> float:
    """Max |logits(permuted options) - permuted logits(options)| over the run's training tokens."""
    from jaxnav.data.batching import pad_batch
    from jaxnav.data.episodes import read_dataset
    from jaxnav.data.tokens import TokenStats, encode_dataset
    from jaxnav.encoders import load_encoder
    from jaxnav.train.checkpoint import load_policy, load_run_meta

    policy, variables, _ = load_policy(run, "last")
    stats = TokenStats.from_dict(load_run_meta(run)["token_stats"])
    tokens = encode_dataset(read_dataset(data), load_encoder(encoder), progress=False)
    episodes = tokens.token_episodes(range(min(32, len(tokens.episodes))), stats)
    batch = pad_batch(episodes, (8,), (8,))
    k = episodes[0].num_options
    perm = np.r_[np.random.default_rng(1).permutation(k), np.arange(k, 8)]
    logits = np.asarray(
        policy.apply(
            variables, batch["states"], batch["actions"], batch["options"], batch["option_mask"], batch["step_mask"]
        )
    )
    permuted = np.asarray(
        policy.apply(
            variables,
            batch["states"],
            batch["actions"],
            batch["options"][:, perm],
            batch["option_mask"],
            batch["step_mask"],
        )
    )
    return float(np.abs(permuted[..., :k] - logits[..., perm[:k]]).max())


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/dynamic_vocabulary.yaml)."""

    encoder: str  # random:<preset>, a folder or a hub id
    episodes: int  # office-real demonstrations collected
    eval_episodes: int  # closed-loop episodes on held-out seeds, per variant
    run: dict[str, Any]  # RunConfig settings of every head's run
    pretrain: dict[str, Any] | None = None  # PretrainConfig settings of the in-domain arm (None: no such arm)
    variants: tuple[str, ...] | None = None  # the variants driven (None: every one)
    renamed: dict[str, int] | None = None  # {copies, episodes}: renamed copies trained on too (None: none)
    reworded: dict[str, int] | None = None  # {copies, episodes}: reworded copies trained on too (None: none)


def main() -> None:
    parser = argparse.ArgumentParser()
    size_flags(parser, "dynamic_vocabulary")
    parser.add_argument("--encoder", help="overrides the size's encoder")
    parser.add_argument("--episodes", type=int, help="overrides the size's office-real episodes")
    parser.add_argument("--eval-episodes", type=int, help="overrides the size's closed-loop episodes")
    parser.add_argument("--data", help="an office-real collection (default: collect --episodes)")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "dynamic"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    size, sized = experiment_size("dynamic_vocabulary", Size, args)
    args.encoder = args.encoder or sized.encoder
    args.episodes = args.episodes or sized.episodes
    args.eval_episodes = args.eval_episodes or sized.eval_episodes
    data = args.data or os.path.join(args.out, "data", "office-real")
    if not args.data:
        collect("office-real", args.episodes, data, seed=0, workers=args.workers, progress=False)
    scene = load_scene("office-real")
    every = variants(scene)
    unknown = sorted(set(sized.variants or ()) - set(every))
    if unknown:
        parser.error(f"dynamic_vocabulary.yaml, {size}: unknown variants {unknown}; choose from {list(every)}")
    chosen = {k: v for k, v in every.items() if sized.variants is None or k in sized.variants}
    folders = {
        name: write_variant(scene, name, wps, tasks, os.path.join(args.out, "scenes", name.replace(" ", "_")))
        for name, (wps, tasks) in chosen.items()
    }
    arms = {"random": args.encoder}
    if sized.pretrain is not None:
        folder = os.path.join(args.out, "encoder-in-domain")
        arms["in-domain"] = in_domain_encoder(args.encoder, [data], folder, sized.pretrain, args.episodes)
    train_data = [data]  # the office-real demonstrations, then the size's copies of the scene
    for kind in COPIES:
        if getattr(sized, kind):
            train_data += collect_copies(scene, kind, getattr(sized, kind), args.out, args.workers)
    rows, expert = [], {}  # the expert's success on a variant's seeds, driven once (no head changes it)
    for arm, weights in arms.items():
        for head, fields in HEADS.items():
            run = os.path.join(args.out, "runs", f"{arm}-{fields['head']}")
            train_fresh(run, data=tuple(train_data), encoder=weights, max_episodes=args.episodes, **sized.run, **fields)
            invariance = order_invariance(run, data, weights)
            for name, folder in folders.items():
                agents = ("policy",) if name in expert else ("policy", "expert")
                report = drive(run, folder, args.eval_episodes, args.workers, agents=agents)
                if "expert" in report:
                    expert[name] = report["expert"]["success_rate"]
                rows.append(
                    {
                        "encoder": arm,
                        "head": head,
                        "variant": name,
                        "options": len(chosen[name][0]),
                        "success_rate": report["policy"]["success_rate"],
                        "by_template": report["policy"]["by_template"],
                        "order_invariance_max_abs": invariance,
                        "expert_success_rate": expert[name],  # the variant is drivable
                    }
                )
                print(rows[-1], flush=True)
    setting = {
        "scene": "office-real",
        "encoder": args.encoder,
        "in-domain pretraining": sized.pretrain,
        "episodes": args.episodes,
        "renamed copies": sized.renamed,
        "reworded copies": sized.reworded,
        "epochs": sized.run["epochs"],
        "policy": f"d {sized.run['d_model']}, {sized.run['layers']} layers, standardized tokens",
        "eval_episodes": args.eval_episodes,
        "eval_seed": 10_000,
        "device": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "paper": "claims the dynamic action space; measures none of these shifts",
    }
    name = f"dynamic_vocabulary_{size}"
    save_json(name, {"setting": setting, "rows": rows})
    save_table(name, table(rows, setting))


def table(rows: list[dict], setting: dict) -> list[str]:
    """Success per head and variant, the order-invariance check, and the expert on the same seeds."""
    names = list(dict.fromkeys(r["variant"] for r in rows))
    lines = [
        "| encoder | head | order invariance (max abs) | " + " | ".join(names) + " |",
        "|---|---|---|" + "---|" * len(names),
    ]
    for arm, head in dict.fromkeys((r["encoder"], r["head"]) for r in rows):
        by = {r["variant"]: r for r in rows if (r["encoder"], r["head"]) == (arm, head)}
        cells = " | ".join(f"{by[n]['success_rate']:.2f} (K={by[n]['options']})" for n in names)
        lines.append(f"| {arm} | {head} | {by[names[0]]['order_invariance_max_abs']:.1e} | {cells} |")
    expert = {r["variant"]: r["expert_success_rate"] for r in rows}
    lines.append("| expert (same seeds) | - | - | " + " | ".join(f"{expert[n]:.2f}" for n in names) + " |")
    setting_text = "; ".join(f"{k}: {v}" for k, v in setting.items())
    return [*lines, "", f"Closed-loop success; K = options. Setting: {setting_text}."]


if __name__ == "__main__":
    main()
