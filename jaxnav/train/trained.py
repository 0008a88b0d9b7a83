"""A trained run ready to decide: its encoder (checked against the one it trained with), its token
statistics and its Decoder, for closed-loop evaluation and the policy server alike."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxnav.data.tokens import TokenStats
from jaxnav.encoders import load_encoder
from jaxnav.errors import JaxnavError
from jaxnav.policy import Decoder
from jaxnav.train.checkpoint import load_run


class TrainedPolicy:
    """policy = TrainedPolicy("checkpoints/real", "last"); tokens = policy.embed(images, texts) [B, D];
    decoder = policy.decoder(option_tokens [K, D])."""

    def __init__(self, run_dir: str, which: str = "last", encoder: str | None = None):
        import jax.numpy as jnp


        policy, self.variables, meta, encoder_params = load_run(run_dir, which)
        self.config = policy.config
        self.run_dir, self.which = run_dir, which
        self.run = meta.get("run", {})
        if "encoder" not in self.run:
            raise JaxnavError(f"--run {run_dir} was not trained on demonstrations (its checkpoint names no encoder)")
        self.encoder_name = encoder or self.run["encoder"]
        self.encoder = load_encoder(self.encoder_name, require_processor=True)
        if self.encoder.fingerprint() != self.run["encoder_fingerprint"]:
            # Exit 1, not 2: the flag is well formed, the weights it names are another encoder's.
            raise JaxnavError(f"--encoder {self.encoder_name!r} is not the one {run_dir} was trained with")
        if self.run.get("finetuned"):
            # The fingerprint above is of the weights fine-tuning started from; the tuned encoder computed
            # its tokens in the run's dtype (a frozen one made the cached tokens in float32).
            self.encoder = self.encoder.with_params(encoder_params, jnp.dtype(self.config.dtype))
        self.stats = TokenStats.from_dict(self.run["token_stats"]) if self.run.get("token_stats") else None

    def embed(self, images: Sequence[np.ndarray], texts: Sequence[str]) -> np.ndarray:
        """uint8 images [H, W, 3] + strings -> tokens [B, D] float32, normalized as in training."""
        from PIL import Image

        tokens = np.asarray(self.encoder.embed([Image.fromarray(i) for i in images], list(texts)), np.float32)
        return self.stats.apply(tokens) if self.stats is not None else tokens

    def embed_options(self, options: Sequence[Any]) -> np.ndarray:
        """The tokens [K, D] of a scene's options (each with .image and .description), one batch."""
        return self.embed([o.image for o in options], [o.description for o in options])

    def decoder(self, options: np.ndarray) -> Any:
        """A fresh episode's Decoder over option tokens [K, D]."""

        return Decoder(self.config, self.variables, options)
