"""experiments.compare --quick end to end (every learner's row from a real toy run), reuse of the
saved stages on a re-run, and bad input refused before anything trains."""

import json

import numpy as np
import pytest

import salamander_mjx as sm
from tests.conftest import run_command

LABELS = (
    "DDPG (ours)",
    "SAC (Brax)",
    "PPO (Brax)",
    "gradient adaptation (MJX)",
    "random drive search (baseline)",
    "best fixed switch",
    "PAPER_GROUND",
    "Table 1 switch",
)


@pytest.fixture(scope="module")
def compare_quick(tmp_path_factory, smoke_run):
    """`python -m experiments.compare --quick` once (one CPU device): DDPG seed 0 is the smoke run
    (reused, as a finished seed is); Brax's SAC and PPO (test_brax_agent_trains_on_the_registered_env)
    and the gradient method are trained by it. Returns (out, runs, completed process); read-only."""
    import shutil

    root = tmp_path_factory.mktemp("compare")
    out, runs = root / "docs", root / "runs"
    shutil.copytree(smoke_run, runs / "ddpg" / "seed-0")
    p = run_command("experiments.compare", "--quick", "--out", out, "--runs", runs, timeout=1800)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    return out, runs, p


def _compare(*args):
    return run_command("experiments.compare", *args, timeout=1500)


@pytest.mark.slow
def test_quick_writes_every_row(compare_quick):
    """Slow (trains SAC, PPO and the gradient method, evaluates every learner); the default run
    covers its parts: test_brax (Brax's wrappers on the env, the agents' budget settings),
    test_grad and test_adaptation (the gradient method's rollout gradient and settings), test_train_cli
    (the DDPG smoke run and its evaluation beside the fixed gaits), test_bad_input_is_refused_naming_it."""
    out, runs, p = compare_quick
    res = json.loads((out / "comparison" / "comparison.json").read_text())
    table = res["table"]
    assert [r["key"] for r in table] == [
        "ddpg",
        "sac",
        "ppo",
        "gradient",
        "drive_search",
        "best_switch",
        "paper_ground",
        "paper_switch",
    ]
    for r in table:
        assert 0.0 <= r["success"] <= 1.0 and np.isfinite(r["success_se"]) and r["episodes"] == 4, r
    for r in table[:5]:  # learners: a real budget spent, a curve with at least one point per seed
        assert r["env_steps"] > 0 and r["wall_s"] > 0 and len(r["per_seed_success"]) == 1, r
        assert all(c is not None for c in r["final_curve_success"]), r
    assert (
        table[1]["env_steps"] >= res["budget_env_steps"] and table[2]["env_steps"] >= res["budget_env_steps"]
    )
    for agent in ("sac", "ppo"):
        d = runs / agent / "seed-0"
        assert (d / "done.json").is_file() and list((d / "checkpoints").iterdir()), agent
    md = (out / "comparison.md").read_text()
    for label in LABELS:
        assert label in md, label
    for fig in ("curves.png", "success.png"):
        f = out / "comparison" / fig
        assert f.is_file() and f.stat().st_size > 10_000 and f"comparison/{fig}" in md, fig


@pytest.mark.slow
def test_rerun_reuses_every_run_and_stage(compare_quick):
    """The same command again trains and evaluates nothing: the same table, from the saved stages.
    Slow (needs the --quick run); default run: test_checkpoint's stage reuse (rundir.Stages)."""
    out, runs, _ = compare_quick
    before = json.loads((out / "comparison" / "comparison.json").read_text())
    p = _compare("--quick", "--out", str(out), "--runs", str(runs))
    assert p.returncode == 0, p.stderr[-3000:]
    after = json.loads((out / "comparison" / "comparison.json").read_text())
    assert after["table"] == before["table"] and after["stage_wall_s"] == before["stage_wall_s"]
    # the header says how long the training step took: nothing was left to train on the re-run
    assert after["train_wall_s"] < before["train_wall_s"] and after["train_wall_s"] < 30
    md = (out / "comparison.md").read_text()
    assert f"{after['train_wall_s'] / 60:.1f} min of it training the runs not found finished" in md


def test_bad_input_is_refused_naming_it(tmp_path, cli):
    p = cli("experiments.compare", "--quick", "--seeds", "0,x", "--out", tmp_path)
    assert p.returncode == 2 and "--seeds is '0,x'" in p.stderr, p.stderr[-500:]
    p = cli("experiments.compare", "--quick", "adapt.iterations=-1", "--out", tmp_path)
    assert p.returncode == 2 and "adapt.iterations=-1: out of range" in p.stderr, p.stderr[-500:]
    run = tmp_path / "runs" / "sac" / "seed-0"
    run.mkdir(parents=True)
    (run / "settings.json").write_text(json.dumps({"agent": "sac", "seed": 0, "brax": {"num_envs": 999}}))
    p = cli("experiments.compare", "--quick", "--out", tmp_path, "--runs", tmp_path / "runs")
    assert p.returncode != 0 and "num_envs=999" in p.stderr, p.stderr[-500:]


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["ppo", "sac"])
def test_brax_agent_trains_on_the_registered_env(agent, compare_quick):
    """Brax's own PPO and SAC trainers, unchanged, on `envs.get_environment("salamander")` for the
    smoke config's budget (run by experiments.compare --quick, `compare_quick`): the
    run finishes with finite parameters, its checkpoints hold the env steps of the budget, and the
    policy `brax_agents.policy` reads back from the last checkpoint acts as Brax's own final policy
    (on probe observations whose actions differ, so a policy ignoring its input would not pass).
    Slow (needs the --quick run); default run: test_brax (Brax's auto-reset wrapper on the env and
    the agents' settings)."""
    from salamander_mjx import brax_agents

    _, runs, _ = compare_quick
    run = runs / agent / "seed-0"
    done = json.loads((run / "done.json").read_text())
    assert done["params_finite"], done
    acts = np.asarray(done["probe_actions"])
    assert acts.shape == (8, sm.cpg.N_PARAMS) and np.abs(acts).max() <= 1.0
    assert acts.std(axis=0).max() > 1e-4 and done["checkpoint_policy_max_diff"] < 1e-6, done
    steps = [s for s, _ in brax_agents.checkpoints(run)]
    assert steps[-1] >= sm.load_config("smoke").train.total_env_steps and steps == sorted(set(steps))
    assert [p["env_steps"] for p in done["progress"]][1:] == steps  # a checkpoint at each curve point
