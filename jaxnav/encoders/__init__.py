"""Vision-language encoders as Flax modules, with Hugging Face checkpoints read from disk.

enc = load_encoder("path/to/folder")   # kind from config.json: "vilt"
tokens = enc.embed(images, texts)      # [B, d]
"""

from jaxnav.encoders.checkpoint import CheckpointError, read_state_dict
from jaxnav.encoders.encoder import Encoder, load_encoder
from jaxnav.encoders.vilt import ViltConfig, ViltModel

__all__ = ["CheckpointError", "Encoder", "ViltConfig", "ViltModel", "load_encoder", "read_state_dict"]
