"""jax.grad through the whole env step (CPG, servos, contacts, mud) over a short rollout, checked
against central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx.terrain import DEPTH_FIELDS
from salamander_mjx import gradients

N_STEPS = 10  # 0.1 s: contact is smooth enough over this horizon for gradients to match differences


@pytest.fixture(scope="module")
def progress_fns():
    # Differentiable mode: one solver iteration (MJX's while_loop is not reverse-differentiable)
    # and pyramidal cones (the elliptic cone's norm has a NaN gradient at zero slip).
    cfg = sm.load_config(
        "default",
        [
            "sim.backend=mjx",
            "sim.iterations=1",
            "sim.cone=pyramidal",
            "sim.ctrl_dt=0.01",
            "task.reset_phase_noise=0",
            "task.reset_limb_jitter=0",
        ],
    )
    # Shallow, unyielding mud (5 mm, course v2's model): the feet stand on its bottom, where the mud
    # friction acts, within 0.1 s (in the default 10 cm mud the mud's resistance still carries them).
    f = gradients.mud_progress(
        cfg, N_STEPS * cfg.sim.ctrl_dt, mud_start=-10.0, **{k: 0.005 for k in DEPTH_FIELDS}
    )

    def progress(params, mud_friction, mud_drag_foot):
        """Girdle progress [m] in 0.1 s of mud from the start line under fixed CPG params [26]."""
        return f(
            params, {"mud_friction": mud_friction, "mud_drag_foot": mud_drag_foot}, jax.random.PRNGKey(0)
        )

    x0 = (jnp.asarray(sm.cpg.PAPER_GROUND), jnp.float32(0.3), jnp.float32(8000.0))
    return jax.jit(progress), jax.jit(jax.grad(progress, argnums=(0, 1, 2))), x0


def test_grad_of_progress_is_finite_and_reaches_the_cpg_and_mud_parameters(progress_fns):
    _, grad, x0 = progress_fns
    g_params, g_mu, g_drag = (np.asarray(g) for g in grad(*x0))
    assert np.all(np.isfinite(g_params)) and np.isfinite(g_mu) and np.isfinite(g_drag)
    assert np.count_nonzero(g_params) >= 10, g_params
    assert g_mu != 0.0 and g_drag != 0.0


@pytest.mark.parametrize(
    "name, eps",
    [("drive", 0.02), ("limb_cv1", 0.01), ("mud_friction", 0.01), ("mud_drag_foot", 200.0)],
)
def test_grad_matches_central_finite_differences(progress_fns, name, eps):
    f, grad, x0 = progress_fns
    g = grad(*x0)
    if name in sm.cpg.PARAM_NAMES:
        i = sm.cpg.PARAM_NAMES.index(name)
        e = jnp.zeros(sm.cpg.N_PARAMS).at[i].set(eps)
        plus, minus = (x0[0] + e, *x0[1:]), (x0[0] - e, *x0[1:])
        analytic = float(g[0][i])
    else:
        k = {"mud_friction": 1, "mud_drag_foot": 2}[name]
        plus = tuple(x + eps if j == k else x for j, x in enumerate(x0))
        minus = tuple(x - eps if j == k else x for j, x in enumerate(x0))
        analytic = float(g[k])
    fd = (float(f(*plus)) - float(f(*minus))) / (2 * eps)
    assert abs(fd) > 0.0, (name, fd)
    assert abs(analytic - fd) <= 0.05 * abs(fd), (name, analytic, fd)


def test_outside_the_differentiable_mode_is_refused_in_one_line():
    with pytest.raises(ValueError, match="sim.backend='c'; jax.grad goes through the MJX backend only"):
        gradients.mud_progress(sm.load_config("default"), 0.1)  # the C backend, the default
    cfg = sm.load_config("default", ["sim.backend=mjx"])  # iterations 2, elliptic cones
    with pytest.raises(ValueError, match="sim.iterations=1 and sim.cone=pyramidal"):
        gradients.mud_progress(cfg, 0.1)
