"""sim.backend=c (C MuJoCo's batched stepping through a JAX callback) against sim.backend=mjx."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import cphysics

_QPOS_TOL = 2e-4  # [m, rad] one 5 ms step, float32 MJX vs float64 C (as tests/test_mjx_vs_c.py)
_QVEL_TOL = 2e-2  # [m/s, rad/s]


def _envs(overrides, config="smoke"):
    return {b: sm.make_env(sm.load_config(config, overrides + [f"sim.backend={b}"])) for b in ("mjx", "c")}


@pytest.mark.parametrize(
    "config", ["smoke", pytest.param("mud_v2", marks=pytest.mark.slow)]  # smoke: course v3's yielding mud
)
def test_one_substep_matches_mjx_from_states_along_a_trajectory(config):
    # Converged solvers (as tests/test_mjx_vs_c.py) and torque limits out of the way, so that the
    # two backends solve the same problem; one control step = one 5 ms substep. The mud starts
    # under the fore limbs; the feet's mud structure (data.userdata) is compared too (course v3).
    over = ["sim.iterations=50", "sim.ls_iterations=50", "robot.limb_torque=100", "robot.body_torque=100",
            "sim.ctrl_dt=0.005", "task.episode_length_s=5", "terrain.mud_start=0.3"]
    envs = _envs(over, config)
    n = 16
    mjx_env = envs["mjx"]
    s = jax.jit(jax.vmap(mjx_env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
    a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (n, 26))
    step = {b: jax.jit(e.step_batch) for b, e in envs.items()}
    checked, mud_state = 0, 0.0
    for k in range(120):  # 0.6 s of walking with MJX; compare one step of each backend every 20
        if k % 20 == 19:
            one = {b: f(s, a) for b, f in step.items()}
            qm, qc = (np.asarray(one[b].pipeline_state.qpos) for b in ("mjx", "c"))
            vm, vc = (np.asarray(one[b].pipeline_state.qvel) for b in ("mjx", "c"))
            ok = np.asarray(one["mjx"].info["bad_state"] == 0)
            assert ok.all()
            np.testing.assert_allclose(qc, qm, atol=_QPOS_TOL)
            np.testing.assert_allclose(vc, vm, atol=_QVEL_TOL)
            # The forward-pass fields the env reads come back too (same positions: tight).
            for f in ("xpos", "geom_xpos", "subtree_com", "userdata"):
                np.testing.assert_allclose(
                    getattr(one["c"].pipeline_state, f), getattr(one["mjx"].pipeline_state, f), atol=1e-4
                )
            checked += n
            mud_state = max(mud_state, float(np.abs(np.asarray(one["mjx"].pipeline_state.userdata)).max()))
        s = step["mjx"](s, a)
    assert checked == 6 * n
    if config == "smoke":
        assert mud_state > 1e-3, mud_state  # the premise: the feet's mud state moved


@pytest.mark.slow  # 128 episodes per backend; default run: per-step parity
def test_outcomes_over_128_random_starts_agree_within_sampling_error():
    """A short rollout on a course whose mud starts 0.25 m ahead: progress and the share of envs
    past 0.45 m after 2 s from 128 random starts, both backends at the default solver."""
    over = ["train.num_envs=128", "sim.ctrl_dt=0.5", "task.episode_length_s=10", "terrain.mud_start=0.25"]
    envs = _envs(over)
    n = 128
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (n, 26))
    y = {}
    for b, env in envs.items():
        s = jax.jit(jax.vmap(env.reset))(keys)
        f = jax.jit(env.step_batch)
        for _ in range(4):
            s = f(s, a)
        assert float(s.info["bad_state"].sum()) <= 2
        y[b] = np.asarray(sm.env.girdle_y(s.obs))
    se = np.hypot(y["mjx"].std(), y["c"].std()) / np.sqrt(n)
    assert abs(y["c"].mean() - y["mjx"].mean()) < 3 * se + 1e-3, (y["c"].mean(), y["mjx"].mean(), se)
    pc, pm = (np.mean(y[b] > 0.45) for b in ("c", "mjx"))
    p = 0.5 * (pc + pm)
    assert abs(pc - pm) < 3 * np.sqrt(2 * p * (1 - p) / n) + 1e-9, (pc, pm)
    assert y["mjx"].mean() > 0.1  # the robots walked: the comparison is not of two standing starts


@pytest.fixture(scope="module")
def c_smoke():
    """The smoke env with the C backend and its jitted reset, batched step and single-env step,
    shared by the tests below (an executable with a host callback is not persistently cached, so
    each compile here is paid at every run)."""
    env = sm.make_env(sm.load_config("smoke", ["sim.backend=c"]))
    return env, jax.jit(jax.vmap(env.reset)), jax.jit(env.step_batch), jax.jit(env.step)


def test_grad_through_the_c_backend_is_refused_in_one_line(c_smoke):
    env, _, _, step = c_smoke
    s = env.reset(jax.random.PRNGKey(0))
    a = sm.cpg.to_action(sm.cpg.PAPER_GROUND)
    with pytest.raises(cphysics.CBackendGradientError, match="sim.backend=mjx"):
        jax.grad(lambda action: step(s, action).obs[4])(a)
    assert np.isfinite(float(step(s, a).obs[4]))  # the forward pass itself works


def test_nested_vmap_and_single_env_step_give_the_batched_result(c_smoke):
    env, reset, step_batch, step = c_smoke
    s = reset(jax.random.split(jax.random.PRNGKey(2), 6))
    a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (6, 26))
    flat = step_batch(s, a)
    nested = jax.jit(jax.vmap(jax.vmap(env.step)))(
        jax.tree.map(lambda x: x.reshape((2, 3) + x.shape[1:]), s), a.reshape(2, 3, 26)
    )
    single = step(jax.tree.map(lambda x: x[4], s), a[4])
    q = np.asarray(flat.pipeline_state.qpos)
    np.testing.assert_allclose(np.asarray(nested.pipeline_state.qpos).reshape(6, -1), q, atol=1e-6)
    np.testing.assert_allclose(np.asarray(single.pipeline_state.qpos), q[4], atol=1e-6)


def test_a_diverging_simulation_comes_back_as_nan_and_is_reset_by_the_env(c_smoke):
    _, reset, step_batch, _ = c_smoke
    s = reset(jax.random.split(jax.random.PRNGKey(3), 6))
    # Env 1 starts with an absurd velocity: C MuJoCo flags it (bad qvel / qacc) and we return NaN.
    d = s.pipeline_state
    s = s.replace(pipeline_state=d.replace(qvel=d.qvel.at[1].set(1e12)))
    a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (6, 26))
    nxt = step_batch(s, a)
    assert list(np.asarray(nxt.info["bad_state"])) == [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    assert np.isfinite(np.asarray(nxt.obs)).all() and np.isfinite(np.asarray(nxt.pipeline_state.qpos)).all()


@pytest.mark.slow
def test_the_trainer_runs_unchanged_with_the_c_backend(tmp_path):
    """The smoke run end to end (pre-training, chunks over the test session's devices, checkpoints,
    final evaluation) with sim.backend=c. Slow (its host-callback programs are compiled again at
    every run); the default run covers the trainer (test_train_cli's smoke run, MJX) and the C
    backend's batched step (the tests above)."""
    import json

    res = sm.trainer.train(sm.load_config("smoke", ["sim.backend=c"]), tmp_path / "run", progress=False,
                            log=lambda *a: None)
    assert res is not None and 0.0 <= res["success_rate"] <= 1.0
    rows = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["env_steps"] == 96 and rows[-1]["updates"] > 0
    assert all(r["bad_states"] == 0 for r in rows)


def test_the_c_backend_batch_lives_on_one_device_and_refuses_several_processes(monkeypatch):
    """Its C batch steps every env on MuJoCo's own threads: a 2-device partition of the program put
    the callback on device 0 and aborted at 1024 envs (docs/performance.md). Over several processes
    each process would step only its own envs: refused in one line."""
    from salamander_mjx import parallel

    assert parallel.env_devices(1024, "c") == jax.devices()[:1]
    assert len(parallel.env_devices(1024, "mjx")) == jax.device_count()
    monkeypatch.setattr(jax, "process_count", lambda: 2)
    with pytest.raises(sm.ConfigError, match="sim.backend=c: runs in one process.*sim.backend=mjx"):
        sm.make_env(sm.load_config("smoke", ["sim.backend=c"]))


@pytest.mark.slow  # two rollout programs, one of them never persistently cached (~1 min)
def test_an_open_loop_rollout_of_an_odd_batch_runs_on_one_device_and_matches_mjx():
    """A library rollout (3 envs: not a multiple of the test session's devices) with the C backend
    runs unpadded on one device and walks as far as MJX's (the same starts, converged solvers)."""
    over = ["sim.ctrl_dt=0.1", "task.episode_length_s=2", "sim.iterations=50", "sim.ls_iterations=50"]
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    out = {b: sm.open_loop(sm.load_config("smoke", over + [f"sim.backend={b}"]), sm.cpg.PAPER_GROUND, 1.0,
                           keys=keys) for b in ("mjx", "c")}
    assert out["c"]["progress"].shape == (3,) and out["c"]["xy"].shape == out["mjx"]["xy"].shape
    assert out["mjx"]["progress"].mean() > 0.05, out["mjx"]["progress"]  # the robots walked
    np.testing.assert_allclose(out["c"]["progress"], out["mjx"]["progress"], atol=2e-3)
