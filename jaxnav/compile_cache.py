"""XLA's persistent compilation cache for jaxnav's programs: compiled once per machine, loaded after that.

An encoder's jitted forward, a train step or a rollout compiles for seconds, and the compiler's heap
stays with the process. With the cache on, a later process loads the executable instead: the default
ViLT's load + first forward then adds 1.22x the memory transformers adds, against 1.34x when it
compiles (experiments/bench_loading_memory.py). The `jaxnav` command turns it on; library users call
`enable_compilation_cache()` themselves. The executables loaded are the ones compiled, so results do
not change.
"""

from __future__ import annotations

import os

ENV = "JAXNAV_COMPILATION_CACHE"  # a folder, or "off"
MAX_BYTES = 2 * 2**30  # JAX evicts the least recently used entries beyond this


def default_folder() -> str:
    """$XDG_CACHE_HOME/jaxnav/xla, or ~/.cache/jaxnav/xla."""
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "jaxnav", "xla")


def enable_compilation_cache(folder: str | None = None, min_compile_time_s: float = 0.0) -> str | None:
    """Keep compiled XLA programs in `folder` (default: $JAXNAV_COMPILATION_CACHE, else `default_folder()`)
    and load them in later processes; returns the folder in use, or None when the variable is "off".

    A folder already chosen through JAX's own setting (JAX_COMPILATION_CACHE_DIR) is kept, with its
    thresholds. Programs that compile faster than `min_compile_time_s` are not written: by default every
    one is, for each first compile also costs memory (the compiler's start). It may be called after
    programs have compiled (those are not written). The cache runs code from its folder: keep it where
    only you can write. An OSError when the folder cannot be made.
    """
    if min_compile_time_s < 0:
        raise ValueError(f"min_compile_time_s must be >= 0, got {min_compile_time_s}")
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    if jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir
    choice = folder or os.environ.get(ENV) or default_folder()
    if choice.strip().lower() == "off":
        return None
    os.makedirs(choice, exist_ok=True)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    compilation_cache.set_cache_dir(choice)
    return choice
