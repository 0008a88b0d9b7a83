"""The `jaxnav` command."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys


def _demo(args: argparse.Namespace) -> int:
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="jaxnav", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="train the policy on the synthetic task and test unseen vocabularies")
    demo.add_argument("--head", choices=["attention", "cosine"], default="attention")
    demo.add_argument("--epochs", type=int, default=6)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--out", default="checkpoints")
    demo.add_argument("--fresh", action="store_true", default=True, help="start over (default)")
    demo.add_argument("--resume", dest="fresh", action="store_false", help="resume the last run")
    demo.set_defaults(func=_demo)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
