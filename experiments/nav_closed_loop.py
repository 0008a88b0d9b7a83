"""Closed-loop navigation on generated office floors: corridor start, goal in one of three rooms.

python experiments/nav_closed_loop.py [episodes]   # writes experiments/results/nav_closed_loop.json
"""

import json
import os
import sys
import time

import numpy as np

from jaxnav.nav import KinematicRobot, Navigator, inflate
from jaxnav.nav.maps import office_map

HERE = os.path.dirname(os.path.abspath(__file__))


def main(episodes: int = 80) -> None:
    rows = []
    nav = Navigator()
    for seed in range(episodes):
        grid = office_map(seed)
        rng = np.random.default_rng(seed)
        start = (rng.uniform(0.5, 10.0), 1.0, rng.uniform(-3.0, 3.0))
        room = int(rng.integers(3))
        goal = (0.3 + room * 3.5 + rng.uniform(0.6, 2.9), rng.uniform(2.5, 4.7), 1.57)
        robot = KinematicRobot(inflate(grid), start)
        t0 = time.perf_counter()
        result = nav.navigate(robot, goal)
        rows.append(
            {
                "seed": seed,
                "reached": result.reached,
                "reason": result.reason,
                "sim_time": result.time,
                "wall_time": time.perf_counter() - t0,
                "path_length": result.path_length,
                "collisions": result.collisions,
                "recoveries": result.recoveries,
            }
        )
    reached = sum(r["reached"] for r in rows)
    summary = {
        "episodes": episodes,
        "reached": reached,
        "collisions": sum(r["collisions"] for r in rows),
        "failures": [r for r in rows if not r["reached"]],
        "sim_seconds_per_wall_second": sum(r["sim_time"] for r in rows) / sum(r["wall_time"] for r in rows),
    }
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "nav_closed_loop.json"), "w") as f:
        json.dump({"summary": summary, "episodes": rows}, f, indent=2)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 80)
