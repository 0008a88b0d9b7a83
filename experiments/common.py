"""What the experiment scripts share: timing and writing results under experiments/results/."""

import os
import time

import numpy as np

from jaxnav.atomic import write_json, write_text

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
