"""Vision-language encoders as Flax modules, with Hugging Face checkpoints read from disk and written back.

enc = load_encoder("path/to/folder")   # kind from config.json: "vilt" or "flava"
out = enc.forward(**inputs)            # HF's outputs (out.pooler_output); traceable under jax.jit
tokens = enc.embed(images, texts)      # [B, d]
enc.save_pretrained("out/")            # loadable by transformers' from_pretrained
"""

from jaxnav.encoders.checkpoint import CheckpointError, read_state_dict
from jaxnav.encoders.encoder import Encoder, load_encoder
from jaxnav.encoders.outputs import ModelOutput
from jaxnav.encoders.vilt import ViltConfig, ViltModel

__all__ = [
    "CheckpointError",
    "Encoder",
    "ModelOutput",
    "ViltConfig",
    "ViltModel",
    "load_encoder",
    "read_state_dict",
]
