"""jaxnav: history-aware multimodal instruction-following navigation policies in JAX/Flax."""

from jaxnav.compile_cache import enable_compilation_cache

__version__ = "0.1.0"
__all__ = ["enable_compilation_cache"]
