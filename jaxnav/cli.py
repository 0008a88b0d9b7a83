"""The `jaxnav` command."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys


def _demo(args: argparse.Namespace) -> int:
    """The expert in closed loop on a built-in scene (pictures and success rate), then the policy's
    training run on the synthetic task."""
    import numpy as np
    from PIL import Image

    from jaxnav.sim import make_env
    from jaxnav.sim.plot import trajectory_image

    env = make_env(args.scene)
    out_dir = os.path.join(args.out, "demo")
    os.makedirs(out_dir, exist_ok=True)
    successes = 0
    for seed in range(args.episodes):
        obs, info = env.reset(seed=seed)
        trajectory = [info["pose"]]
        first = obs["image"]
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(info["expert_action"])
            if "nav" in info:
                trajectory.extend(info["nav"].trajectory)
            done = terminated or truncated
        successes += info["success"]
        print(f"episode {seed}: {env.task.prompt!r} -> {info['plan']} success={info['success']}")
        if seed == 0:
            Image.fromarray(first).save(os.path.join(out_dir, "state_image.png"))
            picture = trajectory_image(env.scene, env.unwrapped.world.grid, np.asarray(trajectory))
            Image.fromarray(picture).save(os.path.join(out_dir, "trajectory.png"))
    print(f"expert success on {args.scene}: {successes}/{args.episodes}; pictures in {out_dir}\n")

    from jaxnav.train.synthetic import run_synthetic

    run_dir = os.path.join(args.out, "demo-synthetic")
    if args.fresh:
        shutil.rmtree(run_dir, ignore_errors=True)
    result = run_synthetic(run_dir, head=args.head, epochs=args.epochs, seed=args.seed)
    print(json.dumps(result, indent=2))
    val, unseen = result["val"], result["unseen"]
    print(
        f"\n{args.head} head: validation step accuracy {val['step_accuracy']:.4f}, "
        f"unseen vocabularies ({unseen['episodes']} episodes, {result['unseen_options']} options) "
        f"{unseen['step_accuracy']:.4f}; run folder {run_dir}"
    )
    return 0


def _collect(args: argparse.Namespace) -> int:
    from jaxnav.data.episodes import collect

    dataset = collect(args.scene, args.episodes, args.out, seed=args.seed)
    ok = sum(e.success for e in dataset.episodes)
    print(f"{len(dataset.episodes)} episodes of {dataset.scene} in {args.out} ({ok} judged successful by the expert)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="jaxnav", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="the expert on a built-in scene, then the policy on the synthetic task")
    demo.add_argument("--scene", default="office-real")
    demo.add_argument("--episodes", type=int, default=3)
    demo.add_argument("--head", choices=["attention", "cosine"], default="attention")
    demo.add_argument("--epochs", type=int, default=6)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--out", default="checkpoints")
    demo.add_argument("--fresh", action="store_true", default=True, help="start over (default)")
    demo.add_argument("--resume", dest="fresh", action="store_false", help="resume the last run")
    demo.set_defaults(func=_demo)
    collect = sub.add_parser("collect", help="collect expert demonstrations in closed loop (resumable)")
    collect.add_argument("--scene", default="office-real")
    collect.add_argument("--episodes", type=int, required=True)
    collect.add_argument("--out", required=True)
    collect.add_argument("--seed", type=int, default=0)
    collect.set_defaults(func=_collect)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
