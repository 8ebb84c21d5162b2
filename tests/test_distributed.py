"""Several processes, one program (JAX's distributed runtime, docs/scale-out.md): the launch flags'
errors in this process; a sweep and a run's evaluation over 2 processes x 1 CPU device against
1 process x 2 devices (slow: each process compiles the rollout)."""

import csv
import io
import json
import math
import os
import socket
import subprocess
import sys

import pytest

from tests.conftest import ROOT


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _launch(module: str, *args, processes: int = 2, timeout: int = 900) -> list[subprocess.CompletedProcess]:
    """`python -m module args` as `processes` processes of one run on localhost (1 CPU device each),
    coordinated by process 0; returns their completed processes in process order."""
    port = _free_port()
    procs = []
    for i in range(processes):
        env = dict(
            os.environ,
            SALAMANDER_CPU_DEVICES="1",
            SALAMANDER_COORDINATOR=f"127.0.0.1:{port}",
            SALAMANDER_NUM_PROCESSES=str(processes),
            SALAMANDER_PROCESS_ID=str(i),
        )
        cmd = [sys.executable, "-m", module, *map(str, args)]
        pipe = subprocess.PIPE
        procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=pipe, stderr=pipe, text=True))
    out = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=timeout)
        out.append(subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr))
    return out


def _one_process(module: str, *args, devices: int = 2, timeout: int = 900) -> subprocess.CompletedProcess:
    env = dict(os.environ, SALAMANDER_CPU_DEVICES=str(devices))
    for k in ("SALAMANDER_COORDINATOR", "SALAMANDER_NUM_PROCESSES", "SALAMANDER_PROCESS_ID"):
        env.pop(k, None)
    cmd = [sys.executable, "-m", module, *map(str, args)]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--coordinator", "localhost"], "coordinator='localhost': expected host:port or auto"),
        (["--coordinator", "127.0.0.1:1", "--num-processes", "2"], "needs process_id"),
        (["--coordinator", "127.0.0.1:1", "--process-id", "0"], "needs num_processes"),
        (["--coordinator", "127.0.0.1:1", "--num-processes", "2", "--process-id", "2"], "process_id=2: "),
        (["--coordinator", "127.0.0.1:1", "--num-processes", "0", "--process-id", "0"], "num_processes=0"),
    ],
)
def test_bad_launch_flags_get_one_line_naming_the_setting(cli, monkeypatch, flags, message):
    """A wrong launch setting is refused before anything joins or computes: one `error:` line that
    names the setting, its value and what is allowed."""
    for k in ("SALAMANDER_COORDINATOR", "SALAMANDER_NUM_PROCESSES", "SALAMANDER_PROCESS_ID"):
        monkeypatch.delenv(k, raising=False)
    p = cli("experiments.sweep", "--duration", "0.1", "--out", "/nonexistent/never", *flags)
    assert p.returncode == 2 and message in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_without_a_coordinator_one_process_is_nothing_to_set_up(monkeypatch):
    from salamander_mjx import runtime

    for k in runtime.DISTRIBUTED_ENV.values():
        monkeypatch.delenv(k, raising=False)
    assert runtime.setup_distributed() == 0 and runtime.is_writer()


@pytest.mark.slow  # two processes each compile the rollout (~2 min each on 2 shared cores)
def test_sweep_over_two_processes_gives_the_one_process_rows(tmp_path):
    """A sweep over 2 processes x 1 device writes (process 0 only) the rows of 1 process x 2 devices,
    bitwise: the same program on the same grid, sharded the same way over 2 devices; the grid is
    in mud from the start, at two frictions and two mud critical speeds (4 envs, 2 per device)."""
    grid = ["grid.mud_friction=0.3,1.2", "grid.mud_start=-1000", "terrain.mud_end=1000",
            "grid.mud_critical_speed=0.3,0.55"]
    two = _launch("experiments.sweep", "--duration", "2", "--out", tmp_path / "two", *grid)
    for i, p in enumerate(two):
        assert p.returncode == 0, f"process {i}: {p.stderr[-3000:]}"
    assert "wrote" in two[0].stdout and "wrote" not in two[1].stdout  # process 0 writes and prints
    one = _one_process("experiments.sweep", "--duration", "2", "--out", tmp_path / "one", *grid)
    assert one.returncode == 0, one.stderr[-3000:]
    rows_two = (tmp_path / "two" / "sweep.csv").read_text()
    assert rows_two == (tmp_path / "one" / "sweep.csv").read_text()
    rows = list(csv.DictReader(io.StringIO(rows_two)))
    assert len(rows) == 4 and all(math.isfinite(float(r["mean_speed_mud"])) for r in rows)  # in mud
    assert len({r["progress"] for r in rows}) > 1  # the grid's points differ


@pytest.mark.slow  # two processes each compile the evaluation rollout
def test_evaluation_over_two_processes_gives_the_one_process_outcomes(smoke_run, tmp_path):
    """`experiments.evaluate` of the session's smoke run over 2 processes x 1 device: the same
    reeval.json figures (every policy's outcomes and parameters) as 1 process x 2 devices."""
    two = _launch("experiments.evaluate", smoke_run, "--out", tmp_path / "two.json")
    for i, p in enumerate(two):
        assert p.returncode == 0, f"process {i}: {p.stderr[-3000:]}"
    one = _one_process("experiments.evaluate", smoke_run, "--out", tmp_path / "one.json")
    assert one.returncode == 0, one.stderr[-3000:]
    a = json.loads((tmp_path / "two.json").read_text())
    b = json.loads((tmp_path / "one.json").read_text())
    assert a["policies"] == b["policies"] and a["success_rate"] == b["success_rate"]
