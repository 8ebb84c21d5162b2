"""Terrain kinds as data: `task.terrain_kinds` defines the one-hot, the terrain flag, and the
per-kind figures of evaluation, sweeps and the report; a third kind runs through all of them."""

import jax.numpy as jnp
import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import config as C
from salamander_mjx import cpg, env as env_lib, evaluation, policy, report, terrain

THREE = ["task.terrain_kinds=ground,mud,edge"]
# 5 s episodes of 0.1 s steps from the start line, mud from 0.8 m: the fore girdle (terrain_y)
# starts on firm ground, 0.4 m before the ground-to-mud ramp (0.8 +- 0.375 m), and walks into it.
COURSE = ["sim.ctrl_dt=0.1", "task.episode_length_s=5", "terrain.mud_start=0.8"]


def test_default_flag_is_the_mud_weight_threshold_bit_for_bit():
    """Kinds (ground, mud): the flag is s(y) > 0.5 as an int, as before kinds were data; with the
    edge kind listed, the ramps (0 < s < 1) read 2 and only the mud past them reads 1."""
    tp = terrain.TerrainParams.from_config(C.TerrainConfig())
    y = jnp.linspace(0.0, 7.0, 7001)
    s = terrain.mud_weight(tp, y)
    np.testing.assert_array_equal(terrain.terrain_kind(tp, y), (s > 0.5).astype(jnp.int32))
    k3 = np.asarray(terrain.terrain_kind(tp, y, ("ground", "mud", "edge")))
    s = np.asarray(s)
    np.testing.assert_array_equal(k3, np.where((s > 0) & (s < 1), 2, np.where(s > 0.5, 1, 0)))
    assert set(np.unique(k3)) == {0, 1, 2}


@pytest.mark.parametrize(
    "value, message",
    [
        ("ground,edge", "not allowed"),
        ("mud,ground", "not allowed"),
        ("ground,mud,sand", "unknown kind 'sand'"),
        ("ground,mud,edge,edge", "not allowed"),
    ],
)
def test_terrain_kinds_are_validated(value, message):
    pattern = rf"task.terrain_kinds='{value}'.*{message}.*allowed: 'ground,mud'"
    with pytest.raises(C.ConfigError, match=pattern):
        C.load_config("default", [f"task.terrain_kinds={value}"])


def test_a_third_kind_runs_through_evaluation_the_report_and_sweeps():
    """With kinds (ground, mud, edge), the observation's third slot marks the ramp; evaluation,
    the report's rows and sweeps give a figure for each kind; a 3-gait terrain switch acts with its
    edge gait there (so its mean parameters on the edge are that gait), Table 1's switch with its
    ground gait."""
    cfg = C.load_config("smoke", THREE + COURSE)
    env = sm.make_env(cfg)
    assert env.terrain_kinds == ("ground", "mud", "edge")
    edge_gait = policy.with_drive(cpg.PAPER_GROUND, 2.5)
    three = policy.by_terrain(cpg.PAPER_GROUND, cpg.PAPER_MUD, "three", more=[edge_gait])
    n = 2
    paper_switch, ours = evaluation.evaluate(cfg, [policy.load("paper_switch"), three], n)
    for ev in (paper_switch, ours):
        assert {"mean_params_edge", "speed_edge", "mean_params_ground", "speed_ground"} <= set(ev)
        assert np.isfinite(ev["mean_params_edge"]).all() and np.isfinite(ev["speed_edge"]).all()
    np.testing.assert_allclose(ours["mean_params_edge"], edge_gait, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ours["mean_params_ground"], cpg.PAPER_GROUND, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(paper_switch["mean_params_edge"], cpg.PAPER_GROUND, rtol=1e-5, atol=1e-6)

    row = report.row("three", [ours])
    assert row["speed_edge"] == pytest.approx(float(np.mean(ours["speed_edge"])))
    np.testing.assert_allclose(row["per_seed_params_edge"][0], edge_gait, rtol=1e-5, atol=1e-6)
    assert len(report.table1(row)) == cpg.N_PARAMS  # Table 1 stays ground vs mud

    df = sm.sweep(cfg, three, 5.0, mud_friction=np.array([1.0]))
    assert set(sm.sweeps.metrics(env.terrain_kinds)) <= set(df.columns)
    assert df["time_in_edge"].iloc[0] > 0
    assert df["edge_drive"].iloc[0] == pytest.approx(2.5, abs=1e-5)


def test_the_observation_marks_the_third_kind_in_its_third_slot():
    cfg = C.load_config("default", THREE)
    obs = env_lib.make_observation(jnp.int32(2), jnp.zeros(2), jnp.zeros(2))
    np.testing.assert_array_equal(obs[:3], [0.0, 0.0, 1.0])
    assert int(env_lib.terrain_slot(obs)) == 2 and not bool(env_lib.in_mud(obs))
    assert C.terrain_kinds(cfg)[2] == "edge"


def test_by_terrain_refuses_more_gaits_than_slots():
    with pytest.raises(ValueError, match="at most 3"):
        policy.by_terrain(cpg.PAPER_GROUND, cpg.PAPER_MUD, more=[cpg.PAPER_GROUND, cpg.PAPER_MUD])
