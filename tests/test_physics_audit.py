"""`python -m experiments.physics_audit`: bad variants are refused before anything runs; a tiny
audit writes one row per (variant, gait) with the outcome fractions summing to 1."""

import json

import pytest

from experiments import physics_audit


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--variants", "mjx:euler"], "'mjx:euler' is not BACKEND:INTEGRATOR:ITERATIONS"),
        (["--variants", "gpu:euler:2"], "sim.backend='gpu'"),
        (["--variants", "mjx:rk4:2"], "sim.integrator='rk4'"),
        (["--variants", "mjx:euler:0"], "sim.iterations"),
        (["--variants", "mjx:euler:2:fast"], "SIM_DT 'fast' is not a positive time"),
        (["--variants", "mjx:euler:2:0.5"], "sim.sim_dt"),
        (["--episodes", "0"], "--episodes is 0"),
        (["--perturbation", "0"], "--perturbation is 0.0"),
    ],
)
def test_bad_input_is_refused_naming_it(argv, needle, capsys, tmp_path):
    out = tmp_path / "audit.json"
    assert physics_audit.main([*argv, "--out", str(out)]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_tiny_audit_writes_a_row_per_variant_and_gait(capsys, tmp_path):
    """Slow (C-backend rollouts: host-callback programs are never persistently cached, ~14 compiled
    each run); the default run covers its parts: test_c_backend (the C backend against MJX, its
    batched and single-env steps), test_evaluate (paired evaluation and outcomes) and the argument
    checks above."""
    out = tmp_path / "audit.json"
    argv = ["--variants", "c:euler:2", "--episodes", "2", "--out", str(out),
            "sim.ctrl_dt=0.02", "task.episode_length_s=0.1"]
    assert physics_audit.main(argv) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["backend"], r["integrator"], r["iterations"], r["policy"]) for r in rows] == [
        ("c", "euler", 2, "best_switch"), ("c", "euler", 2, "paper_ground")]
    for r in rows:
        assert r["episodes"] == 2 and abs(sum(r["outcome"].values()) - 1.0) < 1e-6
        assert r["outcome"]["time_limit"] == 1.0  # 0.1 s: nobody reaches the target or leaves
    assert "| c | euler | 2 | best_switch |" in capsys.readouterr().out


@pytest.mark.slow
def test_perturbation_does_not_grow_under_the_default_integrator(tmp_path):
    """Slow (a 13-env MJX rollout of its own, ~1 min). Under Euler at 5 ms a 1e-6 rad change of one
    start angle stays at rounding level over 2 s of PAPER_GROUND (measured 2e-6 at 2 s; under
    implicitfast at 2 iterations it was ~1e-2 at 1 s: docs/performance.md), and the row says so."""
    out = tmp_path / "perturbation.json"
    assert physics_audit.main(["--perturbation", "2", "--variants", "mjx:euler:2", "--out", str(out)]) == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert row["integrator"] == "euler" and row["sim_dt_s"] == 0.005
    assert len(row["progress_all_m"]) == 13 and row["progress_m"] > 0.2  # it walked
    assert row["divergence_end"] < 1e-4 and row["progress_spread"] < 1e-4, row
