"""Passive contact tests in MJX with the default terrain: bodies dropped on and dragged across the
course must not gain energy from the terrain (restitution, height beyond the geometry)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

import mujoco
import salamander_mjx as sm
from salamander_mjx import constants as C
from salamander_mjx import terrain
from salamander_mjx.config import ConfigError

CFG = sm.load_config("default", ["sim.backend=mjx"])
R = C.FOOT_RADIUS


def _sphere_model(cfg, slide_y_kv=None):
    """A foot-sized sphere over the floor with the robot's contact settings; free in z (slide) and,
    with slide_y_kv, dragged along y by a velocity servo of that gain [N s/m]."""
    t = cfg.terrain
    drive = ""
    if slide_y_kv is not None:
        drive = f'<actuator><velocity joint="y" kv="{slide_y_kv}"/></actuator>'
    xml = f"""<mujoco>
  <option timestep="{cfg.sim.sim_dt}" integrator="implicitfast" iterations="{cfg.sim.iterations}"
          ls_iterations="{cfg.sim.ls_iterations}"
          cone="{cfg.sim.cone}"><flag eulerdamp="disable"/></option>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="0" condim="3"/>
    <body name="ball" pos="0 0 {R}">
      <joint name="y" type="slide" axis="0 1 0"/><joint name="z" type="slide" axis="0 0 1"/>
      <geom name="ball" type="sphere" size="{R}" mass="0.5" contype="0" conaffinity="1" condim="3"
            priority="1" friction="{t.ground_friction} 0.005 0.0001"
            solref="{-t.contact_stiffness} {-t.contact_damping}" solimp="0.9 {C.SOLIMP_DMAX} 0.001"/>
    </body>
  </worldbody>{drive}
</mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def _run(m, tp, z0, vy, vz, ctrl, n, y0=0.0):
    """n MJX steps from height z0 and velocity (vy, vz); the ball's margin and friction follow
    the terrain at its y every step. Returns (y [n], z [n], vz [n])."""
    mx = mjx.put_model(m)
    d = mjx.make_data(mx).replace(
        qpos=jnp.array([y0, z0 - R], jnp.float32),
        qvel=jnp.array([vy, vz], jnp.float32),
        ctrl=jnp.full(m.nu, ctrl, jnp.float32),
    )

    def body(d, _):
        y = d.qpos[0:1]
        friction, margin = terrain.contact_properties(tp, y)
        model = mx.replace(
            geom_friction=mx.geom_friction.at[1:2].set(friction),
            geom_margin=mx.geom_margin.at[1].set(margin[0]),
        )
        d = mjx.step(model, d)
        return d, (d.qpos[0], d.qpos[1] + R, d.qvel[1])

    _, out = jax.jit(lambda d: jax.lax.scan(body, d, None, length=n))(d)
    return [np.asarray(o, np.float64) for o in out]


@pytest.mark.parametrize("surface", ["ground", "mud"])
def test_dropped_foot_rebounds_with_restitution_at_most_02(surface):
    start = 100.0 if surface == "ground" else -100.0
    tp = terrain.TerrainParams.from_config(CFG.terrain).replace(mud_start=jnp.float32(start))
    bottom = 0.0 if surface == "ground" else -CFG.terrain.mud_depth
    m = _sphere_model(CFG)
    # Released 1 mm above its surface, falling at 1 m/s.
    _, z, vz = _run(m, tp, bottom + R + 1e-3, 0.0, -1.0, 0.0, 200)
    impact = 1.0
    rebound = max(0.0, vz.max())
    assert rebound / impact <= 0.2, (surface, rebound)
    # It comes to rest on its surface (the mud's firm bottom), within 1 mm.
    assert abs(z[-1] - (bottom + R)) < 1e-3, (surface, z[-1])


_SLIDE_KICK = pytest.mark.xfail(
    strict=True,
    reason="known artefact, not fixed: MuJoCo's soft elliptic-cone contact kicks a ball sliding at 1 m/s up "
    "by ~2 mm on flat ground and ~6 mm above the transition ramp (2 m/s: 10 cm); walking feet slip at "
    "< 0.5 m/s",
)


@pytest.mark.parametrize("speed", [0.05, 0.2, pytest.param(1.0, marks=_SLIDE_KICK)])
def test_foot_dragged_from_mud_onto_ground_gains_no_height(speed):
    """Mud for y < 0, ground beyond: a ball resting on the mud's bottom is pulled onto firm ground;
    it climbs the transition ramp but never rises more than 2 mm above the ground surface or the
    ramp (no energy from the terrain; the elliptic cone's sliding friction alone hops a ball sliding
    on flat ground by 1-2 mm at 0.2-1 m/s, so 2 mm is the contact's own noise floor)."""
    tp = terrain.TerrainParams.from_config(CFG.terrain).replace(
        mud_start=jnp.float32(-100.0), mud_end=jnp.float32(0.0)
    )
    m = _sphere_model(CFG, slide_y_kv=2000.0)
    y0 = -0.3
    start = float(terrain.contact_properties(tp, jnp.array([y0]))[1][0])  # the firm surface at y0
    n = int((0.9 / speed) / CFG.sim.sim_dt)  # to y = 0.6 m, past the ramp
    y, z, vz = _run(m, tp, start + R, speed, 0.0, speed, n, y0=y0)
    assert y[-1] > 0.55  # it crossed the transition
    lowest = z - R  # the ball's lowest point
    surface = np.asarray(terrain.contact_properties(tp, jnp.asarray(y, jnp.float32))[1])  # firm surface
    assert lowest.max() < 2e-3, (speed, lowest.max())  # never above the ground surface (+2 mm)
    assert (lowest - surface).max() < 2e-3, (speed, (lowest - surface).max())  # nor above the ramp


def test_contact_damping_over_the_one_step_limit_is_refused():
    with pytest.raises(ConfigError, match=r"terrain.contact_damping=250.0: over-corrects .* at most 210.5"):
        sm.load_config("default", ["terrain.contact_damping=250"])
    with pytest.raises(ConfigError, match="terrain.contact_damping=100.0: over-corrects"):
        sm.load_config("default", ["sim.sim_dt=0.02", "sim.ctrl_dt=1.0"])
    sm.load_config("default", ["terrain.contact_damping=210"])  # just under 1 / (0.005 x 0.95)
    assert CFG.terrain.contact_damping <= terrain.max_stable_damping(CFG.sim.sim_dt)
