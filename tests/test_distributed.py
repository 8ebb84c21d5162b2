"""Several processes, one program (JAX's distributed runtime, docs/scale-out.md): the launch flags'
errors in this process; a sweep, a run's evaluation and a smoke training over 2 processes x 1 CPU
device against 1 process x 2 devices, and a training whose other process dies (slow: each process
compiles the rollout)."""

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


def _launch(
    module: str, *args, processes: int = 2, timeout: int = 900, env_of: dict | None = None
) -> list[subprocess.CompletedProcess]:
    """`python -m module args` as `processes` processes of one run on localhost (1 CPU device each),
    coordinated by process 0 (`env_of`: {process: extra environment}); returns their completed
    processes in process order."""
    port = _free_port()
    procs = []
    for i in range(processes):
        env = dict(
            os.environ,
            **(env_of or {}).get(i, {}),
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
        (["--coordinator", "localhost"], "coordinator='localhost': expected host:port (port 1-65535)"),
        (["--coordinator", "127.0.0.1:1237a", "--num-processes", "2", "--process-id", "0"],
         "coordinator='127.0.0.1:1237a': expected host:port (port 1-65535)"),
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
    grid = ["sim.backend=mjx",  # over processes: MJX (the C backend refuses several processes)
            "grid.mud_friction=0.3,1.2", "grid.mud_start=-1000", "terrain.mud_end=1000",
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


_TIMING = ("wall_s", "elapsed_s", "env_steps_per_s", "curve_s")


def _rows(run) -> list[dict]:
    """metrics.jsonl without the wall-clock columns."""
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(x).items() if k not in _TIMING} for x in lines if x.strip()]


@pytest.mark.slow  # three trainings: 2 x 2 processes (killed, resumed), 1 process x 2 devices
def test_training_over_two_processes_resumes_after_both_die_and_equals_one_process(tmp_path):
    """A smoke training over 2 processes x 1 device whose processes both die (SIGKILL after chunk 3;
    the checkpoint of chunk 2 saved), resumed over 2 processes: one run directory, written by
    process 0, whose every metrics row (the first batched step's included), episodes, final
    checkpoint and eval.json equal those of 1 process x 2 devices bitwise. The same global program
    on the same 2 devices: the env batch and the minibatch are sharded over them, the replay and
    the networks replicated (docs/scale-out.md)."""
    run = tmp_path / "two"
    fault = {"SALAMANDER_FAULT_AFTER_CHUNK": "3"}
    died = _launch("experiments.train", "--config", "smoke", "--out", run, "--no-progress",
                   env_of={0: fault, 1: fault})
    assert all(p.returncode == -9 for p in died), [p.stderr[-2000:] for p in died]
    assert (run / "checkpoints" / "LATEST").read_text().strip() == "ckpt_00000002"
    resumed = _launch("experiments.train", "--resume", run, "--no-progress")
    for i, p in enumerate(resumed):
        assert p.returncode == 0, f"process {i}: {p.stderr[-3000:]}"
    assert "resumed" in resumed[0].stdout and "eval:" in resumed[0].stdout
    # process 1 computes, writes and logs nothing (gloo's own C++ line about its peers aside)
    assert [x for x in resumed[1].stdout.splitlines() if x.strip() and not x.startswith("[Gloo]")] == []
    one = _one_process("experiments.train", "--config", "smoke", "--out", tmp_path / "one", "--no-progress")
    assert one.returncode == 0, one.stderr[-3000:]
    assert _rows(run) == _rows(tmp_path / "one") and len(_rows(run)) == 6
    for name in ("episodes.json", "pretrain_loss.json"):
        assert (run / name).read_text() == (tmp_path / "one" / name).read_text()
    a, b = (json.loads((d / "eval.json").read_text()) for d in (run, tmp_path / "one"))
    assert a["policies"] == b["policies"] and a["success_rate"] == b["success_rate"]
    import numpy as np

    ca, cb = (np.load(d / "checkpoints" / "ckpt_00000006.npz") for d in (run, tmp_path / "one"))
    assert sorted(ca.files) == sorted(cb.files)
    assert all(np.array_equal(ca[k], cb[k]) for k in ca.files)


@pytest.mark.slow  # one two-process training, cut short
def test_a_training_whose_other_process_dies_ends_with_one_line_and_keeps_its_checkpoint(tmp_path):
    """Process 1 of a 2-process smoke training dies (SIGKILL after chunk 3); process 0 fails its
    next collective and ends with exit 1 and one `error:` line naming the cause and the intact
    checkpoint (chunk 2), without waiting for the runtime's heartbeat timeout and its abort."""
    run = tmp_path / "run"
    p0, p1 = _launch("experiments.train", "--config", "smoke", "--out", run, "--no-progress",
                     env_of={1: {"SALAMANDER_FAULT_AFTER_CHUNK": "3"}})
    assert p1.returncode == -9, p1.stderr[-2000:]
    errors = [x for x in p0.stderr.splitlines() if x.startswith("error:")]
    assert p0.returncode == 1 and len(errors) == 1, p0.stderr[-3000:]
    assert "process 0 of 2: another process of this run stopped" in errors[0]
    assert "ckpt_00000002.npz intact; resume with --resume" in errors[0]
    assert "Check failure stack trace" not in p0.stderr  # not the runtime's abort
    assert (run / "checkpoints" / "LATEST").read_text().strip() == "ckpt_00000002"
    from salamander_mjx import checkpoint

    assert checkpoint.latest(run / "checkpoints").name == "ckpt_00000002.npz"


@pytest.mark.slow
def test_reproduce_over_two_processes_gives_the_one_process_results(smoke_run, tmp_path):
    """`experiments.reproduce --quick` on a finished seed (the session's smoke run, copied): its
    evaluation stages over 2 processes x 1 device give the tables of 1 process x 2 devices; only
    process 0 writes and prints."""
    import json
    import shutil

    res = {}
    for name in ("one", "two"):
        runs = tmp_path / name / "runs"
        shutil.copytree(smoke_run, runs / "seed-0")
        args = ("--quick", "--seeds", "0", "--no-render", "--out", tmp_path / name / "docs", "--runs", runs)
        done = [_one_process("experiments.reproduce", *args)] if name == "one" else _launch(
            "experiments.reproduce", *args
        )
        for p in done:
            assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
        res[name] = json.loads((tmp_path / name / "docs" / "results" / "results.json").read_text())
        if name == "two":
            assert "wrote" in done[0].stdout and "wrote" not in done[1].stdout
    for key in ("course", "table1", "heldout"):
        assert res["two"][key] == res["one"][key], key
