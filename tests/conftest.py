"""Test settings: CPU, persistent compilation cache, shared small envs (compiled once)."""

import os
import pathlib
import subprocess
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering (tests/test_reproduce.py); before mujoco

import jax  # noqa: E402
import pytest  # noqa: E402

_CACHE = os.environ.get(
    "SALAMANDER_JAX_CACHE", str(pathlib.Path.home() / ".cache" / "salamander_mjx" / "jax")
)
pathlib.Path(_CACHE).mkdir(parents=True, exist_ok=True)
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

import salamander_mjx as sm  # noqa: E402

SMALL = [
    "sim.ctrl_dt=0.02",
    "task.reset_phase_noise=0",
    "task.reset_limb_jitter=0",
]  # 4 substeps per env step; one deterministic start


@pytest.fixture(scope="session")
def small_cfg():
    return sm.load_config("default", SMALL)


@pytest.fixture(scope="session")
def small_env(small_cfg):
    return sm.make_env(small_cfg)


@pytest.fixture(scope="session")
def batched_step(small_env):
    """jit(vmap(env.step)) of the small env, shared by the env tests (one compile)."""
    return jax.jit(jax.vmap(small_env.step))


@pytest.fixture(scope="session")
def batched_reset(small_env):
    return jax.jit(jax.vmap(small_env.reset))


ROOT = pathlib.Path(__file__).resolve().parent.parent


def run_command(module: str, *args, timeout: int = 600) -> subprocess.CompletedProcess:
    """`python -m <module> <args>` in a fresh process from the repository root, on one CPU device,
    output captured (the command tests' way of running a command as a user does)."""
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=dict(os.environ, SALAMANDER_CPU_DEVICES="1"),
    )


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    """`python -m experiments.train --config smoke` (seed 0, one CPU device) in a fresh process, once
    per session: the finished run directory, shared read-only by the command tests (test_train_cli,
    test_reproduce); a test that changes a run copies it first."""
    run = tmp_path_factory.mktemp("smoke_run") / "run"
    p = run_command("experiments.train", "--config", "smoke", "--out", run)
    assert p.returncode == 0, p.stderr[-3000:]
    return run


def _memory_mappings() -> tuple[int, int] | None:
    """(mappings of this process, the kernel's limit vm.max_map_count), or None off Linux."""
    try:
        with open("/proc/self/maps") as f:
            n = sum(1 for _ in f)
        with open("/proc/sys/vm/max_map_count") as f:
            return n, int(f.read())
    except (OSError, ValueError):
        return None


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_code():
    """After a test module, drop every compiled executable once this process holds more than a
    quarter of the kernel's limit on memory mappings (always, where that cannot be read). Each
    executable keeps its machine code in mappings of its own, and one pytest process that loaded the
    whole suite's executables ran into vm.max_map_count (65530): XLA then failed to map the next one
    ("LLVM compilation error: Cannot allocate memory") and the process died in
    test_train_cli.py::test_chunk_compiles_once_across_calls (CI, 2026-12-16). Session fixtures keep
    their functions and reload their code from the persistent cache when next used."""
    yield
    m = _memory_mappings()
    if m is None or m[0] > m[1] // 4:
        import gc

        jax.clear_caches()
        gc.collect()
