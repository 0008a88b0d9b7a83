"""The image-text pairs of datasets, for in-domain encoder pretraining (`jaxnav encoder pretrain`).

    pairs = pretrain_pairs([read_dataset("data/real")])

Every state image with its episode's prompt ("state", grouped by episode, so held-out metrics are on
unseen episodes; the moment's caption beside it, for `view_caption`), and every waypoint image of each
vocabulary with its sentence ("option": a text that
describes its image, the pairs image-text matching trains on), and each state image of a simulated
episode with its caption, where it has one ("caption": what the simulator saw, jaxnav.sim.captions;
also a matching pair). An imported ROS bag gives the first two kinds; no captions are needed.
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
            group = f"{ds.root}#{e.id}"
            captions = list(e.captions) + [""] * (len(e.state_paths) - len(e.captions))  # a bag's: none
            states = range(len(e.state_paths))
            pairs += [PretrainPair(e.image(t), e.prompt, "state", group, captions[t]) for t in states]
            pairs += [PretrainPair(e.image(t), c, "caption", group) for t, c in enumerate(e.captions) if c.strip()]
        seen = set()
        for o in ds.options:
            if o.description.strip() and o.description not in seen:
                seen.add(o.description)
                pairs.append(PretrainPair(o.image(), o.description, "option", ""))
    return pairs
