"""Writes the docs' generated pages (run by `make docs` before mkdocs builds): the results pages from
experiments/results/, and the changelog from CHANGELOG.md.

Each experiment script writes its numbers as JSON and its table as Markdown beside them; this copies
those tables and their pictures into docs/results/ (ignored by git: the results folder is the one
source) and writes an index naming every result, so no number is ever copied into the docs by hand.

A result that is JSON only gets its table rendered here (`TABLES`: docs/results/<name>_table.md, which
the pages include), and the README's tables (the demo's, and #25's targets) are rewritten between their
markers from their JSON (README_BLOCKS); `--check` fails instead of writing when the README is out of date.

    python tools/docs_pages.py            # then: mkdocs build --strict
"""

from __future__ import annotations

import glob
import json
import math
import os
import shutil
import sys
import types

from jaxnav.encoders.pretrain import DEFAULT_OBJECTIVES, PretrainConfig
from jaxnav.eval.closed_loop import wilson_interval  # the interval `jaxnav eval` reports

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "experiments"))
import pretrain_in_domain  # noqa: E402  (how it names its results, and its sizes' settings)

# What experiments/pretrain_in_domain.py --quick pretrains with, unless a run's flags say otherwise.
QUICK_PRETRAIN = pretrain_in_domain.experiment_size(
    "pretrain_in_domain", pretrain_in_domain.Size, types.SimpleNamespace(size="quick")
)[1].pretrain
RESULTS = os.path.join(ROOT, "experiments", "results")
OUT = os.path.join(ROOT, "docs", "results")


def title(path: str) -> str:
    """The first Markdown heading of a table file, else its name."""
    with open(path) as f:
        for line in f:
            if line.startswith("#"):
                return line.lstrip("#").strip()
    return os.path.splitext(os.path.basename(path))[0]


def demo_table(summary: dict) -> str:
    """The demo's closed-loop table: per scene, the policy (and the random policy on office-real)."""
    scenes = [k for k in summary if isinstance(summary[k], dict) and "policy" in summary[k]]
    templates = sorted({t for k in scenes for t in summary[k]["policy"]["by_template"]},
                       key=lambda t: (t not in ("goto", "sequence"), t))  # fmt: skip
    lines = ["| scene | agent | success (95% interval) | " + " | ".join(templates) + " |",
             "|---|---|---|" + "---|" * len(templates)]  # fmt: skip
    for scene in scenes:
        for agent in ("policy", "random"):
            if agent == "random" and scene != scenes[-1]:
                continue
            report = summary[scene][agent]
            n, won = report["episodes"], round(report["success_rate"] * report["episodes"])
            low, high = wilson_interval(won, n)
            by = report["by_template"]
            cells = [f"{round(by[t]['success_rate'] * by[t]['episodes'])} of {by[t]['episodes']}" if t in by else ""
                     for t in templates]  # fmt: skip
            lines.append(f"| {scene} | {agent} | {won} of {n} ({low:.2f}-{high:.2f}) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def synthetic_table(rows: list) -> str:
    """The synthetic task's heads: teacher-forced accuracy, and on episodes with more options than any seen."""
    low, high = rows[0]["unseen_options"]
    lines = [f"| head | val step acc | val episode acc | unseen step acc ({low}-{high} options) | unseen episode acc |",
             "|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        v, u = r["val"], r["unseen"]
        lines.append(f"| {r['label']} | {v['step_accuracy']:.4f} | {v['episode_accuracy']:.4f} "
                     f"| {u['step_accuracy']:.4f} | {u['episode_accuracy']:.4f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def expert_table(scenes: dict) -> str:
    """The expert and the random policy in each built-in scene, and the conditional branches drawn."""
    lines = ["| scene | expert success | expert collisions | random policy success | conditional branches seen |",
             "|---|---|---|---|---|"]  # fmt: skip
    for scene, r in scenes.items():
        branches = ", ".join(f"{b} x{n}" for b, n in sorted(r["conditional_branches"].items()))
        lines.append(f"| {scene} | {r['expert_success']:.0%} | {r['expert_collisions']} | {r['random_success']:.0%} "
                     f"| {branches or '(no conditional tasks)'} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def seed_gain(result: dict, key: str) -> tuple[float, float]:
    """Pretrained over random on a probe key: the script's mean ratio over seeds, and the lowest seed's."""
    return result["gain"][key], min(r["pretrained"][key] / r["random"][key] for r in result["runs"])


def pretrain_seconds(result: dict) -> str:
    """The pretraining's seconds a seed: "mean (min m)"."""
    seconds = [r["pretrain_s"] for r in result["runs"]]
    return f"{sum(seconds) / len(seconds):.0f} (min {min(seconds):.0f})"


# #25's closed-loop goals for the pretrained encoder: at 150 episodes (data efficiency), and at the demo's
# settings (600 episodes).
QUICK_GOALS = {"overall": ">= 0.75 pretrained", "unconditional": "", "conditional": ""}
DEMO_GOALS = {"overall": ">= 0.90 pretrained", "unconditional": ">= 0.90 pretrained",
              "conditional": ">= 0.95 pretrained"}  # fmt: skip
VIRTUAL_GOALS = {"overall": ">= 0.95 pretrained"}


def targets_table(result: dict, goals: dict[str, str] = QUICK_GOALS) -> str:
    """#25's targets that experiments/pretrain_in_domain.py measures, each beside its measurement (mean +- std
    over the seeds): the token probe, pretraining's gain on it, closed loop at its episodes against
    `goals` (closed-loop key -> goal), and time."""
    arms = result["summary"]
    n, seeds = result["episodes"], len(result["seeds"])

    def cell(arm: str, key: str) -> str:
        mean, std = arms[arm][key]
        return f"{mean:.2f} +- {std:.2f}"

    scene = result.get("scene", "office-real")
    lines = [f"| target ({seeds} seeds; {scene}, {n} episodes) | random encoder | in-domain pretrained | goal |",
             "|---|---|---|---|"]  # fmt: skip
    # A scene whose prompts differ by no single word (office-virtual) has no one-word pairs to probe.
    probed = [(k, what) for k, what in (("one_word", "one-word"), ("order", "reordered"))
              if math.isfinite(arms["random"][k][0])]  # fmt: skip
    for key, what in probed:
        lines.append(f"| token probe, {what} pairs | {cell('random', key)} | {cell('pretrained', key)} "
                     "| random >= 0.4 |")  # fmt: skip
    for key, what in probed:
        mean, low = seed_gain(result, key)
        lines.append(f"| pretrained / random, {what} pairs | | {mean:.1f}x (lowest seed {low:.1f}x) | >= 5x |")
    if "overall" in arms["random"]:
        for key, goal in goals.items():
            lines.append(f"| closed loop, {key} | {cell('random', key)} | {cell('pretrained', key)} | {goal} |")
    lines.append(f"| pretraining {result['steps']} steps, seconds a seed (2 CPU cores) | | "
                 f"{pretrain_seconds(result)} | <= 180 |")  # fmt: skip
    return "\n".join(lines) + "\n"


def settings_table(results: list[dict]) -> str:
    """Every pretraining setting experiments/pretrain_in_domain.py --quick has measured, a row each (sorted by
    objectives, steps and lr): the pretrained token's probe, its gain over the random encoder of the same seed
    (the mean ratio over seeds, and the lowest seed's), the linear probe, closed-loop success where the run
    drove (blank for a probe-only run) beside the random encoder's in the same run (the same seeds and
    policy settings, measured in that run's environment) and the pretraining's seconds."""

    baseline = {k: QUICK_PRETRAIN[k] for k in ("objectives", "lr")}  # what a run that names neither used
    results = [{**baseline, **r} for r in results]

    def key(r: dict) -> tuple:
        return (-len(r["objectives"]), r["objectives"], r["steps"], r["lr"], r.get("anchor_weight") or 0)

    closed = ("overall", "unconditional", "conditional")
    lines = ["| objectives | steps | peak lr | seeds | one-word pairs (x random, lowest seed) "
             "| reordered pairs (x random, lowest seed) | linear probe | closed loop, overall "
             "| closed loop, unconditional | closed loop, conditional | random encoder's closed loop, overall "
             "| seconds a seed |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in sorted(results, key=key):
        pretrained = r["summary"]["pretrained"]
        named = [f"anchor (weight {r['anchor_weight']:g})" if o == "anchor" else o for o in r["objectives"]]
        cells = []
        for probe in ("one_word", "order"):
            (mean, std), (gain, low) = pretrained[probe], seed_gain(r, probe)
            cells.append(f"{mean:.2f} +- {std:.2f} ({gain:.1f}x, {low:.1f}x)")
        cells += ["{:.2f} +- {:.2f}".format(*pretrained[k]) if k in pretrained else "" for k in ("linear", *closed)]
        random = r["summary"].get("random", {})
        cells.append("{:.2f} +- {:.2f}".format(*random["overall"]) if "overall" in random else "")
        lines.append(f"| {', '.join(named)} | {r['steps']} | {r['lr']:g} "
                     f"| {len(r['seeds'])} | {' | '.join(cells)} | {pretrain_seconds(r)} |")  # fmt: skip
    return "\n".join(lines) + "\n"


# Results kept as JSON only, and the table each page includes (docs/results/<name>_table.md).
TABLES = {"demo_summary": demo_table, "synthetic_task": synthetic_table, "expert_success": expert_table}
README = os.path.join(ROOT, "README.md")
# The --quick run of `jaxnav encoder pretrain`'s default settings (its flags --objectives, --steps, --lr).
DEFAULT_RECIPE = pretrain_in_domain.result_name(
    "quick",
    DEFAULT_OBJECTIVES,
    {"steps": PretrainConfig.steps, "lr": PretrainConfig.lr},
    True,
    tuple(QUICK_PRETRAIN["objectives"]),
)
# README.md's generated blocks: result -> (its start and end markers, the table written between them).
# A result with a "*" is every JSON the pattern matches, given to its table as a list.
README_BLOCKS = {
    "demo_summary": (
        (
            "<!-- the demo's table: written by tools/docs_pages.py from experiments/results/demo_summary.json -->\n",
            "<!-- end of the demo's table -->\n",
        ),
        demo_table,
    ),
    DEFAULT_RECIPE: (
        (
            "<!-- the targets' table: written by tools/docs_pages.py from "
            f"experiments/results/{DEFAULT_RECIPE}.json -->\n",
            "<!-- end of the targets' table -->\n",
        ),
        targets_table,
    ),
    "pretrain_in_domain_demo": (
        (
            "<!-- the demo settings' targets table: written by tools/docs_pages.py from "
            "experiments/results/pretrain_in_domain_demo.json -->\n",
            "<!-- end of the demo settings' targets table -->\n",
        ),
        lambda result: targets_table(result, DEMO_GOALS),
    ),
    "pretrain_in_domain_demo-virtual": (
        (
            "<!-- the demo's office-virtual targets table: written by tools/docs_pages.py from "
            "experiments/results/pretrain_in_domain_demo-virtual.json -->\n",
            "<!-- end of the demo's office-virtual targets table -->\n",
        ),
        lambda result: targets_table(result, VIRTUAL_GOALS),
    ),
    "pretrain_in_domain_quick*": (
        (
            "<!-- the pretraining settings' table: written by tools/docs_pages.py from "
            "experiments/results/pretrain_in_domain_quick*.json -->\n",
            "<!-- end of the pretraining settings' table -->\n",
        ),
        settings_table,
    ),
}


def read_results(results: str, stem: str) -> dict | list[dict]:
    """<stem>.json's data; for a stem with "*", the data of every JSON it matches, in name order."""
    paths = sorted(glob.glob(os.path.join(results, f"{stem}.json"))) if "*" in stem else [f"{results}/{stem}.json"]
    data = []
    for path in paths:
        with open(path) as f:
            data.append(json.load(f))
    return data if "*" in stem else data[0]


def readme_with_tables(text: str, results: str = RESULTS) -> str:
    """README.md's text with the block between each pair of README_BLOCKS' markers rendered afresh."""
    for stem, ((start, end), render) in README_BLOCKS.items():
        if start not in text or end not in text:
            raise ValueError(f"README.md lacks the markers of {stem}'s table: {start.strip()} ... {end.strip()}")
        table = render(read_results(results, stem))
        head, rest = text.split(start, 1)
        text = head + start + table + end + rest.split(end, 1)[1]
    return text


def json_page(path: str) -> str:
    """A page for a result that has no table of its own: its JSON, pretty-printed."""
    with open(path) as f:
        data = json.load(f)
    name = os.path.splitext(os.path.basename(path))[0]
    body = json.dumps(data, indent=1)
    if len(body) > 20_000:
        body = body[:20_000] + "\n... (cut; the whole file is experiments/results/" + os.path.basename(path) + ")"
    return f"# {name}\n\nThe numbers `experiments/results/{name}.json` holds.\n\n```json\n{body}\n```\n"


def main(results: str = RESULTS, out: str = OUT, changelog: str = os.path.join(ROOT, "docs", "changelog.md")) -> int:
    """Write the results pages of `results` into `out` (made afresh) and CHANGELOG.md to `changelog`."""
    if os.path.isdir(out):
        shutil.rmtree(out)
    os.makedirs(out)
    names = sorted(os.listdir(results))
    rows = []
    for name in names:
        stem, ext = os.path.splitext(name)
        source = os.path.join(results, name)
        if ext == ".png":
            shutil.copyfile(source, os.path.join(out, name))
        elif ext == ".md":
            text = open(source).read()
            pictures = [p for p in names if p.startswith(stem) and p.endswith(".png")]
            text += "".join(f"\n![{p}]({p})\n" for p in pictures)
            with open(os.path.join(out, name), "w") as f:
                f.write(text if text.startswith("#") else f"# {stem}\n\n{text}")
            rows.append((stem, title(source), name))
        elif ext == ".json" and f"{stem}.md" not in names:
            with open(os.path.join(out, f"{stem}.md"), "w") as f:
                f.write(json_page(source))
            rows.append((stem, f"{stem} (JSON)", f"{stem}.md"))
        elif ext == ".txt":
            with open(os.path.join(out, f"{stem}_printout.md"), "w") as f:
                f.write(f"# {stem}\n\n```\n{open(source).read()}\n```\n")
            rows.append((stem, f"{stem} (printout)", f"{stem}_printout.md"))
    for stem, render in TABLES.items():
        with open(os.path.join(results, f"{stem}.json")) as f:
            table = render(json.load(f))
        with open(os.path.join(out, f"{stem}_table.md"), "w") as f:
            f.write(table)
    shutil.copyfile(os.path.join(ROOT, "CHANGELOG.md"), changelog)
    index = ["# Results", "", "Every page here is generated from `experiments/results/` by `tools/docs_pages.py`.", ""]
    index += [f"- [{heading}]({page}) (`{stem}`)" for stem, heading, page in rows]
    with open(os.path.join(out, "index.md"), "w") as f:
        f.write("\n".join(index) + "\n")
    print(f"{len(rows)} results pages in {out}")
    return 0


def update_readme(check: bool = False) -> int:
    """Rewrite README.md's generated tables (atomically); with `check`, return 1 when one is out of date."""
    with open(README) as f:
        text = f.read()
    new = readme_with_tables(text)
    if new == text:
        return 0
    if check:
        print("README.md's generated tables differ from experiments/results/: run tools/docs_pages.py")
        return 1
    with open(README + ".tmp", "w") as f:
        f.write(new)
    os.replace(README + ".tmp", README)
    print("README.md: its generated tables rewritten")
    return 0


if __name__ == "__main__":
    check = "--check" in sys.argv[1:]
    sys.exit(main() or update_readme(check))
