"""A seeded random sample of mutmut's mutants, and the score on it per module.

The modules of issue 15 make about 8,300 mutants; each runs the tests that reach its function, so all of
them take hours on 2 cores. A random sample of a few hundred measures the score to a few points.

    mutmut run --max-children 2 $(python tools/mutation/sample.py names --n 400 --seed 0)
    python tools/mutation/sample.py report --n 400 --seed 0

`names` needs the mutants generated (any `mutmut run`, even interrupted, writes them to mutants/).
"""

from __future__ import annotations

import argparse
import collections
import os
import random
import re
import subprocess

from jaxnav.atomic import write_json

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
MUTMUT = os.path.join(ROOT, ".venv", "bin", "mutmut")
KILLED = ("killed", "timeout")  # a mutant that hangs the tests is caught too


def all_results() -> dict[str, str]:
    """Every generated mutant's name -> its status in mutmut's last results."""
    out = subprocess.run([MUTMUT, "results", "--all", "true"], cwd=ROOT, capture_output=True, text=True).stdout
    rows = (line.strip().split(": ", 1) for line in out.splitlines() if ": " in line)
    return {name: status.strip() for name, status in rows}


def sample(names: list[str], n: int, seed: int) -> list[str]:
    return sorted(random.Random(seed).sample(sorted(names), min(n, len(names))))


def module_of(name: str) -> str:
    """'jaxnav.data.tokens.xǁTokenStatsǁof__mutmut_3' -> 'jaxnav/data/tokens.py'."""
    return re.sub(r"\.x[_ǁ].*$", "", name).replace(".", "/") + ".py"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["names", "report"])
    parser.add_argument("--n", type=int, default=400)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="report: also write the sample's statuses as JSON here")
    args = parser.parse_args()
    results = all_results()
    chosen = sample(list(results), args.n, args.seed)
    if args.what == "names":
        print("\n".join(chosen))
        return
    by_module: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for name in chosen:
        by_module[module_of(name)][results[name]] += 1
    statuses = sorted({s for c in by_module.values() for s in c})
    print(f"{'module':34s} " + " ".join(f"{s:>9s}" for s in statuses) + "   score")
    total: collections.Counter = collections.Counter()
    for module, counts in sorted(by_module.items()):
        total.update(counts)
        killed = sum(counts[s] for s in KILLED)
        row = " ".join(f"{counts[s]:9d}" for s in statuses)
        print(f"{module:34s} {row}   {killed / sum(counts.values()):5.0%}")
    killed = sum(total[s] for s in KILLED)
    print(f"{'all':34s} " + " ".join(f"{total[s]:9d}" for s in statuses) + f"   {killed / sum(total.values()):5.0%}")
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        status = {name: results[name] for name in chosen}
        write_json(args.out, {"n": args.n, "seed": args.seed, "generated": len(results), "status": status})


if __name__ == "__main__":
    main()
