"""Test settings: CPU, persistent compilation cache, shared small envs (compiled once)."""

import json
import os
import pathlib
import subprocess
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering (tests/test_reproduce.py); before mujoco

import jax  # noqa: E402
import pytest  # noqa: E402

import salamander_mjx as sm  # noqa: E402
from salamander_mjx.runtime import CENSUS_FIELDS, CompileCensus, enable_compilation_cache  # noqa: E402

enable_compilation_cache()  # the commands' cache and settings (SALAMANDER_JAX_CACHE)

SMALL = [
    "sim.backend=mjx",  # the env tests run the MJX reference (the C backend: tests/test_c_backend.py)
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


@pytest.fixture
def cli(monkeypatch, capsys):
    """cli("experiments.train", *args): a command's `main([...])` called in this process, as a
    `subprocess.CompletedProcess` (returncode, stdout, stderr) like `run_command`'s. For the checks
    that a command refuses bad arguments or config before it computes anything: no new process
    pays imports, tracing and compiling to print one line. A SystemExit is its exit status (a
    message as its code is printed to stderr with status 1, as Python does). One CPU device, as in
    `run_command` (the command's set_cpu_devices then leaves XLA_FLAGS alone)."""
    import importlib

    monkeypatch.setenv("SALAMANDER_CPU_DEVICES", "1")

    def call(module: str, *args) -> subprocess.CompletedProcess:
        argv = [str(a) for a in args]
        capsys.readouterr()  # drop what was printed before
        try:
            code = importlib.import_module(module).main(argv)
        except SystemExit as e:
            code = e.code
            if isinstance(code, str):
                print(code, file=sys.stderr)
                code = 1
        out = capsys.readouterr()
        return subprocess.CompletedProcess([module, *argv], 0 if code is None else code, out.out, out.err)

    return call


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    """`python -m experiments.train --config smoke` (seed 0, one CPU device) in a fresh process, once
    per test session, shared by the xdist workers: the first worker that needs it trains it under a
    file lock in the session's common base temp; the others wait on the lock and reuse it (or report
    the same failure). The finished run directory is read-only for the command tests
    (test_train_cli, test_reproduce, test_compare); a test that changes a run copies it first."""
    import fcntl

    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # <session temp>/popen-gwN -> shared by every worker of this session
    root = base / "smoke_run"
    root.mkdir(exist_ok=True)
    run, failed = root / "run", root / "failed.txt"
    with open(root / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes (or the process dies)
        if not (run / "eval.json").is_file() and not failed.is_file():
            # a hang guard, not a speed check (600 s ran out on a host shared with another test run)
            p = run_command("experiments.train", "--config", "smoke", "--out", run, timeout=1800)
            if p.returncode != 0:
                failed.write_text(f"exit {p.returncode}\n{p.stderr[-3000:]}")
    assert not failed.is_file(), failed.read_text()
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


# ---- compile census: XLA programs per test file, printed at the end of the run like --durations ----
# In-process compiles are counted by JAX's monitoring events (salamander_mjx.runtime.CompileCensus);
# the commands and notebook kernels the tests start count their own (runtime.setup_jax reads
# SALAMANDER_COMPILE_CENSUS) and append a JSON line to a file the controller reads at the end.
# Under xdist each worker sends its table to the controller (workeroutput).
_CENSUS = CompileCensus("(collection)").install()


def pytest_configure(config):
    if not hasattr(config, "workerinput"):  # the controller (or a run without xdist) owns the file
        import tempfile

        fd, path = tempfile.mkstemp(prefix="salamander-census-", suffix=".jsonl")
        os.close(fd)
        os.environ["SALAMANDER_COMPILE_CENSUS"] = path  # inherited by xdist workers and commands
        config._census_file = path
    config._census_workers = []


# The order the test files are handed to the xdist workers (pyproject: --dist loadfile
# --no-loadscope-reorder), longest first so that neither worker is left with a long file at the end;
# files not named keep their place after these. Measured by the census and --durations on a cold run.
FILE_ORDER = (
    "test_train_cli.py",  # the critical path: trains the session's smoke run, kills and resumes it
    "test_grad.py",  # the other worker starts on the heaviest independent programs
    "test_checkpoint.py",  # light: xdist hands each worker two files at once; this is the first's second
    "test_ddpg_train.py",
    "test_env.py",
    "test_start.py",
    "test_c_backend.py",
    "test_sweep.py",
    "test_sharding.py",
    "test_mud_gait_search.py",
    "test_contact.py",
    "test_servo_audit.py",
    "test_brax.py",
    "test_mjx_vs_c.py",
    "test_ddpg_learns.py",
    "test_evaluate.py",  # after the smoke run: its evaluation programs are in the persistent cache
    "test_notebooks.py",  # after test_sweep and the smoke run, whose programs its kernels load
    "test_reproduce.py",
)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(FILE_ORDER)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))  # stable: within a file as written


def pytest_runtest_setup(item):
    _CENSUS.tag = item.nodeid.split("::")[0]
    os.environ["SALAMANDER_COMPILE_CENSUS_TAG"] = _CENSUS.tag


def pytest_sessionfinish(session):
    if hasattr(session.config, "workeroutput"):
        session.config.workeroutput["compile_census"] = json.dumps(_CENSUS.counts)


def pytest_testnodedown(node, error):
    out = getattr(node, "workeroutput", None) or {}
    if "compile_census" in out:
        node.config._census_workers.append(json.loads(out["compile_census"]))


def _census_table(config) -> dict[str, dict[str, float]]:
    table: dict[str, dict[str, float]] = {}

    def add(tag, counts, sub):
        row = table.setdefault(tag, dict.fromkeys((*CENSUS_FIELDS, "procs"), 0))
        for k in CENSUS_FIELDS:
            row[k] += counts.get(k, 0)
        row["procs"] += sub

    for counts in [_CENSUS.counts, *config._census_workers]:
        for tag, c in counts.items():
            add(tag, c, 0)
    path = getattr(config, "_census_file", None)
    if path and os.path.exists(path):
        with open(path) as f:
            for line in f:
                r = json.loads(line)
                add(r["tag"], r, 1)
        os.unlink(path)
    return {t: r for t, r in table.items() if any(r.values())}


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if hasattr(config, "workerinput"):
        return
    table = _census_table(config)
    if not table:
        return
    tr = terminalreporter
    tr.write_sep("=", "compile census (XLA programs per test file, in-process + commands/kernels)")
    head = f"{'file':<34}{'programs':>9}{'>=5s':>6}{'compile_s':>10}{'hits':>6}{'load_s':>7}"
    head += f"{'trace_s':>8}{'lower_s':>8}{'procs':>6}"
    tr.write_line(head)
    tot = dict.fromkeys((*CENSUS_FIELDS, "procs"), 0)
    for tag, r in sorted(table.items(), key=lambda kv: -kv[1]["compile_s"]):
        for k in tot:
            tot[k] += r[k]
        tr.write_line(_census_line(tag, r))
    tr.write_line(_census_line("total", tot))


def _census_line(tag, r):
    return (
        f"{tag[-34:]:<34}{int(r['compiles']):>9}{int(r['big']):>6}{r['compile_s']:>10.1f}"
        f"{int(r['cache_hits']):>6}{r['load_s']:>7.1f}{r['trace_s']:>8.1f}{r['lower_s']:>8.1f}"
        f"{int(r['procs']):>6}"
    )
