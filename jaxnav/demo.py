"""`jaxnav demo`: the mission end to end on the built-in scenes, on 2 CPU cores in a few minutes.

Collect expert demonstrations of office-virtual and office-real, build a random-init encoder (no
weights can be downloaded here), encode every state and option once, train one policy on both
scenes (each with its own vocabulary), and evaluate it in closed loop on held-out seeds beside a
random policy and the expert. With real weights: `jaxnav demo --encoder dandelin/vilt-b32-mlm`.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
from typing import Any

from jaxnav.atomic import write_json, write_text


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    out: str = "checkpoints/demo"
    encoder: str = "random:vilt-small"
    workers: int = 2
    quick: bool = False
    train_episodes: tuple[tuple[str, int], ...] = (("office-virtual", 40), ("office-real", 150))
    eval_episodes: tuple[tuple[str, int], ...] = (("office-virtual", 20), ("office-real", 40))
    eval_seed: int = 10_000  # collection uses seeds 0..N-1: these are held out
    epochs: int = 120

    def sized(self) -> DemoConfig:
        """The --quick setting: a tiny encoder, few episodes and epochs (a smoke test, not a result)."""
        if not self.quick:
            return self
        encoder = "random:vilt-tiny" if self.encoder == DemoConfig.encoder else self.encoder
        return dataclasses.replace(
            self,
            encoder=encoder,
            train_episodes=(("office-virtual", 8), ("office-real", 12)),
            eval_episodes=(("office-virtual", 3), ("office-real", 4)),
            epochs=10,
        )


def run_demo(cfg: DemoConfig = DemoConfig()) -> dict[str, Any]:
    """Runs the whole loop; prints the tables and returns the per-scene reports."""
    from jaxnav.cli import format_report
    from jaxnav.data.episodes import collect
    from jaxnav.eval.closed_loop import EvalConfig, draw_episodes, evaluate_closed_loop, save_report
    from jaxnav.train.demonstrations import DemoTrainConfig, train_on_demonstrations

    cfg = cfg.sized()
    if cfg.encoder.startswith("random:"):
        print(
            f"The encoder is {cfg.encoder}: random-init weights (nothing can be downloaded here), with a WordPiece\n"
            "vocabulary trained on the scenes' texts. With real weights, where the hub is reachable:\n"
            "  jaxnav demo --encoder dandelin/vilt-b32-mlm\n"
        )
    timings: dict[str, float] = {}
    start = time.perf_counter()
    data = []
    for scene, n in cfg.train_episodes:
        path = os.path.join(cfg.out, "data", scene)
        collect(scene, n, path, seed=0, workers=cfg.workers)
        data.append(path)
    timings["collect_s"] = time.perf_counter() - start

    run_dir = os.path.join(cfg.out, "run")
    shutil.rmtree(run_dir, ignore_errors=True)
    start = time.perf_counter()
    train_cfg = DemoTrainConfig(data=tuple(data), encoder=cfg.encoder, out=run_dir, epochs=cfg.epochs)
    trained = train_on_demonstrations(train_cfg)
    timings["encode_and_train_s"] = time.perf_counter() - start

    reports, tables = {}, []
    start = time.perf_counter()
    for scene, n in cfg.eval_episodes:
        ev = EvalConfig(run=run_dir, scene=scene, episodes=n, seed=cfg.eval_seed, workers=cfg.workers)
        report = evaluate_closed_loop(ev)
        save_report(report, os.path.join(cfg.out, f"eval_{scene}.json"))
        draw_episodes(ev, report, os.path.join(cfg.out, "pictures", scene))
        reports[scene] = {k: v for k, v in report.items() if k != "records"}
        tables.append(format_report(report))
    timings["evaluate_s"] = time.perf_counter() - start

    last = trained.fit.history[-1]
    header = (
        f"encoder {cfg.encoder}; policy trained on {trained.train_episodes} episodes "
        f"({trained.val_episodes} validation), {cfg.epochs} epochs: train step accuracy "
        f"{last['train']['step_accuracy']:.3f}, validation {last.get('val', {}).get('step_accuracy', float('nan')):.3f}"
    )
    text = "\n\n".join([header, *tables, "seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items())])
    print("\n" + text)
    write_text(os.path.join(cfg.out, "summary.txt"), text + "\n")
    write_json(
        os.path.join(cfg.out, "summary.json"), {"config": dataclasses.asdict(cfg), "timings": timings, **reports}
    )
    print(f"\nreports, pictures and the run in {cfg.out}")
    return reports
