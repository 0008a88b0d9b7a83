"""jaxnav: history-aware multimodal instruction-following navigation policies in JAX/Flax."""

__version__ = "0.1.0"
