"""experiments.reproduce --quick end to end (the whole report pipeline at toy size), stage reuse,
bad input, and one headless rendered frame."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import salamander_mjx as sm
from experiments import reproduce
from salamander_mjx import render

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _reproduce(*args, timeout=1800):  # a hang guard (15 min ran out on a host shared with another test run)
    env = dict(os.environ, SALAMANDER_CPU_DEVICES="1")
    return subprocess.run(
        [sys.executable, "-m", "experiments.reproduce", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=env,
    )


@pytest.fixture(scope="module")
def quick(tmp_path_factory, smoke_run):
    """--quick with two seeds: seed 0 is the session's smoke run (reused, as a finished seed is),
    seed 1 is trained here."""
    import shutil

    root = tmp_path_factory.mktemp("reproduce")
    out, runs = root / "docs", root / "runs"
    shutil.copytree(smoke_run, runs / "seed-0")
    p = _reproduce("--quick", "--seeds", "0,1", "--out", str(out), "--runs", str(runs))
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    assert "seed 0: finished run" in p.stdout and "seed 1: training" in p.stdout
    return out, runs, p


@pytest.mark.slow
def test_quick_writes_every_item(quick):
    """Slow (the whole report pipeline: a second seed trained, 5 gaits x 2 terrains evaluated, traces,
    rendering); the default run covers its parts: test_train_cli (the smoke run's evaluation beside
    the fixed gaits), test_evaluate (paired evaluation, traces), test_render_one_frame_shows_robot_and_mud,
    test_refuses_runs_of_another_config and the held-out checks below."""
    out, runs, p = quick
    res = json.loads((out / "results" / "results.json").read_text())
    assert res["seeds"] == [0, 1] and all((runs / f"seed-{s}" / "eval.json").is_file() for s in (0, 1))
    names = [r["name"] for r in res["course"]]
    assert names == ["paper_ground", "paper_mud", "paper_switch", "best_switch", "policy"]
    pol = res["course"][-1]
    assert pol["episodes"] == 2 * 4 and len(pol["per_seed_success"]) == 2  # each seed on the 4 starts
    assert all(r["episodes"] == 4 for r in res["course"][:-1])
    assert len(res["table1"]) == 26 and {r["name"] for r in res["table1"]} == set(sm.cpg.PARAM_NAMES)
    (h,) = res["heldout"]
    assert (h["name"], h["value"]) == ("mud_friction", 0.6)
    assert h["rows"][-1]["episodes"] == 4  # the seeds pool to --episodes (2 each, own starts)
    md = (out / "results.md").read_text()
    items = ("Table 1 side by side", "Fig. 9-11", "Fig. 12-13", "Fig. 14", "Held-out", "mud_friction = 0.6")
    for item in items:
        assert item in md, item
    figs = ["training.png", "outcomes.png", "joints.png", "heldout_mud_friction.png"]
    if res["rendered"]:
        figs += ["strip_paper_ground.png", "strip_policy.png", "paper_ground.gif", "policy.gif"]
    for f in figs:
        path = out / "results" / f
        assert path.is_file() and path.stat().st_size > 1000, f
        assert f"results/{f}" in md, f
    assert (out / "results" / "table1.csv").read_text().count("\n") == 27


@pytest.mark.slow
def test_quick_rerun_reuses_every_stage(quick):
    """Slow (needs the --quick run); default run: test_checkpoint's stage reuse (rundir.Stages, which
    this command saves every stage with) and test_train_cli's reuse of a finished seed."""
    out, runs, _ = quick
    stages = sorted((out / "results" / "stages").glob("*.json"))
    before = {s.name: s.read_text() for s in stages}
    assert {"course.json", "heldout_mud_friction_0.6.json", "trace_policy.json"} <= set(before)
    p = _reproduce("--quick", "--seeds", "0,1", "--out", str(out), "--runs", str(runs), "--no-render")
    assert p.returncode == 0, p.stderr[-3000:]
    assert "reused" in p.stdout
    assert {s.name: s.read_text() for s in sorted((out / "results" / "stages").glob("*.json"))} == before


def test_refuses_runs_of_another_config(smoke_run, tmp_path, cli):
    """A finished seed whose config differs from the one asked for is refused before anything runs."""
    import shutil

    runs = tmp_path / "runs"
    shutil.copytree(smoke_run, runs / "seed-0")
    p = cli("experiments.reproduce", "--quick", "--seeds", "0,1", "--out", tmp_path / "o", "--runs", runs,
            "ddpg.tau=0.5")
    assert p.returncode == 2 and not (runs / "seed-1").exists()
    assert "ddpg.tau" in p.stderr and "config differs" in p.stderr


@pytest.mark.parametrize(
    "spec, msg",
    [("mud_friction", "expected name=v1,v2"), ("mud_friction=a", "must be numbers"), ("x=", "no values")],
)
def test_parse_heldout_errors(spec, msg):
    with pytest.raises(ValueError, match=msg):
        reproduce.parse_heldout(spec)


def test_heldout_value_checked_before_anything_runs(tmp_path, cli):
    p = cli("experiments.reproduce", "--quick", "--out", tmp_path, "--heldout", "mud_friction=9")
    assert p.returncode == 2
    assert "mud_friction" in p.stderr and "9" in p.stderr
    assert not (tmp_path / "results").exists()


def test_render_one_frame_shows_robot_and_mud(small_cfg):
    reason = render.available()
    if reason is not None:  # CI installs EGL (.ci/run) and requires it; elsewhere say what is missing
        if os.environ.get("SALAMANDER_REQUIRE_GL"):
            pytest.fail(f"headless rendering is required here (SALAMANDER_REQUIRE_GL): {reason}")
        pytest.skip(reason)
    cfg = sm.load_config("default", ["terrain.mud_start=0.3"])
    m = render.render_model(cfg)
    assert m.nq == sm.make_env(small_cfg).mj_model.nq  # same qpos layout as the simulated model
    q = m.qpos0[None]
    img = render.frames(cfg, q, [0], 48, 64)[0]
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    r, g, b = (img[..., k].astype(float) for k in range(3))
    green = (g > r + 20) & (g > b + 10)  # the robot's links (rgba 0.25 0.45 0.3)
    brown = (r > b + 30) & (r > g + 5)  # the mud (rgba 0.45 0.3 0.15)
    assert green.mean() > 0.005, "robot not visible"
    assert brown.mean() > 0.02, "mud not visible"
    with pytest.raises(ValueError, match="qpos must be"):
        render.frames(cfg, q[:, :5], [0])


def test_reproduce_sets_headless_gl_before_mujoco_is_imported():
    """The command picks EGL before its own imports load mujoco: run without MUJOCO_GL in the
    environment, its renderer works wherever one made with MUJOCO_GL=egl from the start does (the
    rendered figures were skipped when the setting came after `experiments._setup`'s import)."""
    probe = "from salamander_mjx import render; print(render.available())"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    egl = {**env, "MUJOCO_GL": "egl"}
    ref = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, env=egl)
    if ref.returncode != 0 or ref.stdout.strip().splitlines()[-1:] != ["None"]:
        pytest.skip(f"no headless EGL here: {(ref.stdout + ref.stderr).strip()[-300:]}")
    script = (
        "from experiments import reproduce\n"
        "try:\n    reproduce.main(['--episodes', '0'])\nexcept SystemExit:\n    pass\n" + probe
    )
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip().splitlines()[-1] == "None", p.stdout[-500:]
