"""The synthetic task: attention-score head vs cosine heads, on seen and unseen vocabularies.

python experiments/synthetic_task.py  # writes experiments/results/synthetic_task.json
"""

import json
import os
import shutil

from jaxnav.train.synthetic import run_synthetic

HERE = os.path.dirname(os.path.abspath(__file__))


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
