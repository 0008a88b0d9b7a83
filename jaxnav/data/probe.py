"""The token probe's inputs from a dataset: state images spread over its episodes, and its prompts.

    images, prompts = probe_inputs(read_dataset("data/real"), n_images=16)
    report = probe_encoder(load_encoder("random:vilt-small"), images, prompts)

A simulated dataset's scene adds every prompt its tasks can give (also those no episode drew); an
imported bag has only the prompts its episodes were given.
"""

from __future__ import annotations

import os

import numpy as np
from PIL import Image

from jaxnav.data.episodes import Dataset, DatasetError
from jaxnav.sim.scene import BUILTIN, load_scene
from jaxnav.sim.tasks import scene_tasks


def scene_prompts(scene: str) -> list[str]:
    """Every prompt of a built-in scene's tasks, or [] when `scene` names none (an imported bag)."""

    if not os.path.isdir(os.path.join(BUILTIN, scene)):
        return []
    return [t.prompt for t in scene_tasks(load_scene(scene))]


def probe_inputs(dataset: Dataset, n_images: int = 16) -> tuple[list[Image.Image], list[str]]:
    """`n_images` state images evenly spaced over all the dataset's states (in episode order), and the
    distinct prompts of its episodes and scene, sorted."""
    paths = [p for e in dataset.episodes for p in e.state_paths]
    prompts = sorted({e.prompt for e in dataset.episodes} | set(scene_prompts(dataset.scene)))
    if len(paths) < 2:
        raise DatasetError(f"{dataset.root}: the token probe needs at least 2 state images, found {len(paths)}")
    if len(prompts) < 2:
        raise DatasetError(f"{dataset.root}: the token probe needs at least 2 distinct prompts, found {len(prompts)}")
    picks = np.unique(np.linspace(0, len(paths) - 1, min(n_images, len(paths))).round().astype(int))
    return [Image.open(paths[i]).convert("RGB") for i in picks], prompts
