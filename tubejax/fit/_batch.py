"""JAX's persistent compilation cache for the command-line entry points."""

from __future__ import annotations

import jax


def enable_compilation_cache(path=None) -> str:
    """Switch on JAX's persistent compilation cache (default `~/.cache/tubejax/jax`), so later
    processes reuse the fitter's compiled kernels. For command-line entry points; a library
    import never changes JAX's configuration by itself."""
    import os

    path = str(path or os.path.join(os.path.expanduser("~"), ".cache", "tubejax", "jax"))
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return path
