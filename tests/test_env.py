"""Env contract: jit/vmap shapes and finiteness, per-env terrain, single trace, NaN isolation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax import envs
from mujoco import mjx

import salamander_mjx as sm
from salamander_mjx.terrain import DEPTH_FIELDS

N = 4


def _reset(env, batched_reset, **terrain_values):
    tp = sm.terrain.TerrainParams.from_config(env.cfg.terrain).batched(N, **terrain_values)
    return batched_reset(jax.random.split(jax.random.PRNGKey(0), N), tp)


def _actions(params=None):
    return jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND if params is None else params), (N, 26))


def test_api_sizes_and_registration(small_env):
    assert small_env.observation_size == 7 and small_env.action_size == 26
    assert small_env.mj_model.nu == 10 and small_env.mj_model.nbody == 12
    assert isinstance(envs.get_environment("salamander", config=small_env.cfg), sm.SalamanderEnv)


def test_shapes_finite_and_four_mud_frictions_in_one_call(small_env, batched_step, batched_reset):
    mu = np.array([0.05, 0.3, 0.8, 1.5])
    # Shallow, unyielding mud (5 mm): the feet reach its bottom, where the friction acts, within the 0.5 s.
    shallow = {k: 0.005 for k in DEPTH_FIELDS}
    s = _reset(small_env, batched_reset, mud_friction=mu, mud_start=np.full(N, -10.0), **shallow)
    a = _actions()
    for _ in range(25):
        s = batched_step(s, a)
    assert s.obs.shape == (N, 7) and s.reward.shape == (N,) and s.done.shape == (N,)
    for leaf in jax.tree.leaves((s.obs, s.reward, s.pipeline_state.qpos, s.pipeline_state.qvel)):
        assert np.all(np.isfinite(np.asarray(leaf)))
    np.testing.assert_array_equal(np.asarray(s.info["terrain"].mud_friction), mu.astype(np.float32))
    np.testing.assert_array_equal(np.asarray(sm.env.in_mud(s.obs)), [True] * N)  # in mud
    y = np.asarray(sm.env.girdle_xy(s.obs))
    assert len({round(float(v), 6) for v in y[:, 1]}) == N  # each friction gives its own motion
    assert np.all(np.asarray(s.info["bad_state"]) == 0)


def test_step_batch_equals_vmap_of_step(small_env, batched_step, batched_reset):
    """The trainer's `step_batch` (scan of the batched substep) computes what `vmap(step)` does."""
    s = _reset(small_env, batched_reset, mud_start=np.array([-10.0, 10.0, -10.0, 10.0]))
    a = _actions() + 0.1 * jax.random.normal(jax.random.PRNGKey(3), (N, 26))
    sb = jax.jit(small_env.step_batch)
    s_v, s_b = s, s
    for _ in range(5):
        s_v, s_b = batched_step(s_v, a), sb(s_b, a)
    for x, y in zip(jax.tree.leaves(s_v), jax.tree.leaves(s_b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-5)


def test_step_traced_once_reset_and_step_avals_equal(small_env, batched_reset):
    traces = []

    def step(state, action):  # the `batched_step` fixture's program, name included (one compile)
        traces.append(1)
        return jax.vmap(small_env.step)(state, action)

    step = jax.jit(step)
    s0 = _reset(small_env, batched_reset)
    s1 = step(s0, _actions())
    s2 = step(s1, _actions())
    step(s2, _actions())
    assert len(traces) == 1
    avals = lambda s: jax.tree.map(lambda x: (x.shape, x.dtype, getattr(x, "weak_type", False)), s)  # noqa: E731
    assert jax.tree.structure(s0) == jax.tree.structure(s1)
    assert avals(s0) == avals(s1)


def test_start_state_and_physics_substep_are_traced_once_per_env(small_cfg):
    """Every function that steps or resets an env reuses one trace of its start state and of its
    physics substep (jitted inside the env), so a second rollout or training chunk in a process
    does not trace MJX again."""
    env = sm.make_env(small_cfg)
    calls = {"start": 0, "substep": 0}
    start_pose, physics_substep = env._start_pose, env.physics_substep

    def counted(name, fn):
        def wrapped(*args):
            calls[name] += 1
            return fn(*args)

        return wrapped

    env._start_pose, env.physics_substep = counted("start", start_pose), counted("substep", physics_substep)
    s = jax.eval_shape(jax.vmap(env.reset), jax.random.split(jax.random.PRNGKey(0), N))
    a = jax.ShapeDtypeStruct((N, sm.cpg.N_PARAMS), jnp.float32)

    def three_steps(s, a):
        return jax.lax.scan(lambda c, _: (env.step_batch(c, a), c.reward), s, None, length=3)

    for f, args in [
        (jax.vmap(env.step), (s, a)),
        (env.step_batch, (s, a)),
        (three_steps, (s, a)),
        (jax.vmap(env.reset_done), (s,)),
    ]:
        jax.jit(f).trace(*args)
    assert calls == {"start": 1, "substep": 1}


def test_env_reward_is_its_configured_task_reward(small_env, batched_step, batched_reset):
    s = _reset(small_env, batched_reset)
    for _ in range(10):
        prev = np.asarray(sm.env.girdle_xy(s.obs))
        s = batched_step(s, _actions())
    want = sm.env.task_reward(small_env.cfg.task.reward, sm.env.girdle_xy(s.obs).T, prev.T, small_env.dt)
    np.testing.assert_allclose(np.asarray(s.reward), np.asarray(want), rtol=1e-5, atol=1e-6)


def test_eq11_reward_by_hand():
    """V cos(delta) - V |sin(delta)| for a step of 0.3 m forward and 0.4 m sideways in 0.5 s."""
    r = float(sm.env.task_reward("eq11", jnp.array([0.4, 1.3]), jnp.array([0.0, 1.0]), 0.5))
    speed, delta = 1.0, np.arctan2(0.4, 0.3)
    np.testing.assert_allclose(r, speed * np.cos(delta) - speed * abs(np.sin(delta)), rtol=1e-6)


def test_progress_reward_telescopes_and_ignores_sway():
    """Summed over a path, (dy - d|x|)/dt * dt is (y - |x|) at the end minus at the start; a girdle
    swaying +-0.1 m about the centre line while advancing costs nothing, under eq11 it does."""
    t = np.linspace(0.0, 10.0, 101)
    path = np.stack([0.1 * np.sin(2 * np.pi * 0.9 * t) + 0.02 * t, 0.05 * t], axis=1).astype(np.float32)
    r = jax.vmap(lambda a, b: sm.env.task_reward("progress", a, b, 0.1))(path[1:], path[:-1])
    end, start = path[-1], path[0]
    np.testing.assert_allclose(
        float(jnp.sum(r)) * 0.1, (end[1] - abs(end[0])) - (start[1] - abs(start[0])), atol=1e-5
    )
    r11 = jax.vmap(lambda a, b: sm.env.task_reward("eq11", a, b, 0.1))(path[1:], path[:-1])
    assert float(jnp.mean(r)) > 0.0 > float(jnp.mean(r11))


def test_uprightness_is_one_at_rest_and_minus_one_upside_down(small_env):
    """The girdles' up-vector z: 1 for the robot at rest, -1 after rolling it 180 deg about its
    long axis (the free joint's quaternion, forward kinematics by MJX), ~0 on its side."""
    s = small_env.reset(jax.random.PRNGKey(0))
    assert float(small_env.uprightness(s.pipeline_state)) == pytest.approx(1.0, abs=1e-6)
    q0 = small_env.idx.root_qpos + 3
    kin = jax.jit(mjx.kinematics)
    for quat, want in (([0.0, 0.0, 1.0, 0.0], -1.0), ([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0], 0.0)):
        qpos = s.pipeline_state.qpos.at[q0 : q0 + 4].set(jnp.asarray(quat, jnp.float32))
        d = kin(small_env.mjx_model, s.pipeline_state.replace(qpos=qpos))
        assert float(small_env.uprightness(d)) == pytest.approx(want, abs=1e-5)


def test_unknown_reward_kind_is_refused():
    with pytest.raises(sm.config.ConfigError, match="task.reward"):
        sm.load_config("default", ["task.reward=speed"])


def test_nan_in_one_env_resets_it_and_leaves_others_bitwise_unchanged(small_env, batched_step, batched_reset):
    s = _reset(small_env, batched_reset)
    for _ in range(5):
        s = batched_step(s, _actions())
    clean = batched_step(s, _actions())
    qvel = s.pipeline_state.qvel.at[2, 3].set(jnp.nan)
    poisoned = batched_step(s.replace(pipeline_state=s.pipeline_state.replace(qvel=qvel)), _actions())
    bad = np.asarray(poisoned.info["bad_state"])
    np.testing.assert_array_equal(bad, [0, 0, 1, 0])
    assert float(poisoned.done[2]) == 1.0 and float(poisoned.reward[2]) == 0.0
    assert np.all(np.isfinite(np.asarray(poisoned.obs))) and np.all(np.isfinite(np.asarray(poisoned.reward)))
    # The bad env is back at the start line with a fresh CPG.
    fresh = small_env.reset(jax.random.PRNGKey(0))
    np.testing.assert_array_equal(
        np.asarray(poisoned.pipeline_state.qpos[2]), np.asarray(fresh.pipeline_state.qpos)
    )
    np.testing.assert_array_equal(
        np.asarray(poisoned.info["cpg"].phase[2]), np.asarray(fresh.info["cpg"].phase)
    )
    others = np.array([0, 1, 3])
    for a, b in zip(jax.tree.leaves(clean), jax.tree.leaves(poisoned)):
        a, b = np.asarray(a), np.asarray(b)
        if a.ndim and a.shape[0] == N:
            np.testing.assert_array_equal(a[others], b[others])


def test_exploding_state_is_treated_like_nan(small_env, batched_step, batched_reset):
    s = _reset(small_env, batched_reset)
    qvel = s.pipeline_state.qvel.at[1, 0].set(1e9)
    out = batched_step(s.replace(pipeline_state=s.pipeline_state.replace(qvel=qvel)), _actions())
    np.testing.assert_array_equal(np.asarray(out.info["bad_state"]), [0, 1, 0, 0])
    assert np.all(np.isfinite(np.asarray(out.obs)))


def test_a_girdle_thrown_across_the_course_is_an_exploding_state(small_env, batched_step, batched_reset):
    """A blow-up that is over by the end of the control step (measured in training: the girdle
    thrown 16 m in 1 s) still counts: here a 1 m jump of env 2's previous position."""
    s = _reset(small_env, batched_reset)
    obs = s.obs.at[2, sm.env._XY.start + 1].add(-1.0)  # the observed girdle y: where the step starts
    out = batched_step(s.replace(obs=obs), _actions())
    np.testing.assert_array_equal(np.asarray(out.info["bad_state"]), [0, 0, 1, 0])
    assert float(out.reward[2]) == 0.0 and np.all(np.isfinite(np.asarray(out.obs)))


def test_terrain_properties_change_smoothly_along_course(small_env):
    # A mud friction unlike the ground's (course v3's equals it), so that the blend shows in it.
    tp = sm.terrain.TerrainParams.from_config(small_env.cfg.terrain).replace(mud_friction=jnp.float32(0.3))
    y = jnp.linspace(1.0, 3.0, 2001)
    fr, margin = sm.terrain.contact_properties(tp, y)
    jumps = np.abs(np.diff(np.asarray(fr[:, 0])))
    assert jumps.max() < 0.01  # no step in friction over 1 mm
    steepest = float(tp.mud_depth / (4 * tp.transition_width)) * 1e-3  # the blend's steepest slope x 1 mm
    assert np.abs(np.diff(np.asarray(margin))).max() < 1.01 * steepest  # no step in the bottom
    assert float(fr[0, 0]) > 0.99 and abs(float(fr[-1, 0]) - 0.3) < 1e-3
    assert abs(float(margin[0])) < 1e-5  # firm ground at the surface
    np.testing.assert_allclose(float(margin[-1]), -tp.mud_depth, rtol=1e-3)  # the mud's bottom


def test_mud_the_robot_has_not_reached_has_no_effect(small_env, batched_step, batched_reset):
    """The blend has compact support: the ramp into the mud begins 0.3 m ahead of the
    robot's foremost part, and four very different muds beyond it (env 0 the default; 1 another friction;
    2 deeper, draggier mud; 3 yielding mud) leave 0.5 s of walking bitwise the same. A logistic blend
    (never exactly 0) fails this."""
    g = small_env.idx.contact_geoms
    s0 = _reset(small_env, batched_reset)
    radius = small_env.mj_model.geom_size[g, 0]
    front = float((np.asarray(s0.pipeline_state.geom_xpos[0, g, 1]) + radius).max())
    w = small_env.cfg.terrain.transition_width
    ramp = front + 0.3  # where the ramp begins: 0.3 m ahead of the robot's foremost point at the start
    start = np.full(N, ramp + sm.terrain.RAMP_WIDTHS * w / 2)
    s = _reset(
        small_env, batched_reset, mud_start=start,
        mud_friction=np.array([0.3, 1.5, 0.3, 0.05]),
        mud_depth=np.array([0.10, 0.10, 0.30, 0.01]),
        mud_drag_foot=np.array([8000.0, 8000.0, 80000.0, 2.0]),
        mud_drag_normal=np.array([450.0, 450.0, 4500.0, 450.0]),
        mud_foot_depth_intact=np.array([0.10, 0.10, 0.30, 0.03]),
        mud_foot_depth_liquid=np.array([0.10, 0.10, 0.30, 0.25]),
    )
    reach = -np.inf
    for _ in range(25):
        s = batched_step(s, _actions())
        y = np.asarray(s.pipeline_state.geom_xpos[:, g, 1]) + radius
        reach = max(reach, float(y.max()))
    assert reach < ramp, (reach, ramp)  # the premise: no part entered the ramp
    q = np.asarray(s.pipeline_state.qpos)
    v = np.asarray(s.pipeline_state.qvel)
    for i in range(1, N):
        np.testing.assert_array_equal(q[i], q[0], err_msg=f"env {i}")
        np.testing.assert_array_equal(v[i], v[0], err_msg=f"env {i}")
    assert float(q[0, 1]) > float(np.asarray(s0.pipeline_state.qpos[0, 1])) + 0.01  # it walked


def test_sinkage_is_deeper_in_mud(small_env, batched_step, batched_reset):
    """At rest, the robot stands on the surface on firm ground; in mud it sinks centimetres into
    it, and no part goes below the support the mud gives it: a belly its `mud_depth`, a foot its
    own support depth from the mud's state (course v3: the feet swung down onto the mud at reset
    liquefy it and hang, the bellies carry the robot). Envs 0-1 all firm ground, envs 2-3 all mud,
    in one batch."""
    s = _reset(small_env, batched_reset, mud_start=np.array([100.0, 100.0, -100.0, -100.0]))
    rest = sm.cpg.PAPER_GROUND.copy()
    rest[7] = 0.5  # drive below threshold: CPG silent, robot stands still
    for _ in range(50):
        s = batched_step(s, _actions(rest))
    z = np.asarray(s.pipeline_state.geom_xpos[:, small_env.idx.contact_geoms, 2])
    radius = small_env.mj_model.geom_size[small_env.idx.contact_geoms, 0]
    low = z - radius  # [4, 11] lowest point of each contact geom (bellies, then feet): < 0 is sinkage
    heights = low.min(axis=1)  # of each robot
    assert np.all(heights[:2] > -0.002), heights  # firm ground: millimetres
    nb = len(small_env.idx.belly_geoms)
    assert np.all(low[2:, :nb] > -small_env.cfg.terrain.mud_depth - 0.002), low[2:, :nb]
    tp = sm.terrain.TerrainParams.from_config(small_env.cfg.terrain)
    mud_state = s.pipeline_state.userdata[2:]
    support = np.asarray(jax.vmap(lambda u: sm.terrain.foot_support_depth(tp, u))(mud_state))  # [2, 4] m
    assert np.all(low[2:, nb:] > -support - 0.002), (low[2:, nb:], support)
    assert np.all(heights[2:] < heights[:2].min() - 0.02), heights


def test_reset_phase_noise_draws_a_new_start_from_the_env_key():
    """Random CPG start phases: same key, same start; different keys and successive resets differ;
    amplitudes stay 0 so the pose at t = 0 is the rest pose."""
    cfg = sm.load_config("default", ["sim.backend=mjx", "sim.ctrl_dt=0.02", "task.reset_phase_noise=3.1416"])
    env = sm.make_env(cfg)
    a, b = env.reset(jax.random.PRNGKey(1)), env.reset(jax.random.PRNGKey(1))
    c = env.reset(jax.random.PRNGKey(2))
    np.testing.assert_array_equal(a.info["cpg"].phase, b.info["cpg"].phase)
    assert np.abs(np.asarray(a.info["cpg"].phase - c.info["cpg"].phase)).max() > 0.1
    again = env.reset(a.info["rng"])  # what an auto-reset of this env draws next
    assert np.abs(np.asarray(again.info["cpg"].phase - a.info["cpg"].phase)).max() > 0.1
    np.testing.assert_array_equal(a.info["cpg"].amplitude, 0.0)
    idx = env.idx  # body joints straight; each limb at the angle of its oscillator's phase
    np.testing.assert_array_equal(a.pipeline_state.qpos[idx.body_qpos], c.pipeline_state.qpos[idx.body_qpos])
    for s in (a, c):
        q = np.asarray(s.pipeline_state.qpos[idx.limb_qpos])
        np.testing.assert_allclose(np.cos(q - np.asarray(s.info["cpg"].phase[16:20])), 1.0, atol=1e-6)
    ph = np.asarray(a.info["cpg"].phase)
    assert ((ph >= 0) & (ph < 2 * np.pi)).all()


def test_observation_schema_reads_terrain_and_girdle(small_env, batched_reset):
    """The env's named views of the observation: terrain flags, girdle position and velocity."""
    s = _reset(small_env, batched_reset, mud_start=np.array([1.0, 1.0, -1.0, -1.0]))
    np.testing.assert_array_equal(np.asarray(sm.env.in_mud(s.obs)), [False, False, True, True])
    np.testing.assert_array_equal(np.asarray(sm.env.on_ground(s.obs)), [True, True, False, False])
    xy = np.asarray(small_env._girdle_xy(small_env._init_data))
    np.testing.assert_allclose(np.asarray(sm.env.girdle_xy(s.obs)), np.tile(xy, (N, 1)), atol=1e-7)
    np.testing.assert_allclose(np.asarray(sm.env.girdle_y(s.obs)), xy[1], atol=1e-7)
    np.testing.assert_array_equal(np.asarray(sm.env.girdle_velocity(s.obs)), np.zeros((N, 2)))
    o = sm.env.make_observation(jnp.int32(1), jnp.array([0.5, 2.0]), jnp.array([0.1, -0.2]))
    assert bool(sm.env.in_mud(o)) and not bool(sm.env.on_ground(o))
    np.testing.assert_allclose(np.asarray(sm.env.girdle_velocity(o)), [0.1, -0.2])


def test_outcome_is_set_once_by_the_env(small_env, batched_step, batched_reset):
    """info["outcome"]: running while an episode goes on; reached on the step the girdle crosses
    the target line; time_limit (with truncation) at the time limit; done on that step.
    (bad_state: the NaN tests below.)"""
    a = _actions()
    s1 = batched_step(_reset(small_env, batched_reset), a)
    np.testing.assert_array_equal(np.asarray(s1.info["outcome"]), [sm.env.RUNNING] * N)
    assert np.all(np.asarray(s1.done) == 0.0) and np.all(np.asarray(s1.info["episode_step"]) == 1)
    # The step count reaches the time limit (the episode's last step, in the batched_step program):
    # env 0 is one step short of it, the others far from it.
    limit = round(small_env.cfg.task.episode_length_s / small_env.dt)
    steps = np.array([limit - 1, limit - 2, 1, 1], np.int32)
    s1 = s1.replace(info={**s1.info, "episode_step": jnp.asarray(steps)})
    out = batched_step(s1, a)
    np.testing.assert_array_equal(np.asarray(out.info["outcome"]), [sm.env.TIME_LIMIT] + [sm.env.RUNNING] * 3)
    np.testing.assert_array_equal(np.asarray(out.done), [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(out.info["time_limit"]), [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(out.info["episode_step"]), steps + 1)
    # PAPER_GROUND on firm ground walks past a target 0.1 m ahead within a few seconds.
    e = sm.make_env(
        sm.load_config(
            "default",
            [
                "sim.backend=mjx",
                "task.target_distance=0.1",
                "task.reset_phase_noise=0",
                "task.reset_limb_jitter=0",
                "sim.ctrl_dt=0.1",
                "terrain.mud_start=100",
                "terrain.mud_end=200",
            ],
        )
    )
    step = jax.jit(e.step)
    s = e.reset(jax.random.PRNGKey(0))
    for _ in range(100):
        s = step(s, a[0])
        if float(s.done):
            break
    assert int(s.info["outcome"]) == sm.env.REACHED and float(sm.env.girdle_y(s.obs)) >= 0.1
    assert float(s.info["time_limit"]) == 0.0


def test_reset_done_restarts_finished_envs_only(small_env, batched_step, batched_reset):
    """reset_done: an env whose episode ended (done) restarts at the start from its own key, on
    its terrain; the others are returned bitwise unchanged."""
    s = _reset(small_env, batched_reset, mud_friction=np.array([0.1, 0.2, 0.3, 0.4]))
    for _ in range(3):
        s = batched_step(s, _actions())
    s = s.replace(done=jnp.array([0.0, 1.0, 0.0, 1.0]))
    r = jax.jit(jax.vmap(small_env.reset_done))(s)
    fresh = jax.jit(jax.vmap(small_env.reset))(s.info["rng"], s.info["terrain"])
    for x, y, f in zip(jax.tree.leaves(r), jax.tree.leaves(s), jax.tree.leaves(fresh)):
        x, y, f = np.asarray(x), np.asarray(y), np.asarray(f)
        np.testing.assert_array_equal(x[[0, 2]], y[[0, 2]])
        np.testing.assert_array_equal(x[[1, 3]], f[[1, 3]])
    np.testing.assert_array_equal(
        np.asarray(r.info["terrain"].mud_friction), np.float32([0.1, 0.2, 0.3, 0.4])
    )


def test_pretrain_dataset_is_ground_states_labelled_with_table1(small_env):
    obs, act = small_env.pretrain_dataset(256, jax.random.PRNGKey(0))
    assert obs.shape == (256, 7) and act.shape == (256, 26)
    assert bool(jnp.all(sm.env.on_ground(obs)))
    xy, v = np.asarray(sm.env.girdle_xy(obs)), np.asarray(sm.env.girdle_velocity(obs))
    assert xy[:, 0].min() >= -1 and xy[:, 0].max() <= 1 and xy[:, 1].min() >= -0.5 and xy[:, 1].max() <= 6
    assert np.abs(v).max() <= 0.3
    np.testing.assert_allclose(np.asarray(sm.cpg.from_action(act[0])), sm.cpg.PAPER_GROUND, rtol=1e-5)
