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
from jaxnav.data.episodes import collect, read_dataset
from jaxnav.data.pretrain_corpus import pretrain_pairs
from jaxnav.encoders import load_encoder
from jaxnav.encoders.pretrain import PretrainConfig
from jaxnav.encoders.pretrain_run import pretrain_or_reuse
from jaxnav.eval.closed_loop import EvalConfig, draw_episodes, evaluate_closed_loop, format_report, save_report
from jaxnav.settings import build_from_file, check_int, config_file, refuse
from jaxnav.train.config import RunConfig
from jaxnav.train.demonstrations import train_on_demonstrations


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """`jaxnav demo`'s settings. The demo's own values are jaxnav/configs/demo.yaml (and demo_quick.yaml
    for --quick): `DemoConfig.load()` reads them."""

    out: str  # where the demo writes its data, runs, reports and pictures
    encoder: str  # random:<preset>, a folder or a hub id
    workers: int  # processes that collect and evaluate episodes
    train_episodes: dict[str, int]  # per scene: expert demonstrations collected (seeds 0..N-1)
    eval_episodes: dict[str, int]  # per scene: closed-loop episodes on held-out seeds
    eval_seed: int  # the first held-out seed (collection uses seeds 0..N-1)
    pretrain_steps: int = 0  # pretrain the encoder in-domain first, this many steps (0: off)
    run: dict[str, Any] = dataclasses.field(default_factory=dict)  # each scene's RunConfig settings

    def __post_init__(self) -> None:
        check_int(self, "workers")
        check_int(self, "pretrain_steps", low=0)
        check_int(self, "eval_seed", low=0)
        for name in ("train_episodes", "eval_episodes"):
            for scene, n in getattr(self, name).items():
                if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                    refuse(self, f"{{{name}}} {scene}: {n!r} is not a positive number of episodes", name)
        missing = sorted(set(self.train_episodes) - set(self.eval_episodes))
        if missing:
            refuse(self, f"{{eval_episodes}} names no number for {missing}", "eval_episodes")
        self.run_config(data="data")  # the run settings are checked now, not after collecting

    @classmethod
    def load(cls, quick: bool = False, **overrides: Any) -> DemoConfig:
        """The demo's settings (--quick: the smoke-test sizes), `overrides` on top."""
        return build_from_file(cls, config_file("demo_quick" if quick else "demo"), overrides)

    def run_config(self, data: str, encoder: str | None = None, out: str = "run") -> RunConfig:
        """One scene's training run."""
        return RunConfig.of(**{**self.run, "data": (data,), "encoder": encoder or self.encoder, "out": out})


def pretrained_encoder(cfg: DemoConfig, data: list[str]) -> str:
    """cfg.encoder pretrained in-domain on the collected datasets' pairs, in <out>/encoder-pretrained;
    a folder an earlier demo pretrained with the same settings and data is reused."""

    folder = os.path.join(cfg.out, "encoder-pretrained")
    pairs = pretrain_pairs([read_dataset(d) for d in data])
    warmup = min(PretrainConfig.warmup, cfg.pretrain_steps - 1)
    pcfg = PretrainConfig(encoder=cfg.encoder, out=folder, steps=cfg.pretrain_steps, warmup=warmup)
    return pretrain_or_reuse(pairs, pcfg)


def train_and_evaluate(
    cfg: DemoConfig,
    scene: str,
    data: str,
    encoder: str,
    suffix: str,
    timings: dict[str, float],
    loaded: Any = None,
) -> tuple[dict[str, Any], str]:
    """One scene's policy on one encoder (named `encoder`; `loaded`, when given, is it already loaded),
    trained and evaluated: (report without records, table)."""

    name = scene + ("-pretrained" if suffix else "")
    start = time.perf_counter()
    run_dir = os.path.join(cfg.out, f"run-{name}")
    shutil.rmtree(run_dir, ignore_errors=True)  # the data and its token cache are kept and reused
    train_cfg = cfg.run_config(data, encoder, run_dir)
    trained = train_on_demonstrations(train_cfg, loaded)
    timings["encode_and_train_s"] += time.perf_counter() - start

    start = time.perf_counter()
    ev = EvalConfig(run=run_dir, scene=scene, episodes=cfg.eval_episodes[scene], seed=cfg.eval_seed,
                    workers=cfg.workers)  # fmt: skip
    report = evaluate_closed_loop(ev)
    save_report(report, os.path.join(cfg.out, f"eval_{name}.json"))
    draw_episodes(ev, report, os.path.join(cfg.out, "pictures", name))
    timings["evaluate_s"] += time.perf_counter() - start
    last = trained.fit.history[-1]
    train_acc, val_acc = last["train"]["step_accuracy"], last.get("val", {}).get("step_accuracy")
    summary = {k: v for k, v in report.items() if k != "records"}
    summary["training"] = {
        "encoder": encoder,
        "episodes": trained.train_episodes,
        "validation_episodes": trained.val_episodes,
        "train_step_accuracy": train_acc,
        "val_step_accuracy": val_acc,
    }
    table = (
        f"{scene}{suffix}: policy trained on {trained.train_episodes} episodes ({trained.val_episodes} validation), "
        f"{train_cfg.train.epochs} epochs, step accuracy {train_acc:.3f} train, "
        f"{float('nan') if val_acc is None else val_acc:.3f} validation\n" + format_report(report)
    )
    return summary, table


def run_demo(cfg: DemoConfig | None = None) -> dict[str, Any]:
    """Runs the whole loop (default: `DemoConfig.load()`); prints the tables and returns the per-scene
    reports (with pretraining on, a second report per scene, "<scene> (in-domain pretrained)")."""
    cfg = cfg or DemoConfig.load()
    loaded = load_encoder(cfg.encoder, require_processor=True)  # a bad --encoder fails before collecting
    if cfg.encoder.startswith("random:"):
        print(
            f"The encoder is {cfg.encoder}: random-init weights (nothing can be downloaded here), with a\n"
            "character vocabulary. With real weights, where the hub is reachable:\n"
            "  jaxnav demo --encoder dandelin/vilt-b32-mlm\n"
        )
    timings = {"collect_s": 0.0, "pretrain_s": 0.0, "encode_and_train_s": 0.0, "evaluate_s": 0.0}
    data = {}
    for scene, n in cfg.train_episodes.items():
        start = time.perf_counter()
        data[scene] = os.path.join(cfg.out, "data", scene)
        collect(scene, n, data[scene], seed=0, workers=cfg.workers)
        timings["collect_s"] += time.perf_counter() - start
    arms = [("", cfg.encoder)]
    if cfg.pretrain_steps:
        start = time.perf_counter()
        arms.append((" (in-domain pretrained)", pretrained_encoder(cfg, list(data.values()))))
        timings["pretrain_s"] += time.perf_counter() - start
    reports, tables = {}, []
    for scene in cfg.train_episodes:
        for suffix, encoder in arms:
            given = loaded if encoder == cfg.encoder else None  # the one loaded above, not loaded again
            reports[scene + suffix], table = train_and_evaluate(
                cfg, scene, data[scene], encoder, suffix, timings, given
            )
            tables.append(table)
    header = f"encoder {cfg.encoder} (frozen); one policy per scene; held-out evaluation seeds from {cfg.eval_seed}"
    text = "\n\n".join([header, *tables, "seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items())])
    print("\n" + text)
    write_text(os.path.join(cfg.out, "summary.txt"), text + "\n")
    write_json(
        os.path.join(cfg.out, "summary.json"), {"config": dataclasses.asdict(cfg), "timings": timings, **reports}
    )
    print(f"\nreports, pictures and the run in {cfg.out}")
    return reports
