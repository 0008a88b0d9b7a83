"""Pictures of a run (matplotlib, written atomically as PNG): learning curves, decisions, trajectories."""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxnav.atomic import atomic_write
from jaxnav.nav.grid import OccupancyGrid
from jaxnav.sim.authoring import SceneCheck
from jaxnav.sim.scene import Scene, rasterize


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


def plot_trajectory(scene: Scene, grid: OccupancyGrid, trajectory: np.ndarray, title: str, path: str) -> None:
    """The driven path on the episode's map, the waypoints labelled."""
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


def plot_scene_check(check: SceneCheck, picture: str | None = None) -> str:
    """Draw a checked scene (the map with every dynamic object present, the waypoints, the start) to
    `picture` (default: check.png beside its scene.yaml); returns the path."""
    if check.scene is None:
        raise ValueError(f"{check.path}: no waypoints yet, nothing to draw")
    scene = check.scene
    picture = picture or os.path.join(os.path.dirname(os.path.abspath(check.path)), "check.png")
    grid = rasterize(scene.grid, [o for o in scene.objects if not o.static])
    title = f"{scene.name}: {len(check.problems)} problems" if check.problems else f"{scene.name}: ready"
    plot_trajectory(scene, grid, np.asarray([scene.start]), title, picture)
    return picture


def trajectory_image(scene: Scene, grid: OccupancyGrid, trajectory: np.ndarray, scale: int = 3) -> np.ndarray:
    """uint8 [H*scale, W*scale, 3]: the episode's occupancy (walls black, objects grey), waypoints (blue),
    the driven path (red, darker early, brighter late), north up."""
    img = np.full((*grid.shape, 3), 255, np.uint8)
    img[grid.occupied] = (150, 150, 150)
    img[scene.grid.occupied] = (0, 0, 0)

    def cells(xy):
        rc = grid.world_to_cell(np.asarray(xy)[..., :2])
        ok = grid.contains(rc)
        return rc[ok]

    for w in scene.waypoints:
        r, c = grid.world_to_cell(w.pose[:2])
        img[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3] = (40, 90, 230)
    path = cells(trajectory)
    shade = np.linspace(120, 255, max(len(path), 1)).astype(np.uint8)
    img[path[:, 0], path[:, 1]] = np.stack([shade, np.zeros_like(shade), np.zeros_like(shade)], -1)
    return np.kron(np.flipud(img), np.ones((scale, scale, 1), np.uint8))
