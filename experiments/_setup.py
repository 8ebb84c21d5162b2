"""Process-wide JAX settings for entry points (never done on library import)."""

import os
import pathlib


def setup_jax(cache_dir: str | None = None) -> None:
    """Enable JAX's persistent compilation cache (default ~/.cache/salamander_mjx/jax)."""
    import jax

    cache = cache_dir or os.environ.get("SALAMANDER_JAX_CACHE",
                                        str(pathlib.Path.home() / ".cache" / "salamander_mjx" / "jax"))
    pathlib.Path(cache).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
