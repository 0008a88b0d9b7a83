"""The expert and a random policy in closed loop on both built-in scenes.

python experiments/expert_success.py [episodes]   # writes experiments/results/expert_success.json
"""

import json
import os
import sys
from collections import Counter

import numpy as np
from common import RESULTS

from jaxnav.sim import make_env


def rollout(env, seed, policy):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed + 10_000)
    while True:
        obs, _, terminated, truncated, info = env.step(policy(info, rng))
        if terminated or truncated:
            return info


def main(episodes: int = 50) -> None:
    summary = {}
    for scene in ("office-virtual", "office-real"):
        env = make_env(scene)
        expert, branches, collisions = 0, Counter(), 0
        for seed in range(episodes):
            info = rollout(env, seed, lambda info, rng: info["expert_action"])
            expert += info["success"]
            collisions += sum(r.collisions for r in env.nav_results)
            if env.task.template in ("cone", "door"):
                branches[f"{env.task.template}: {info['plan'][-1]}"] += 1
        random = sum(
            rollout(env, seed, lambda info, rng, n=env.action_space.n: int(rng.integers(n)))["success"]
            for seed in range(episodes)
        )
        summary[scene] = {
            "episodes": episodes,
            "expert_success": expert / episodes,
            "random_success": random / episodes,
            "expert_collisions": collisions,
            "conditional_branches": dict(branches),
        }
        print(scene, summary[scene])
    os.makedirs(RESULTS, exist_ok=True)
    with open(os.path.join(RESULTS, "expert_success.json"), "w") as f:
        json.dump(summary, f, indent=2)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 50)
