"""`jaxnav demo`: the mission end to end on the built-in scenes, on 2 CPU cores in a few minutes.

For each of office-virtual and office-real: collect expert demonstrations, encode every state and
option once with a frozen random-init encoder (no weights can be downloaded here), train a policy,
and evaluate it in closed loop on held-out seeds beside a random policy and the expert. One policy
per scene, as the paper trains one per domain: the per-dimension token statistics of a random encoder
differ so much between the flat virtual scene and the textured real one that a joint policy read the
prompts of neither well (measured: 60% / 35% success against 100% / 45% apart).
With real weights: `jaxnav demo --encoder dandelin/vilt-b32-mlm`.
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
    train_episodes: tuple[tuple[str, int], ...] = (("office-virtual", 100), ("office-real", 600))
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
    from jaxnav.data.episodes import collect
    from jaxnav.eval.closed_loop import EvalConfig, draw_episodes, evaluate_closed_loop, format_report, save_report
    from jaxnav.train.demonstrations import DemoTrainConfig, train_on_demonstrations

    cfg = cfg.sized()
    if cfg.encoder.startswith("random:"):
        print(
            f"The encoder is {cfg.encoder}: random-init weights (nothing can be downloaded here), with a WordPiece\n"
            "vocabulary trained on the scenes' texts. With real weights, where the hub is reachable:\n"
            "  jaxnav demo --encoder dandelin/vilt-b32-mlm\n"
        )
    timings = {"collect_s": 0.0, "encode_and_train_s": 0.0, "evaluate_s": 0.0}
    reports, tables = {}, []
    eval_episodes = dict(cfg.eval_episodes)
    for scene, n in cfg.train_episodes:
        start = time.perf_counter()
        data = os.path.join(cfg.out, "data", scene)
        collect(scene, n, data, seed=0, workers=cfg.workers)
        timings["collect_s"] += time.perf_counter() - start

        start = time.perf_counter()
        run_dir = os.path.join(cfg.out, f"run-{scene}")
        shutil.rmtree(run_dir, ignore_errors=True)  # the data and its token cache are kept and reused
        train_cfg = DemoTrainConfig(data=(data,), encoder=cfg.encoder, out=run_dir, epochs=cfg.epochs)
        trained = train_on_demonstrations(train_cfg)
        timings["encode_and_train_s"] += time.perf_counter() - start

        start = time.perf_counter()
        ev = EvalConfig(
            run=run_dir, scene=scene, episodes=eval_episodes[scene], seed=cfg.eval_seed, workers=cfg.workers
        )
        report = evaluate_closed_loop(ev)
        save_report(report, os.path.join(cfg.out, f"eval_{scene}.json"))
        draw_episodes(ev, report, os.path.join(cfg.out, "pictures", scene))
        timings["evaluate_s"] += time.perf_counter() - start
        last = trained.fit.history[-1]
        train_acc, val_acc = last["train"]["step_accuracy"], last.get("val", {}).get("step_accuracy")
        reports[scene] = {k: v for k, v in report.items() if k != "records"}
        reports[scene]["training"] = {
            "episodes": trained.train_episodes,
            "validation_episodes": trained.val_episodes,
            "train_step_accuracy": train_acc,
            "val_step_accuracy": val_acc,
        }
        tables.append(
            f"{scene}: policy trained on {trained.train_episodes} episodes ({trained.val_episodes} validation), "
            f"{cfg.epochs} epochs, step accuracy {train_acc:.3f} train, "
            f"{float('nan') if val_acc is None else val_acc:.3f} validation\n" + format_report(report)
        )
    header = f"encoder {cfg.encoder} (frozen); one policy per scene; held-out evaluation seeds from {cfg.eval_seed}"
    text = "\n\n".join([header, *tables, "seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items())])
    print("\n" + text)
    write_text(os.path.join(cfg.out, "summary.txt"), text + "\n")
    write_json(
        os.path.join(cfg.out, "summary.json"), {"config": dataclasses.asdict(cfg), "timings": timings, **reports}
    )
    print(f"\nreports, pictures and the run in {cfg.out}")
    return reports
