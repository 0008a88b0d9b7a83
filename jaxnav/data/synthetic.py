"""A synthetic task in token space that needs the history and a dynamic vocabulary to solve.

Options are random vectors of norm sqrt(dim), new for every episode. At each navigation step the state token holds
a noisy copy of the target option plus a weaker distractor option; the policy must pick the target.
After the last target the robot is "there": the final state holds the option it just drove to again
(plus a distractor), and the right answer is EOS. Telling "go to X" from "you are at X, stop" needs the
previous action, i.e. the history.
"""

from __future__ import annotations

import numpy as np

from jaxnav.data.batching import TokenEpisode


def synthetic_episode(
    rng: np.random.Generator,
    dim: int = 64,
    num_options: int = 4,
    num_targets: int = 3,
    noise: float = 0.1,
    distractor: float = 0.4,
) -> TokenEpisode:
    """One episode: num_targets navigation steps (no target twice in a row), then EOS."""
    if num_options < 2:
        raise ValueError(f"synthetic episodes need at least 2 options, got {num_options}")
    options = rng.normal(size=(num_options, dim))
    # Equal norms (sqrt(dim), unit-variance entries) make the dot product with the state a fair test.
    options = (options * np.sqrt(dim) / np.linalg.norm(options, axis=1, keepdims=True)).astype(np.float32)
    targets = [int(rng.integers(num_options))]
    for _ in range(num_targets - 1):
        targets.append(int((targets[-1] + rng.integers(1, num_options)) % num_options))
    shown = targets + [targets[-1]]  # the final state shows where the robot now is
    states = []
    for target in shown:
        other = int((target + rng.integers(1, num_options)) % num_options)
        states.append(options[target] + distractor * options[other] + noise * rng.normal(size=dim))
    labels = np.array(targets + [num_options], np.int32)
    return TokenEpisode(np.asarray(states, np.float32), options, labels)


def synthetic_episodes(
    n: int,
    seed: int,
    dim: int = 64,
    options: tuple[int, int] = (2, 8),
    targets: tuple[int, int] = (1, 6),
    noise: float = 0.1,
    distractor: float = 0.4,
) -> list[TokenEpisode]:
    """n episodes with vocabulary sizes and navigation-step counts drawn uniformly from the closed ranges."""
    rng = np.random.default_rng(seed)
    return [
        synthetic_episode(
            rng,
            dim,
            int(rng.integers(options[0], options[1] + 1)),
            int(rng.integers(targets[0], targets[1] + 1)),
            noise,
            distractor,
        )
        for _ in range(n)
    ]
