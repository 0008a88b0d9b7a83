"""What the experiment scripts share: their sizes (jaxnav/configs/experiments/<script>.yaml), timing, and
writing results under experiments/results/."""

import argparse
import dataclasses
import os
import shutil
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import yaml

from jaxnav.atomic import write_json, write_text
from jaxnav.settings import CONFIGS, build, flatten

EVAL_SEED = 10_000  # the first held-out seed of every closed-loop evaluation (collections use 0..N-1)

# $JAXNAV_RESULTS redirects the results (the tests run the scripts' tiny sizes into a temporary folder).
RESULTS = os.environ.get("JAXNAV_RESULTS") or os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def median_ms(fn, repeats: int) -> float:
    """Median wall time of fn() in milliseconds (warm it up before calling)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def warm_median_ms(fn, repeats: int) -> float:
    """median_ms after one untimed call (compiling)."""
    fn()
    return median_ms(fn, repeats)


def save_table(name: str, lines: list[str]) -> None:
    """Print a markdown table and write it to experiments/results/<name>.md (via a temporary file)."""
    table = "\n".join(lines)
    print(table)
    os.makedirs(RESULTS, exist_ok=True)
    write_text(os.path.join(RESULTS, f"{name}.md"), table + "\n")


def save_json(name: str, obj) -> None:
    """Write experiments/results/<name>.json (via a temporary file)."""
    os.makedirs(RESULTS, exist_ok=True)
    write_json(os.path.join(RESULTS, f"{name}.json"), obj)


def line_plot(curves: dict[str, list[float]], xlabel: str, ylabel: str, path: str, log_y: bool = False) -> None:
    """One line per curve against 1..n, written to path via a temporary file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for label, ys in curves.items():
        ax.plot(range(1, len(ys) + 1), ys, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if log_y:
        ax.set_yscale("log")
    ax.legend(fontsize=7)
    save_figure(fig, path)


def save_figure(fig, path: str) -> None:
    """Save a matplotlib figure to path (PNG) via a temporary file, and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path + ".tmp.png", dpi=120)
    plt.close(fig)
    os.replace(path + ".tmp.png", path)


def train_fresh(run: str, **fields):
    """train_on_demonstrations(RunConfig.of(out=run, **fields)) in a new run folder (an old one removed)."""
    from jaxnav.train.config import RunConfig
    from jaxnav.train.demonstrations import train_on_demonstrations

    shutil.rmtree(run, ignore_errors=True)
    return train_on_demonstrations(RunConfig.of(out=run, progress=False, **fields))


def in_domain_encoder(
    encoder: str, data: Sequence[str], out: str, pretrain: dict[str, Any], episodes: int | None = None, seed: int = 0
) -> str:
    """`encoder` pretrained in-domain (`jaxnav encoder pretrain`, `pretrain` over its defaults) on the pairs of
    the first `episodes` episodes (None: all) of each collection in `data`, with all their waypoints, written
    to `out`; a finished run there of the same settings and corpus is reused. Returns the folder."""
    from jaxnav.data.episodes import read_dataset
    from jaxnav.data.pretrain_corpus import pretrain_pairs
    from jaxnav.encoders.pretrain import PretrainConfig
    from jaxnav.encoders.pretrain_run import pretrain_or_reuse

    datasets = [read_dataset(d) for d in data]
    if episodes is not None:
        datasets = [dataclasses.replace(ds, episodes=ds.episodes[:episodes]) for ds in datasets]
    fields = {"eval_every": pretrain.get("steps", PretrainConfig.steps), **pretrain}  # held-out metrics at the end
    cfg = PretrainConfig(encoder=encoder, out=out, seed=seed, progress=False, **fields)
    return pretrain_or_reuse(pretrain_pairs(datasets), cfg)


def drive(run: str, scene: str, episodes: int, workers: int, agents: tuple[str, ...] = ("policy",)) -> dict:
    """The closed-loop report of a run on `episodes` held-out seeds from EVAL_SEED."""
    from jaxnav.eval.closed_loop import EvalConfig, evaluate_closed_loop

    config = EvalConfig(
        run=run, scene=scene, episodes=episodes, seed=EVAL_SEED, workers=workers, agents=agents, progress=False
    )
    return evaluate_closed_loop(config)


def template_success(by_template: dict, templates: list[str] | None = None) -> float:
    """Success over the episodes of `templates` (None: all) in a report's by_template."""
    names = list(by_template) if templates is None else [t for t in templates if t in by_template]
    n = sum(by_template[t]["episodes"] for t in names)
    return sum(by_template[t]["success_rate"] * by_template[t]["episodes"] for t in names) / max(n, 1)


CONDITIONAL = ("cone", "door")  # the templates whose route depends on what the camera sees


def task_success(by_template: dict) -> dict[str, float]:
    """Success overall, on the unconditional (goto, sequence) and on the conditional (CONDITIONAL) tasks."""
    return {
        "overall": template_success(by_template),
        "unconditional": template_success(by_template, ["goto", "sequence"]),
        "conditional": template_success(by_template, list(CONDITIONAL)),
    }


def size_flags(parser: argparse.ArgumentParser, script: str) -> None:
    """--tiny / --quick / --full ..., one flag per size the script's config file holds (its comment the help)."""
    sizes = _size_file(script)
    group = parser.add_mutually_exclusive_group()
    for name, section in sizes.items():
        if name == "default":  # the size without a flag
            continue
        group.add_argument(f"--{name}", dest="size", action="store_const", const=name, help=section.get("about"))


def experiment_size(script: str, cls: type, args: argparse.Namespace, default: str = "quick"):
    """(size name, `cls` built from that size's section of jaxnav/configs/experiments/<script>.yaml)."""
    name = args.size or default
    section = {k: v for k, v in _size_file(script)[name].items() if k != "about"}
    return name, build(cls, flatten(section))


def _size_file(script: str) -> dict:
    with open(os.path.join(CONFIGS, "experiments", f"{script}.yaml")) as f:
        return yaml.safe_load(f)
