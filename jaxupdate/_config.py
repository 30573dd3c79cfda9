"""Precision checks.

The library never flips JAX's configuration at import time; the CLI, the tests
and the benchmarks enable x64. Library entry points call `check_x64` so that a
user who forgot gets a clear message instead of silently wrong eigenvectors.
"""

from __future__ import annotations

import jax


def x64_enabled() -> bool:
    return bool(jax.config.read("jax_enable_x64"))


def check_x64(where: str = "jaxupdate") -> None:
    """Raise `TypeError` when JAX runs in float32.

    Modal sensitivities and eigenvector derivatives lose most of their digits in
    float32; the engine refuses rather than returning them.
    """
    if not x64_enabled():
        raise TypeError(
            f"{where}: float64 is required; call jax.config.update('jax_enable_x64', True) "
            "before using jaxupdate (the CLI does this for you)"
        )


def enable_x64() -> None:
    """Turn on float64 in JAX (for applications: CLI, tests, benchmarks)."""
    jax.config.update("jax_enable_x64", True)


#: Where the command line keeps compiled XLA programs between runs (override
#: with the environment variable `JAXUPDATE_CACHE_DIR`; an empty value turns
#: the cache off). A first run compiles; later runs of the same problem sizes
#: load the programs instead (JAX's persistent compilation cache).
CACHE_ENV = "JAXUPDATE_CACHE_DIR"


def enable_compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache for an application (the CLI); returns the folder or `None`."""
    import os
    from pathlib import Path

    folder = os.environ.get(CACHE_ENV)
    if folder is None:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        folder = str(Path(base) / "jaxupdate" / "xla")
    if not folder:
        return None
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home: compile every time, as without the cache
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
