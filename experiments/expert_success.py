"""The expert and a random policy in closed loop on both built-in scenes (the closed-loop evaluator's
"expert" and "random" agents, seeds 0..N-1).

python experiments/expert_success.py [episodes]   # writes experiments/results/expert_success.json
"""

import os
import sys
from collections import Counter

from common import RESULTS

from jaxnav.atomic import write_json
from jaxnav.eval.closed_loop import EvalConfig, evaluate_closed_loop


def main(episodes: int = 50) -> None:
    summary = {}
    for scene in ("office-virtual", "office-real"):
        config = EvalConfig(scene=scene, episodes=episodes, seed=0, agents=("random", "expert"), progress=False)
        report = evaluate_closed_loop(config)
        branches = Counter(
            f"{r['template']}: {r['expert_plan'][-1]}"
            for r in report["records"]["expert"]
            if r["template"] in ("cone", "door")
        )
        summary[scene] = {
            "episodes": episodes,
            "expert_success": report["expert"]["success_rate"],
            "random_success": report["random"]["success_rate"],
            "expert_collisions": report["expert"]["collisions"],
            "conditional_branches": dict(branches),
        }
        print(scene, summary[scene])
    os.makedirs(RESULTS, exist_ok=True)
    write_json(os.path.join(RESULTS, "expert_success.json"), summary)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 50)
