"""Process-wide JAX settings, for entry points only (commands, notebooks, tests): never applied on
import. `experiments/_setup.py` re-exports them for the commands (and their flags for several
processes, `add_distributed_args`)."""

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


DISTRIBUTED_ENV = {
    "coordinator": "SALAMANDER_COORDINATOR",
    "num_processes": "SALAMANDER_NUM_PROCESSES",
    "process_id": "SALAMANDER_PROCESS_ID",
}
"""The environment variables `setup_distributed` reads where its arguments are not given."""


def setup_distributed(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    heartbeat_timeout_s: int = 100,
) -> int:
    """Join JAX's multi-controller runtime (`jax.distributed.initialize`) so that `jax.devices()`
    is every process's devices and one jitted program runs across them (CPU collectives over
    gloo). Call it in an entry point, after `set_cpu_devices` and before anything computes.

    coordinator: "host:port" of process 0's coordinator, or "auto" for JAX's own cluster
    detection (SLURM, Open MPI, ...); num_processes, process_id: this run's size and this
    process's index. Each falls back to its environment variable (`DISTRIBUTED_ENV`). Without a
    coordinator this is one process and nothing is done. A process that stops answering for
    `heartbeat_timeout_s` seconds ends the others (the runtime's own heartbeat). Returns this
    process's index (0 for one process). Raises ValueError naming the setting that is missing or
    out of range."""
    coordinator = coordinator or os.environ.get(DISTRIBUTED_ENV["coordinator"]) or None
    if coordinator is None:
        return 0

    def number(name: str, value) -> int | None:
        value = value if value is not None else os.environ.get(DISTRIBUTED_ENV[name])
        if value is None or value == "":
            return None
        try:
            return int(value)
        except ValueError:
            raise ValueError(f"{name}={value!r}: expected an integer") from None

    n, i = number("num_processes", num_processes), number("process_id", process_id)
    if coordinator != "auto":
        host, _, port = coordinator.rpartition(":")
        if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            # (gRPC crashes the process on a port it cannot read, e.g. 1237a: refuse it here)
            raise ValueError(f"coordinator={coordinator!r}: expected host:port (port 1-65535) or auto")
        if n is None or i is None:
            missing = "num_processes" if n is None else "process_id"
            env = DISTRIBUTED_ENV[missing]
            raise ValueError(f"coordinator={coordinator!r} needs {missing} (its flag or {env})")
    if n is not None and n < 1:
        raise ValueError(f"num_processes={n}: allowed an integer >= 1")
    if i is not None and not (0 <= i < (n or i + 1)):
        raise ValueError(f"process_id={i}: allowed 0 <= process_id < num_processes={n}")
    import jax

    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=None if coordinator == "auto" else coordinator,
        num_processes=n,
        process_id=i,
        heartbeat_timeout_seconds=int(heartbeat_timeout_s),
    )
    # Bring gloo's connections up now, while the processes are in step (initialize returns when all
    # have joined): gloo sets them up at the first collective and gives up after 30 s, and a
    # command's first collective otherwise comes after each process compiled its own program
    # (measured here: a 2-process sweep failed there with "Gloo context initialization failed:
    # DEADLINE_EXCEEDED" when one process compiled slower). Later programs reuse them.
    from jax.experimental import multihost_utils

    multihost_utils.sync_global_devices("salamander_mjx: collectives up")
    return jax.process_index()


def is_writer() -> bool:
    """Whether this process writes the run's files, logs and figures: process 0 (the only one
    without `setup_distributed`)."""
    import jax

    return jax.process_index() == 0


def default_cache_dir() -> str:
    """The persistent compilation cache's folder: SALAMANDER_JAX_CACHE, else
    ~/.cache/salamander_mjx/jax."""
    home = pathlib.Path.home() / ".cache" / "salamander_mjx" / "jax"
    return os.environ.get("SALAMANDER_JAX_CACHE", str(home))


def enable_compilation_cache(cache_dir: str | None = None) -> str:
    """JAX's persistent compilation cache in `cache_dir` (default: `default_cache_dir()`): every
    program that takes >= 0.5 s to compile is written there and loaded by later processes.
    Returns the folder.

    The cache is relocatable: JAX by default also points XLA's GPU autotuning cache into the cache
    folder (`jax_persistent_cache_enable_xla_caches`), and that path is part of every program's
    cache key, so a cache copied or moved to another folder missed every program (measured here:
    a suite run on a copy of a full cache recompiled all its MJX programs). This project runs on
    the CPU, where that autotuning cache does nothing; it is switched off, and the key then
    depends on the program, JAX/XLA and the machine only (tests/test_config.py)."""
    import jax

    cache = cache_dir or default_cache_dir()
    pathlib.Path(cache).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_persistent_cache_enable_xla_caches", "none")
    return cache


def setup_jax(cache_dir: str | None = None) -> None:
    """Enable JAX's persistent compilation cache (`enable_compilation_cache`; default
    ~/.cache/salamander_mjx/jax) and, when the test suite asks for it, its compile census."""
    enable_compilation_cache(cache_dir)
    census = os.environ.get("SALAMANDER_COMPILE_CENSUS")
    if census:  # the test suite's compile census (tests/conftest.py) counts this process too
        record_compiles_at_exit(census, os.environ.get("SALAMANDER_COMPILE_CENSUS_TAG", "-"))


# JAX's monitoring events (jax/_src/dispatch.py, compiler.py, compilation_cache.py, jax 0.9.2).
_TRACE = "/jax/core/compile/jaxpr_trace_duration"
_LOWER = "/jax/core/compile/jaxpr_to_mlir_module_duration"
_BACKEND = "/jax/core/compile/backend_compile_duration"  # XLA compile, or a persistent-cache load
_HIT = "/jax/compilation_cache/cache_hits"
_MISS = "/jax/compilation_cache/cache_misses"  # a compiled program written to the persistent cache
CENSUS_FIELDS = ("compiles", "compile_s", "big", "cache_hits", "cache_writes", "load_s", "trace_s", "lower_s")
BIG_PROGRAM_S = 5.0  # a compile at least this long is counted as a "big" program (an MJX step is ~30 s)
_installed: "CompileCensus | None" = None  # the census counting this process, if any


class CompileCensus:
    """Counts XLA programs compiled in this process, from JAX's monitoring events, by a tag (the tests
    use the test file): per tag `compiles` (programs XLA compiled), `compile_s` (their seconds),
    `big` (compiles >= BIG_PROGRAM_S), `cache_hits` / `load_s` (programs loaded from the persistent
    cache, and the seconds that took), `cache_writes` (compiled programs written to it), `trace_s`
    and `lower_s` (seconds tracing jaxprs and lowering them to MLIR).

    A persistent-cache hit and its load are one backend-compile event preceded by a cache-hit event;
    every other backend-compile event is a real XLA compile."""

    def __init__(self, tag: str = "-"):
        self.tag = tag
        self.counts: dict[str, dict[str, float]] = {}
        self._hit_pending = False
        self._installed = False

    def row(self, tag: str | None = None) -> dict[str, float]:
        return self.counts.setdefault(tag or self.tag, dict.fromkeys(CENSUS_FIELDS, 0))

    def _event(self, event: str, **_kw) -> None:
        if event == _HIT:
            self._hit_pending = True
            self.row()["cache_hits"] += 1
        elif event == _MISS:
            self.row()["cache_writes"] += 1

    def _duration(self, event: str, secs: float, **_kw) -> None:
        r = self.row()
        if event == _BACKEND:
            if self._hit_pending:
                r["load_s"] += secs
                self._hit_pending = False
            else:
                r["compiles"] += 1
                r["compile_s"] += secs
                r["big"] += secs >= BIG_PROGRAM_S
        elif event == _TRACE:
            r["trace_s"] += secs
        elif event == _LOWER:
            r["lower_s"] += secs

    def install(self) -> "CompileCensus":
        """Register the listeners with jax.monitoring (once)."""
        global _installed
        if not self._installed:
            from jax import monitoring

            monitoring.register_event_listener(self._event)
            monitoring.register_event_duration_secs_listener(self._duration)
            self._installed = True
            _installed = _installed or self
        return self


def record_compiles_at_exit(path: str, tag: str) -> CompileCensus:
    """Count this process's compiles (CompileCensus) and append them as one JSON line
    {"tag", "pid", **counts} to `path` when the process exits normally (a SIGKILL or os._exit
    records nothing). The test suite's compile census sets SALAMANDER_COMPILE_CENSUS and
    SALAMANDER_COMPILE_CENSUS_TAG for the commands it runs; setup_jax reads them."""
    import atexit
    import json

    if _installed is not None:  # already counted (a command's main() called inside the test process)
        return _installed
    census = CompileCensus(tag).install()

    def _write():
        rows = [{"tag": t, "pid": os.getpid(), **c} for t, c in census.counts.items() if any(c.values())]
        if rows:
            with open(path, "a") as f:
                f.write("".join(json.dumps(r) + "\n" for r in rows))

    atexit.register(_write)
    return census
