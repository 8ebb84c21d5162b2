"""Process-wide JAX settings, for entry points only (commands, notebooks, tests): never applied on
import. `experiments/_setup.py` re-exports them for the commands."""

import os
import pathlib


def set_cpu_devices(n: int | None = None) -> int:
    """Split the CPU into `n` XLA devices (default: one per core) so env batches can be sharded.

    Must run before JAX initialises; measured here: 1.8-2x MJX throughput on 2 cores
    (docs/performance.md). SALAMANDER_CPU_DEVICES overrides the default.
    """
    n = n or int(os.environ.get("SALAMANDER_CPU_DEVICES", os.cpu_count() or 1))
    flags = os.environ.get("XLA_FLAGS", "")
    if n > 1 and "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    return n


def setup_jax(cache_dir: str | None = None) -> None:
    """Enable JAX's persistent compilation cache (default ~/.cache/salamander_mjx/jax)."""
    import jax

    cache = cache_dir or os.environ.get(
        "SALAMANDER_JAX_CACHE", str(pathlib.Path.home() / ".cache" / "salamander_mjx" / "jax")
    )
    pathlib.Path(cache).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
