"""sm.sweep: values against sm.open_loop, chunking, the policy path, bad input before compiling."""

import subprocess
import sys
import time

import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import cpg
from salamander_mjx.learners.ddpg import networks

DUR = 0.4  # [s] 20 control steps of the small config


@pytest.fixture(scope="module")
def grid_df(small_cfg):
    return sm.sweep(small_cfg, "paper_ground", DUR, mud_friction=[0.2, 0.9], mud_start=[-1.0, 5.0])


def test_one_row_per_point_and_columns(grid_df):
    assert len(grid_df) == 4
    assert list(grid_df["mud_friction"]) == pytest.approx([0.2, 0.2, 0.9, 0.9])
    assert list(grid_df["mud_start"]) == [-1.0, 5.0, -1.0, 5.0]
    for c in sm.sweeps.METRICS + tuple(f"mud_{p}" for p in cpg.PARAM_NAMES):
        assert c in grid_df.columns, c
    in_mud = grid_df["mud_start"] < 0
    assert grid_df.loc[in_mud, "mean_speed_ground"].isna().all()  # never on ground
    assert grid_df.loc[~in_mud, "mean_speed_mud"].isna().all()  # never in mud
    assert grid_df.loc[in_mud, "time_in_mud"].tolist() == pytest.approx([DUR, DUR])
    assert grid_df.loc[in_mud, "mud_drive"].tolist() == pytest.approx([cpg.PAPER_GROUND[7]] * 2, rel=1e-5)


def test_matches_open_loop(small_cfg, grid_df):
    r = sm.open_loop(
        small_cfg,
        cpg.PAPER_GROUND,
        DUR,
        mud_friction=grid_df["mud_friction"].to_numpy(),
        mud_start=grid_df["mud_start"].to_numpy(),
    )
    np.testing.assert_allclose(grid_df["progress"], r["progress"], rtol=0, atol=1e-5)
    dt = small_cfg.sim.ctrl_dt
    vy = np.diff(r["xy"][:, :, 1], axis=1) / dt
    for i, row in grid_df.iterrows():
        col = "mean_speed_mud" if row["mud_start"] < 0 else "mean_speed_ground"
        assert row[col] == pytest.approx(vy[i].mean(), abs=1e-5)


@pytest.fixture(scope="module")
def chunked_df(small_cfg):
    return sm.sweep(
        small_cfg, "paper_ground", DUR, chunk_size=2, mud_friction=[0.2, 0.9], mud_start=[-1.0, 5.0]
    )


def test_chunking_does_not_change_results_bitwise(small_cfg, chunked_df):
    """Chunks of 2 give every point bitwise what a sweep of just that chunk's points gives (the same
    program on the same inputs): cutting, padding and gathering the chunks change nothing.
    Batches of different sizes are different XLA programs, and on some CPUs their float32 rounding
    differs (measured 2026-12-18 on an AMD EPYC host: 3.7e-7 m of progress between a batch of 4 and
    chunks of 2; equal bits on the CI host of 2026-12-16): that is bounded by the test below."""
    for k, mu in enumerate((0.2, 0.9)):
        part = sm.sweep(small_cfg, "paper_ground", DUR, mud_friction=[mu], mud_start=[-1.0, 5.0])
        np.testing.assert_array_equal(chunked_df["progress"][2 * k : 2 * k + 2], part["progress"])


def test_chunking_agrees_to_float32_rounding(chunked_df, grid_df):
    np.testing.assert_allclose(chunked_df["progress"], grid_df["progress"], rtol=0, atol=1e-6)


def test_policy_with_constant_output_equals_fixed_gait(small_cfg, grid_df):
    """An actor whose last layer is zero is the fixed gait of its constant output: the same
    rollout, bit for bit, as `Policy(fixed)` with that action. Its bias decodes to PAPER_GROUND
    to float32 rounding of the output heads (~1e-7), and on firm ground that is PAPER_GROUND's
    progress to 1e-5 m. In v3's all-mud rows it is not: the heads' rounding moves 0.4 s of
    progress by up to ~2e-4 m on some hosts (measured 2026-12-22 on an AMD EPYC host: 0.00249
    against 0.00229 m), the liquefaction threshold (breakdown exponent 20) amplifying it."""
    import jax
    import jax.numpy as jnp

    from salamander_mjx import policy

    actor = networks.actor_init(jax.random.PRNGKey(1), 7, 26)
    a = np.asarray(cpg.to_action(cpg.PAPER_GROUND), np.float64)
    # the inverse of the output heads:
    z = np.where(sm.env.ACTION_SPEC.tanh_heads, np.arctanh(a), np.log((1 + a) / (1 - a)))
    actor[-1] = {"w": np.zeros_like(actor[-1]["w"]), "b": z.astype(np.float32)}
    out = networks.actor_apply(actor, jnp.zeros((1, 7)), sm.env.ACTION_SPEC.tanh_heads)[0]
    np.testing.assert_allclose(np.asarray(out), a, rtol=0, atol=1e-6)
    grid = {"mud_friction": [0.2, 0.9], "mud_start": [-1.0, 5.0]}
    df = sm.sweep(small_cfg, actor, DUR, **grid)
    same = sm.sweep(small_cfg, policy.Policy(out, "fixed", "its output"), DUR, **grid)
    np.testing.assert_array_equal(df["progress"], same["progress"])
    ground = (df["mud_start"] > 0).to_numpy()
    np.testing.assert_allclose(df["progress"][ground], grid_df["progress"][ground], rtol=0, atol=1e-5)
    assert df.attrs["controller"] == "policy"


@pytest.mark.parametrize(
    "grid, words",
    [
        ({"mud_friktion": [0.1]}, ["mud_friktion", "allowed", "mud_friction"]),
        ({"mud_friction": [0.1, -0.2]}, ["terrain.mud_friction", "-0.2", "allowed"]),
        ({"mud_friction": [[0.1, 0.2]]}, ["mud_friction", "1-D"]),
        ({"mud_friction": []}, ["mud_friction", "non-empty"]),
        ({"mud_friction": [0.1, float("nan")]}, ["mud_friction", "nan"]),
        ({"mud_start": [1.0, 7.0]}, ["mud_end", "mud_start"]),
        # read when the model is built: a sweep of it would return identical rows
        (
            {"contact_stiffness": [1000.0, 4000.0]},
            ["contact_stiffness", "built", "terrain.contact_stiffness="],
        ),
        (
            {"mud_foot_depth_intact": [0.03, 0.2], "mud_foot_depth_liquid": [0.1]},
            ["grid point 1", "mud_foot_depth_liquid=0.1", "mud_foot_depth_intact=0.2"],
        ),
    ],
)
def test_bad_grid_fails_before_compiling(small_cfg, grid, words):
    t = time.time()
    with pytest.raises(ValueError) as e:
        sm.sweep(small_cfg, "paper_ground", DUR, **grid)
    assert time.time() - t < 5.0  # no compile happened (a compile takes tens of seconds here)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


@pytest.mark.parametrize(
    "controller, words",
    [
        (np.zeros(25), ["26", "(25,)"]),
        (np.where(np.arange(26) == 7, 9.0, cpg.PAPER_GROUND), ["drive=9.0", "allowed"]),
        ("/no/such/run", ["/no/such/run", "run directory"]),
    ],
)
def test_bad_controller(small_cfg, controller, words):
    with pytest.raises(ValueError) as e:
        sm.sweep(small_cfg, controller, DUR, mud_friction=[0.3])
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_cli_writes_csv_and_plots(tmp_path):
    from tests.test_train_cli import ROOT

    out = tmp_path / "sw"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.sweep",
            "--out",
            str(out),
            "--duration",
            "0.2",
            "sim.ctrl_dt=0.02",
            "grid.mud_friction=0.1:0.9:2",
            "grid.mud_drag_foot=30,90",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
        env={**__import__("os").environ, "SALAMANDER_CPU_DEVICES": "1"},
    )
    assert p.returncode == 0, p.stderr[-3000:]
    import pandas as pd

    df = pd.read_csv(out / "sweep.csv")
    assert len(df) == 4 and {"mud_friction", "mud_drag_foot", "progress"} <= set(df.columns)
    for f in (
        "speed_vs_mud_friction.png",
        "speed_vs_mud_drag_foot.png",
        "heatmap_mud_friction_mud_drag_foot.png",
    ):
        assert (out / f).stat().st_size > 1000, f


def test_cli_bad_grid_exits_2(tmp_path, cli):
    p = cli("experiments.sweep", "--out", tmp_path, "grid.mud_fiction=0.1:1:3")
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "mud_fiction" in lines[0], p.stderr


def test_terrain_switch_uses_each_gait_on_its_terrain(small_cfg, grid_df):
    same = sm.policy.by_terrain(cpg.PAPER_GROUND, cpg.PAPER_GROUND)
    df = sm.sweep(small_cfg, same, DUR, mud_friction=[0.2, 0.9], mud_start=[-1.0, 5.0])
    np.testing.assert_array_equal(df["progress"], grid_df["progress"])
    sw = sm.sweep(small_cfg, "paper_switch", DUR, mud_friction=[0.2], mud_start=[-1.0, 5.0])
    in_mud = sw["mud_start"] < 0
    assert sw.loc[in_mud, "mud_drive"].tolist() == pytest.approx([cpg.PAPER_MUD[7]], rel=1e-5)
    assert sw.loc[in_mud, "mud_phi_within_limb"].tolist() == pytest.approx([cpg.PAPER_MUD[25]], rel=1e-5)
