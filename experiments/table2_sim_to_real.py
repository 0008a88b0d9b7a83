"""The paper's Table 2: pretrain on office-virtual, then train on office-real, against office-real alone.

    python experiments/table2_sim_to_real.py --quick   # vilt-small tokens, 150 real + 100 virtual episodes: ~8 min
    python experiments/table2_sim_to_real.py --tiny    # vilt-tiny, 4 + 4 episodes, a small policy (the test suite)
    python experiments/table2_sim_to_real.py --full --encoder dandelin/vilt-b32-mlm

Writes experiments/results/table2_sim_to_real[_quick|_tiny].{md,json,png}. Both arms get the same budget on
office-real (the same epochs over the same 80/20 split); the pretrained arm first trains that many epochs
on office-virtual and starts its office-real training from those parameters (`init_from`: the policy
has no weight per option, so two virtual options carry over to five real ones). Reported: teacher-forced
accuracy on office-real's validation episodes, closed-loop success on held-out office-real seeds, and
the validation learning curves (the picture).
"""

import argparse
import dataclasses
import os
import platform
from typing import Any

import jax
from common import RESULTS, drive, experiment_size, line_plot, save_json, save_table, size_flags, train_fresh

from jaxnav.data.episodes import collect
from jaxnav.eval.closed_loop import wilson_interval


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/table2_sim_to_real.yaml)."""

    encoder: str  # random:<preset>, a folder or a hub id
    episodes: dict[str, int]  # collected per scene: office-real and office-virtual
    eval_episodes: int  # closed-loop episodes on held-out office-real seeds
    run: dict[str, Any]  # RunConfig settings of every run


def main() -> None:
    parser = argparse.ArgumentParser()
    size_flags(parser, "table2_sim_to_real")
    parser.add_argument("--encoder")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "table2"))
    parser.add_argument("--data", help="a folder with office-real/ and office-virtual/ collections (e.g. the demo's)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    size, sized = experiment_size("table2_sim_to_real", Size, args)
    encoder, episodes, eval_episodes = args.encoder or sized.encoder, sized.episodes, sized.eval_episodes
    data = {}
    for scene, n in episodes.items():
        data[scene] = os.path.join(args.data or os.path.join(args.out, "data"), scene)
        collect(scene, n, data[scene], seed=0, workers=args.workers, progress=False)  # resumes: no-op when there

    def train(name: str, scene: str, init_from: str | None = None):
        run = os.path.join(args.out, name)
        return run, train_fresh(
            run,
            data=(data[scene],),
            encoder=encoder,
            max_episodes=episodes[scene],
            init_from=init_from,
            **sized.run,
        )

    virtual_run, _ = train("virtual", "office-virtual")
    arms = {
        "office-real alone": train("real", "office-real"),
        "virtual, then real": train("virtual-real", "office-real", virtual_run),
    }
    rows, curves = [], {}
    for arm, (run, trained) in arms.items():
        last = trained.fit.history[-1]
        report = drive(run, "office-real", eval_episodes, args.workers)["policy"]
        curves[arm] = [r["val"]["step_accuracy"] for r in trained.fit.history]
        rows.append(
            {
                "arm": arm,
                "val_step_accuracy": last["val"]["step_accuracy"],
                "val_episode_accuracy": last["val"]["episode_accuracy"],
                "success_rate": report["success_rate"],
                "by_template": report["by_template"],
            }
        )
        print(rows[-1], flush=True)
    setting = {
        "size": size,
        "encoder": encoder,
        "real_episodes": episodes["office-real"],
        "virtual_episodes": episodes["office-virtual"],
        "epochs": f"{sized.run['epochs']} a scene",
        "policy": f"d {sized.run['d_model']}, {sized.run['layers']} layers, {sized.run['heads']} heads, batch 8, "
        "lr 2e-3, standardized frozen tokens",
        "closed_loop_episodes": eval_episodes,
        "eval_seed": 10_000,
        "device": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "differs from the paper": "frozen tokens, batch 8",
    }
    if size != "full":
        setting["differs from the paper"] = f"random-init encoder ({size}), " + setting["differs from the paper"]
    name = "table2_sim_to_real" + ("" if size == "full" else f"_{size}")
    save_json(name, {"setting": setting, "rows": rows, "val_step_accuracy": curves})
    line_plot(curves, "epoch on office-real", "validation step accuracy", os.path.join(RESULTS, f"{name}.png"))
    lines = table_lines(setting, rows)
    save_table(name, lines)


def table_lines(setting: dict[str, Any], rows: list[dict[str, Any]]) -> list[str]:
    """The Markdown table of the results: success with its 95% Wilson interval over the episodes."""
    n = setting["closed_loop_episodes"]
    lines = ["| arm | val step acc | val episode acc | closed-loop success (95% interval) |", "|---|---|---|---|"]
    for r in rows:
        low, high = wilson_interval(round(r["success_rate"] * n), n)
        lines.append(f"| {r['arm']} | {r['val_step_accuracy']:.3f} | {r['val_episode_accuracy']:.3f} | "
                     f"{r['success_rate']:.2f} ({low:.2f}-{high:.2f}) |")  # fmt: skip
    return lines + ["", "Setting: " + "; ".join(f"{k}: {v}" for k, v in setting.items()) + "."]


if __name__ == "__main__":
    main()
