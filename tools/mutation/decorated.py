"""Mutation testing of the decorated functions mutmut 3 leaves out, with cosmic-ray.

mutmut 3 mutates a function by swapping it for a trampoline at call time, so it skips every decorated
function: the numba kernels (A*, the LIDAR's sphere tracing), the Flax modules' `@nn.compact` bodies
(attention, the heads, the policy) and the jitted train and eval steps. cosmic-ray edits the source on
disk and runs a test command per mutant, which reaches them. It does so in a scratch copy of the
tracked files, one session per group below, on the mutants whose lines fall inside a decorated
function, a seeded random sample of `--per-group` each (all of them is thousands of processes).

    python tools/mutation/decorated.py --per-group 50 --seed 0 --out /tmp/decorated.json

Needs cosmic-ray in its own virtual environment (`--cosmic-ray`), the project's in `.venv`.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import random
import sqlite3
import subprocess
import tempfile

from sample import KILLED  # one rule for both tools: a mutant that hangs the tests is caught too

from jaxnav.atomic import write_json

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))

# (name, modules, the tests that cover them, seconds after which a mutant counts as hanging: about 10x
# the tests' own time, so a mutant that makes a loop endless is caught, not waited for)
GROUPS = [
    (
        "nav kernels",
        ["jaxnav/nav/search.py", "jaxnav/sim/lidar.py"],
        ["tests/nav/test_astar.py", "tests/nav/test_planner.py", "tests/sim/test_lidar.py"],
        60,
    ),
    (
        "policy modules",
        ["jaxnav/policy/gpt.py", "jaxnav/policy/heads.py", "jaxnav/policy/policy.py", "jaxnav/policy/decoder.py"],
        ["tests/policy"],
        300,
    ),
    ("train steps", ["jaxnav/train/steps.py"], ["tests/train/test_train.py"], 600),
]

# Replacing + by << or | on floats raises at once: such mutants say nothing about the tests. Removing
# a decorator here removes a compiler (numba, jax.jit), which leaves the results unchanged.
UNREALISTIC = ("LShift", "RShift", "BitOr", "BitAnd", "BitXor", "RemoveDecorator")
SKIPPED_DECORATORS = {"staticmethod", "classmethod"}  # mutmut 3 mutates these itself


def decorated_line_ranges(path: str) -> list[tuple[int, int, str]]:
    """(first line, last line, name) of each function with a decorator mutmut 3 skips."""
    tree = ast.parse(open(path).read())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.decorator_list:
            names = {ast.unparse(d) for d in node.decorator_list}
            if not names <= SKIPPED_DECORATORS:
                out.append((node.body[0].lineno, node.end_lineno, node.name))
    return out


def copy_tracked(dest: str) -> None:
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    subprocess.run(f"tar cf - -T - | tar xf - -C {dest}", shell=True, cwd=ROOT, input=files, text=True, check=True)


def run_group(
    name: str, modules: list[str], tests: list[str], timeout: float, args: argparse.Namespace, scratch: str
) -> dict:
    python = os.path.join(ROOT, ".venv", "bin", "python")
    config = os.path.join(scratch, f"{name.replace(' ', '_')}.toml")
    session = config.replace(".toml", ".sqlite")
    command = f"{python} -m pytest -x -q -p no:cacheprovider {' '.join(tests)}"
    with open(config, "w") as f:
        f.write(
            "[cosmic-ray]\n"
            f"module-path = {json.dumps(modules)}\n"
            f"timeout = {timeout}\n"
            "excluded-modules = []\n"
            f"test-command = {json.dumps(command)}\n\n"
            '[cosmic-ray.distributor]\nname = "local"\n'
        )
    cosmic_ray = os.path.join(args.cosmic_ray, "bin", "cosmic-ray")
    subprocess.run([cosmic_ray, "init", config, session], cwd=scratch, check=True)
    db = sqlite3.connect(session)
    wanted = args.functions
    ranges = {m: decorated_line_ranges(os.path.join(scratch, m)) for m in modules}
    ranges = {m: [r for r in found if not wanted or r[2] in wanted] for m, found in ranges.items()}
    # Job ids are random per session: sample in the order of the mutations themselves, so a seed repeats.
    rows = db.execute(
        "select job_id, module_path, operator_name, start_pos_row from mutation_specs "
        "order by module_path, start_pos_row, start_pos_col, operator_name, occurrence"
    ).fetchall()
    inside = [
        job
        for job, module, operator, row in rows
        if not any(u in operator for u in UNREALISTIC) and any(a <= row <= b for a, b, _ in ranges[module])
    ]
    keep = set(random.Random(args.seed).sample(inside, min(args.per_group, len(inside))))
    drop = [(job,) for job, *_ in rows if job not in keep]
    db.executemany("delete from mutation_specs where job_id = ?", drop)
    db.executemany("delete from work_items where job_id = ?", drop)
    db.commit()
    subprocess.run([cosmic_ray, "exec", config, session], cwd=scratch, check=True)
    results = db.execute(
        "select s.module_path, s.start_pos_row, s.operator_name, r.test_outcome, r.worker_outcome, r.diff "
        "from mutation_specs s join work_results r on s.job_id = r.job_id order by s.module_path, s.start_pos_row"
    ).fetchall()
    mutants = [
        {
            "module": m,
            "line": row,
            "operator": op,
            "outcome": (outcome if worker == "NORMAL" else worker).lower(),
            "diff": diff,
        }
        for m, row, op, outcome, worker, diff in results
    ]
    killed = sum(m["outcome"] in KILLED for m in mutants)
    return {
        "group": name,
        "tests": tests,
        "in_scope": len(inside),
        "sampled": len(mutants),
        "killed": killed,
        "functions": {m: [n for *_, n in r] for m, r in ranges.items()},
        "mutants": mutants,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-group", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cosmic-ray", default="/tmp/crvenv", help="the virtual environment holding cosmic-ray")
    parser.add_argument("--groups", nargs="*", default=[g[0] for g in GROUPS])
    parser.add_argument("--functions", nargs="*", default=None, help="only these decorated functions (changed code)")
    # No default: tools/mutation/results/decorated.json holds the reviewed run (re-tests, equivalents).
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="jaxnav-cosmic-ray-") as parent:
        scratch = os.path.join(parent, "repo")
        os.makedirs(scratch)
        copy_tracked(scratch)
        shared = os.path.realpath(os.path.join(ROOT, "..", "shared"))
        os.symlink(shared, os.path.join(parent, "shared"))  # where the tests look for the real maps
        groups = [run_group(*group, args, scratch) for group in GROUPS if group[0] in args.groups]
    print(f"{'group':16s} {'in scope':>8s} {'sampled':>7s} {'killed':>6s} {'score':>6s}")
    for g in groups:
        score = g["killed"] / max(g["sampled"], 1)
        print(f"{g['group']:16s} {g['in_scope']:8d} {g['sampled']:7d} {g['killed']:6d} {score:6.0%}")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_json(
        args.out, {"seed": args.seed, "per_group": args.per_group, "functions": args.functions, "groups": groups}
    )


if __name__ == "__main__":
    main()
