"""Pictures of a run (matplotlib, written atomically as PNG): learning curves, decisions, trajectories."""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxnav.atomic import atomic_write


def _figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (8, 4)):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(rows, cols, figsize=size, squeeze=False)


def _save(plt, fig, path: str) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def plot_curves(history: Sequence[dict[str, Any]], path: str) -> None:
    """Training and validation loss and step accuracy per epoch (rows of metrics.jsonl)."""
    plt, fig, axes = _figure(1, 2, (10, 3.5))
    epochs = [r["epoch"] + 1 for r in history]
    for ax, metric in zip(axes[0], ("loss", "step_accuracy"), strict=True):
        ax.plot(epochs, [r["train"][metric] for r in history], label="train")
        val = [(r["epoch"] + 1, r["val"][metric]) for r in history if "val" in r]
        if val:
            ax.plot(*zip(*val, strict=True), label="validation")
        ax.set_xlabel("epoch")
        ax.set_title(metric.replace("_", " "))
        ax.grid(alpha=0.3)
        ax.legend()
    _save(plt, fig, path)


def plot_decisions(
    images: Sequence[np.ndarray],
    probabilities: Sequence[Sequence[float]],
    chosen: Sequence[int],
    option_names: Sequence[str],
    prompt: str,
    path: str,
) -> None:
    """One row per decision: the state image beside the softmax over options + EOS, the choice marked."""
    n = len(images)
    plt, fig, axes = _figure(n, 2, (9, 2.8 * n))
    names = [*option_names, "EOS"]
    for t in range(n):
        axes[t, 0].imshow(images[t])
        axes[t, 0].set_axis_off()
        axes[t, 0].set_title(f"state {t}", fontsize=9)
        colors = ["tab:orange" if j == chosen[t] else "tab:blue" for j in range(len(names))]
        axes[t, 1].barh(names, probabilities[t], color=colors)
        axes[t, 1].set_xlim(0, 1)
        axes[t, 1].invert_yaxis()
        axes[t, 1].set_title(f"chosen: {names[chosen[t]]}", fontsize=9)
    fig.suptitle(prompt, fontsize=9, wrap=True)
    _save(plt, fig, path)


def plot_trajectory(scene: Any, grid: Any, trajectory: np.ndarray, title: str, path: str) -> None:
    """The driven path on the episode's map, the waypoints labelled."""
    from jaxnav.sim.plot import trajectory_image

    plt, fig, axes = _figure(1, 1, (7, 5))
    ax = axes[0, 0]
    image = trajectory_image(scene, grid, trajectory, scale=1)
    h, _ = grid.shape
    ax.imshow(image)
    for w in scene.waypoints:
        r, c = grid.world_to_cell(np.asarray(w.pose[:2]))
        ax.annotate(w.name, (c, h - 1 - r), color="tab:blue", fontsize=8, xytext=(4, 4), textcoords="offset points")
    ax.set_title(title, fontsize=9, wrap=True)
    ax.set_axis_off()
    _save(plt, fig, path)
