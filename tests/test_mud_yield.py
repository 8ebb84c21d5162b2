"""Yielding mud under the feet (`terrain.mud_state`): the structure law and the support-depth rules.

Pure functions on a stand-in for `mjx.Data` (no MJX program is compiled): one free point per foot,
its velocity the first three generalized velocities, so each case sets the foot's speed and depth
directly. The robot-level checks (a loaded foot at rest, parity of the two backends) use the env.
"""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import terrain
from salamander_mjx.config import ConfigError

H = 0.005  # [s] the default physics step
A = 0.02  # [m] foot radius
# The mechanism's test values: course v3's (the defaults), with its first critical speed (now 0.55).
V3 = dict(
    mud_depth=0.01,
    mud_foot_depth_intact=0.03,
    mud_foot_depth_liquid=0.25,
    mud_support_exponent=3.0,
    mud_critical_speed=0.45,
    mud_breakdown_exponent=20.0,
    mud_heal_time=0.05,
)


def _tp(**values):
    base = terrain.TerrainParams.from_config(sm.Config().terrain)
    return base.replace(**{k: jnp.float32(v) for k, v in {"mud_start": -10.0, **values}.items()})


IDX = SimpleNamespace(
    foot_geoms=np.arange(4),
    belly_geoms=np.arange(0),
    point_chain=np.concatenate([np.ones((4, 3)), np.zeros((4, 3))], axis=1).astype(np.float32),
    root_body=0,
)


def _data(z, velocity, userdata=None, y=0.0):
    """4 feet at height z [m] (centre; the mud surface is z = 0) and course position y, all moving
    with `velocity` [3] (m/s)."""
    cdof = jnp.concatenate([jnp.zeros((3, 3)), jnp.eye(3)], axis=1)  # dofs 0-2: translations
    cdof = jnp.concatenate([cdof, jnp.zeros((3, 6))])  # [6 dofs, 6]
    qvel = jnp.concatenate([jnp.asarray(velocity, jnp.float32), jnp.zeros(3)])
    pos = jnp.stack([jnp.zeros(4), jnp.full(4, y), jnp.full(4, z)], axis=1).astype(jnp.float32)
    ud = jnp.zeros(terrain.MUD_STATE_SIZE, jnp.float32) if userdata is None else userdata
    return SimpleNamespace(geom_xpos=pos, cdof=cdof, subtree_com=jnp.zeros((1, 3)), qvel=qvel, userdata=ud)


def _run(tp, z, velocity, seconds, userdata=None, y=0.0):
    ud = userdata
    for _ in range(int(round(seconds / H))):
        ud = terrain.mud_state(tp, _data(z, velocity, ud, y), IDX, H, A)
    return ud


def _structure(ud):
    return 1.0 - np.asarray(ud[:4])


def test_intact_mud_at_rest_carries_a_foot_at_the_intact_depth():
    tp = _tp(**V3)
    ud = _run(tp, A - 0.03, [0.0, 0.0, 0.0], 0.5)
    np.testing.assert_allclose(_structure(ud), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(terrain.foot_support_depth(tp, ud)), 0.03, atol=1e-6)


def test_a_fast_foot_liquefies_the_mud_and_loses_its_support():
    """At twice the critical speed the structure falls to ~(1/2)^20 within a few heal times and the
    support sinks to the liquid depth, below a foot's reach; at half the critical speed it holds."""
    tp = _tp(**V3)
    fast = _run(tp, A - 0.03, [0.0, -0.9, 0.0], 0.2)
    slow = _run(tp, A - 0.03, [0.0, -0.225, 0.0], 0.2)
    assert np.all(_structure(fast) < 1e-3)
    np.testing.assert_allclose(np.asarray(terrain.foot_support_depth(tp, fast)), 0.25, atol=1e-3)
    assert np.all(_structure(slow) > 0.99)
    assert np.all(np.asarray(terrain.foot_support_depth(tp, slow)) < 0.0301)


def test_healing_sets_the_mud_around_a_sunk_foot_and_never_lifts_it():
    """Liquefied, then at rest 10 cm down: the structure heals (1 - e^(-t / tau)) and the support
    rises to the foot's lowest point, 0.12 m, not to the intact depth; a foot that leaves the mud
    leaves it to heal to the intact depth."""
    tp = _tp(**V3)
    ud = _run(tp, A - 0.03, [0.0, -0.9, 0.0], 0.2)
    sunk = _run(tp, -0.10, [0.0, 0.0, 0.0], 0.5, ud)
    assert np.all(_structure(sunk) > 0.99)
    np.testing.assert_allclose(np.asarray(terrain.foot_support_depth(tp, sunk)), 0.12, atol=1e-5)
    out = _run(tp, 0.05, [0.0, 0.0, 0.0], 0.5, sunk)  # lifted out of the mud
    np.testing.assert_allclose(np.asarray(terrain.foot_support_depth(tp, out)), 0.03, atol=1e-5)
    # At rest the structure recovers as 1 - e^(-t / tau) from its liquefied value.
    one = _run(tp, -0.10, [0.0, 0.0, 0.0], 0.05, ud)
    expect = 1.0 - (1.0 - _structure(ud)) * np.exp(-1.0)
    np.testing.assert_allclose(_structure(one), expect, rtol=1e-4)


def test_healing_in_the_ground_to_mud_transition_does_not_lift_a_foot_either():
    """At the mud's edge (s(y) = 1/2) the carrying surface lies at support x s(y): after healing it
    is at the sunk foot's lowest point (6 cm), not above it (a support of 6 cm would put it at 3 cm
    and push the foot up by 3 cm)."""
    tp = _tp(**V3)
    edge = float(tp.mud_start)
    s = float(terrain.mud_weight(tp, jnp.float32(edge)))
    assert abs(s - 0.5) < 1e-6
    ud = _run(tp, A - 0.03, [0.0, -0.9, 0.0], 0.2, y=edge)
    healed = _run(tp, A - 0.06, [0.0, 0.0, 0.0], 0.5, ud, y=edge)
    surface = np.asarray(terrain.foot_support_depth(tp, healed)) * s  # depth of the carrying surface
    np.testing.assert_allclose(surface, 0.06, atol=1e-5)


def test_a_foot_on_firm_ground_or_above_the_mud_breaks_nothing_down():
    tp = _tp(**V3)
    ground = _run(tp, A - 0.03, [0.0, -0.9, 0.0], 0.2, y=-20.0)  # 10 m before the mud
    above = _run(tp, 0.05, [0.0, -0.9, 0.0], 0.2)
    np.testing.assert_allclose(_structure(ground), 1.0, atol=1e-6)
    np.testing.assert_allclose(_structure(above), 1.0, atol=1e-6)


@pytest.mark.parametrize("depth", [0.005, 0.10])
def test_equal_depths_are_unyielding_mud_of_that_depth_exactly(depth):
    """One value for the three support depths (`DEPTH_FIELDS`) is course v2's mud: every contact
    geom's margin is -depth s(y), bit for bit, whatever the feet do."""
    tp = _tp(**{**V3, **{k: depth for k in terrain.DEPTH_FIELDS}})
    ud = _run(tp, A - 0.03, [0.0, -0.9, 0.0], 0.1)
    assert np.all(_structure(ud) < 0.01)  # the structure still evolves, with no effect
    idx = SimpleNamespace(belly_geoms=np.arange(7))
    depths = terrain.contact_depths(tp, idx, ud)
    y = jnp.linspace(-11.0, 1.0, 11, dtype=jnp.float32)
    _, margin = terrain.contact_properties(tp, y, depths)
    _, margin_v2 = terrain.contact_properties(tp, y)
    np.testing.assert_array_equal(np.asarray(margin), np.asarray(margin_v2))
    np.testing.assert_array_equal(np.asarray(depths), np.float32(depth))


def test_the_structure_law_is_bounded_and_finite_at_extreme_speeds():
    tp = _tp(**V3)
    for v in (0.0, 1e-6, 1e3):
        ud = _run(tp, A - 0.03, [v, 0.0, 0.0], 0.02)
        assert np.all(np.isfinite(np.asarray(ud)))
        assert np.all((_structure(ud) >= 0.0) & (_structure(ud) <= 1.0))  # float32: 1 - 1e-13 is 1
    g = jax.grad(lambda vy: terrain.mud_state(tp, _data(A - 0.03, jnp.stack([0.0, vy, 0.0])), IDX, H, A)[0])
    assert np.isfinite(float(g(jnp.float32(-0.4))))


def test_liquid_depth_above_intact_depth_is_refused():
    with pytest.raises(ConfigError, match=r"terrain.mud_foot_depth_liquid=0.02: must be at least"):
        sm.load_config(
            "default", ["terrain.mud_foot_depth_intact=0.05", "terrain.mud_foot_depth_liquid=0.02"]
        )


def test_a_robot_standing_in_intact_mud_is_carried_by_its_feet_and_does_not_creep(
    small_env, batched_step, batched_reset
):
    """The support is a contact surface, so MuJoCo's solver carries a static load on it exactly
    (a force law applied before the solve lets a loaded foot sink at ~h P / m per substep: the
    first prototype's finding). Silent CPG (drive 0.5), mud that does not yield to the 0.8 m/s
    impact of the start pose's drop (critical speed 2 m/s): the robot stands on its feet, its
    girdles well above the bellies' rest height (0.02 m), and creeps < 1 cm/s."""
    n = 4
    values = {**V3, "mud_critical_speed": 2.0, "mud_start": np.full(n, -10.0)}
    tp = terrain.TerrainParams.from_config(small_env.cfg.terrain).batched(n, **values)
    s = batched_reset(jax.random.split(jax.random.PRNGKey(0), n), tp)
    a = jnp.broadcast_to(sm.cpg.to_action(sm.policy.with_drive(sm.cpg.PAPER_GROUND, 0.5)), (n, 26))
    steps = int(round(2.0 / small_env.dt))
    for _ in range(steps):
        s = batched_step(s, a)
    y0 = np.asarray(sm.env.girdle_y(s.obs))
    for _ in range(int(round(1.0 / small_env.dt))):
        s = batched_step(s, a)
    creep = np.abs(np.asarray(sm.env.girdle_y(s.obs)) - y0)  # [m] over 1 s
    girdle_z = np.asarray(s.pipeline_state.xpos[:, small_env.idx.girdle_bodies, 2]).mean(axis=1)
    assert np.all(creep < 0.01), creep
    assert np.all(girdle_z > 0.06), girdle_z
    support = np.asarray(jax.vmap(terrain.foot_support_depth)(tp, s.pipeline_state.userdata))
    np.testing.assert_allclose(support, 0.03, atol=1e-6)
    assert np.all(np.asarray(s.info["bad_state"]) == 0)


def test_per_env_terrain_refuses_build_time_fields():
    """contact_stiffness and contact_damping are the contacts' solref, fixed when the model is
    built: per-env values would silently change nothing, so they are refused with the way to set
    them (the sweep's own check: tests/test_sweep.py)."""
    base = terrain.TerrainParams.from_config(sm.Config().terrain)
    refused = r"contact_damping is read when the model is built.*terrain.contact_damping="
    with pytest.raises(ValueError, match=refused):
        base.batched(2, contact_damping=[50.0, 100.0])
    assert set(terrain.PER_ENV_FIELDS) | set(terrain.BUILD_TIME_FIELDS) == set(terrain.FIELDS)
    assert base.batched(2, mud_heal_time=[0.05, 0.1]).mud_heal_time.shape == (2,)
