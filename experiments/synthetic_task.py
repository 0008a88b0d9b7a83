"""The synthetic task: attention-score head vs cosine heads, on seen and unseen vocabularies.

python experiments/synthetic_task.py  # writes experiments/results/synthetic_task.json

This is the proof that the policy learns a dynamic action space: the evaluation vocabularies are new
random options, and more of them than any training episode had.
"""

import dataclasses
import json
import os
import shutil
from typing import Any

from jaxnav.data.synthetic import synthetic_episodes
from jaxnav.policy import PolicyConfig
from jaxnav.train import OptimizerConfig, ScheduleConfig, TrainConfig, fit
from jaxnav.train.teacher_forced import evaluate

HERE = os.path.dirname(os.path.abspath(__file__))


@dataclasses.dataclass(frozen=True)
class SyntheticTask:
    train_episodes: int = 16000
    val_episodes: int = 500
    unseen_episodes: int = 500
    dim: int = 64
    train_options: tuple[int, int] = (2, 8)
    unseen_options: tuple[int, int] = (9, 16)
    targets: tuple[int, int] = (1, 6)


def synthetic_config(head: str = "attention", epochs: int = 6, **policy) -> tuple[PolicyConfig, TrainConfig]:
    """A small GPT and a short one-round schedule (in epochs); `policy` overrides PolicyConfig fields."""
    policy = PolicyConfig(**{"d_model": 64, "n_layers": 2, "n_heads": 4, "max_steps": 8, "head": head, **policy})
    schedule = ScheduleConfig(peak_lr=3e-3, warmup=1, cosine=epochs)
    train = TrainConfig(
        batch_size=32,
        epochs=epochs,
        optimizer=OptimizerConfig(schedule=schedule),
        checkpoint_every=1000,
        step_buckets=(8,),
        option_buckets=(8, 16),
    )
    return policy, train


def run_synthetic(
    run_dir: str,
    head: str = "attention",
    epochs: int = 6,
    task: SyntheticTask = SyntheticTask(),
    seed: int = 0,
    progress: bool = True,
    **policy: Any,
) -> dict[str, Any]:
    """Train on the synthetic task; returns validation and unseen-vocabulary metrics."""
    policy_cfg, train_cfg = synthetic_config(head, epochs, **policy)
    train_cfg = dataclasses.replace(train_cfg, seed=seed, progress=progress)
    kw = {"dim": task.dim, "targets": task.targets}
    train = synthetic_episodes(task.train_episodes, seed, options=task.train_options, **kw)
    val = synthetic_episodes(task.val_episodes, seed + 1, options=task.train_options, **kw)
    unseen = synthetic_episodes(task.unseen_episodes, seed + 2, options=task.unseen_options, **kw)
    result = fit(policy_cfg, train_cfg, train, val, run_dir)
    buckets = {"step_buckets": train_cfg.step_buckets, "option_buckets": train_cfg.option_buckets}
    return {
        "head": head,
        "val": evaluate(result.state, val, train_cfg.batch_size, **buckets),
        "unseen": evaluate(result.state, unseen, train_cfg.batch_size, **buckets),
        "unseen_options": list(task.unseen_options),
        "epochs": epochs,
        "run_dir": run_dir,
    }


def main() -> None:
    rows = []
    variants = (
        ("attention", True, "attention score"),
        ("cosine", True, "cosine, learned temperature"),
        ("cosine", False, "cosine, raw (paper code)"),
    )
    for head, learned, label in variants:
        run_dir = os.path.join(HERE, "..", "checkpoints", f"synthetic-{head}-{learned}")
        shutil.rmtree(run_dir, ignore_errors=True)
        result = run_synthetic(run_dir, head=head, progress=False, cosine_learned_temperature=learned)
        rows.append({"label": label, **result})
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "synthetic_task.json"), "w") as f:
        json.dump(rows, f, indent=2)
    print("| head | val step acc | val episode acc | unseen step acc (9-16 options) | unseen episode acc |")
    print("|---|---|---|---|---|")
    for r in rows:
        v, u = r["val"], r["unseen"]
        print(
            f"| {r['label']} | {v['step_accuracy']:.4f} | {v['episode_accuracy']:.4f} "
            f"| {u['step_accuracy']:.4f} | {u['episode_accuracy']:.4f} |"
        )


if __name__ == "__main__":
    main()
