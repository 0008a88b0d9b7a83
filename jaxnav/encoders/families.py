"""The encoder families jaxnav knows, by HF's model_type, and a family's random parameters. Each family
is defined whole in its own module; a new family is one module ending in its `ModelKind`, and one
entry here."""

from typing import Any

import jax
import numpy as np

from jaxnav.encoders.flava import FLAVA
from jaxnav.encoders.kind import ModelKind
from jaxnav.encoders.vilt import VILT

KINDS: dict[str, ModelKind] = {kind.name: kind for kind in (VILT, FLAVA)}


def init_params(kind: str, config: Any, key: jax.Array | None = None):
    """Randomly initialised parameters of a model kind (shapes only under eval_shape)."""
    spec = KINDS[kind]
    h, w = config.image_shape
    dummy = {
        "input_ids": np.zeros((1, 2), np.int32),
        "pixel_values": np.zeros((1, config.num_channels, h, w), np.float32),
    }
    arrays = spec.prepare(config, dummy, jax.random.key(0))
    return spec.module(config).init(jax.random.key(0) if key is None else key, **arrays)["params"]
