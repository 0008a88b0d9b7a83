"""The image-text pairs of datasets, for in-domain encoder pretraining (`jaxnav encoder pretrain`).

    pairs = pretrain_pairs([read_dataset("data/real")])

Every state image with its episode's prompt ("state", grouped by episode, so held-out metrics are on
unseen episodes), and every waypoint image of each vocabulary with its sentence ("option": a text that
describes its image, the pairs image-text matching trains on). An imported ROS bag gives the same two
kinds; no captions are needed.
"""

from __future__ import annotations

from collections.abc import Sequence

from jaxnav.data.episodes import Dataset, DatasetError
from jaxnav.encoders.pretrain import PretrainPair


def pretrain_pairs(datasets: Sequence[Dataset]) -> list[PretrainPair]:
    """The pairs of every dataset, in a fixed order (dataset, episode, state; then the waypoints)."""
    pairs = []
    for ds in datasets:
        if not any(e.prompt.strip() for e in ds.episodes) and not any(o.description.strip() for o in ds.options):
            raise DatasetError(f"{ds.root}: no episode has a prompt and no waypoint a sentence; nothing to pretrain on")
        for e in ds.episodes:
            pairs += [
                PretrainPair(e.image(t), e.prompt, "state", f"{ds.root}#{e.id}") for t in range(len(e.state_paths))
            ]
        seen = set()
        for o in ds.options:
            if o.description.strip() and o.description not in seen:
                seen.add(o.description)
                pairs.append(PretrainPair(o.image(), o.description, "option", ""))
    return pairs
