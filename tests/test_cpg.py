"""CPG against analytic results (eq. 6-8) and its parameter mapping."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from salamander_mjx import cpg
from salamander_mjx.config import CPGConfig

CFG = CPGConfig()


def _run(params, n, dt, s0=None, cfg=CFG):
    u = cpg.unpack(jnp.asarray(params), cfg)

    def body(s, _):
        s = cpg.step(u, s, dt, cfg.integrator)
        return s, s

    s0 = cpg.initial_state() if s0 is None else s0
    _, traj = jax.lax.scan(body, s0, None, length=n)
    return u, traj


def _uncoupled(params):
    p = np.array(params, np.float32)
    p[16::2] = 0.0  # all coupling weights 0
    return p


def test_uncoupled_frequency_equals_nu():
    p = _uncoupled(cpg.PAPER_GROUND)
    dt, n = 0.001, 10000
    u, traj = _run(p, n, dt)
    ph = np.unwrap(np.asarray(traj.phase, np.float64), axis=0)
    rate = (ph[-1] - ph[0]) / ((n - 1) * dt) / (2 * np.pi)  # [Hz]
    nu = np.asarray(u.nu)
    np.testing.assert_allclose(rate, nu, rtol=1e-4)
    d = 3.01
    np.testing.assert_allclose(nu[0], 0.199 * d + 0.301, rtol=1e-5)  # body
    np.testing.assert_allclose(nu[16], 0.199 * d + 0.0, rtol=1e-5)  # limb: 0.599 Hz (cpg.md)


@pytest.mark.parametrize("dt", [0.005, 0.0025])
def test_amplitude_critically_damped(dt):
    p = _uncoupled(cpg.PAPER_GROUND)
    n = int(1.0 / dt)
    u, traj = _run(p, n, dt)
    t = dt * np.arange(1, n + 1)
    a = float(p[6])
    R = float(u.R[0])
    exact = R - R * (1 + a * t / 2) * np.exp(-a * t / 2)  # r0 = 0, r_dot0 = 0, double root -a/2
    r = np.asarray(traj.amplitude[:, 0])
    assert np.max(np.abs(r - exact)) < 1e-5
    assert r.max() <= R + 1e-6  # no overshoot


def test_rk4_error_is_fourth_order():
    p = _uncoupled(cpg.PAPER_GROUND)
    errs = []
    for dt in (0.05, 0.025):
        n = int(0.4 / dt)
        u, traj = _run(p, n, dt)
        a, R, t = float(p[6]), float(u.R[0]), dt * np.arange(1, n + 1)
        exact = R - R * (1 + a * t / 2) * np.exp(-a * t / 2)
        errs.append(np.max(np.abs(np.asarray(traj.amplitude[:, 0], np.float64) - exact)))
    assert errs[1] > 1e-6  # well above float32 round-off, so the ratio measures the method
    assert errs[0] / errs[1] > 10  # ~16 for 4th order, 2 for Euler


def _locked_phases(params, seconds=20.0, dt=0.002):
    t, ph = cpg.simulate_phases(params, seconds, dt)
    return ph[-1]


def test_body_chain_lags_equal_biases_and_wave_goes_head_to_tail():
    p = np.array(cpg.PAPER_GROUND)
    p[22] = 0.0  # no limb-to-body coupling: the body chain alone
    ph = _locked_phases(p)
    lag = np.mod(ph[0:7] - ph[1:8], 2 * np.pi)  # rostral minus caudal, left side
    np.testing.assert_allclose(lag, 0.7835, atol=2e-3)  # between -phi_down and phi_up
    lag_r = np.mod(ph[8:15] - ph[9:16], 2 * np.pi)
    np.testing.assert_allclose(lag_r, 0.7835, atol=2e-3)
    # Head leads: the body wave travels from head to tail.
    assert np.all(lag > 0) and np.all(lag < np.pi)


def test_left_right_antiphase_and_limb_trot():
    ph = _locked_phases(cpg.PAPER_GROUND)
    lr = np.mod(ph[8:16] - ph[0:8], 2 * np.pi)
    np.testing.assert_allclose(lr, np.pi, atol=0.02)
    limb = np.mod(ph[16:20] - ph[16], 2 * np.pi)  # LF, RF, LH, RH
    np.testing.assert_allclose(limb[[1, 2]], np.pi, atol=0.02)
    np.testing.assert_allclose(np.cos(limb[3]), 1.0, atol=1e-3)  # diagonal pair in phase


def test_locked_frequency_follows_limbs():
    """cpg.md sanity figure: with Table 1 ground parameters everything locks near 0.60 Hz."""
    t, ph = cpg.simulate_phases(cpg.PAPER_GROUND, 30.0, 0.002)
    k = len(t) // 2
    f = (ph[-1] - ph[k]) / (t[-1] - t[k]) / (2 * np.pi)
    np.testing.assert_allclose(f, f[16], rtol=1e-3)
    assert 0.55 < f[16] < 0.65


@pytest.mark.parametrize(
    "d, body_on, limb_on", [(0.5, False, False), (2.0, True, True), (4.0, True, False), (5.5, False, False)]
)
def test_drive_saturation(d, body_on, limb_on):
    for cfg in (CPGConfig(saturation="hard"), CPGConfig(saturation="smooth")):
        p = np.array(cpg.PAPER_GROUND)
        p[7] = d
        u = cpg.unpack(jnp.asarray(p), cfg)
        nu, R = np.asarray(u.nu), np.asarray(u.R)
        tol = 1e-6 if cfg.saturation == "hard" else 1e-4
        assert (nu[0] > 0.1) == body_on and (abs(nu[0]) < tol) == (not body_on)
        assert (R[16] > 0.1) == limb_on and (abs(R[16]) < tol) == (not limb_on)
        if body_on:
            np.testing.assert_allclose(nu[0], p[8] * d + p[9], rtol=1e-4)


def test_smooth_gate_is_differentiable_across_threshold():
    g = jax.grad(lambda d: cpg.drive_gate(d, 1.0, 3.5, CFG))(jnp.float32(3.5))
    assert np.isfinite(g) and g < 0


def test_table_columns_and_action_mapping():
    assert len(cpg.PARAM_NAMES) == 26 and cpg.PAPER_GROUND.shape == (26,) == cpg.PAPER_MUD.shape
    for col in (cpg.PAPER_GROUND, cpg.PAPER_MUD):
        a = np.asarray(cpg.to_action(col))
        assert np.all(a > -1) and np.all(a < 1)
        np.testing.assert_allclose(np.asarray(cpg.from_action(a)), col, atol=1e-5)
    np.testing.assert_allclose(np.asarray(cpg.from_action(np.full(26, -1.0))), cpg.PARAM_LOW)
    np.testing.assert_allclose(np.asarray(cpg.from_action(np.full(26, 5.0))), cpg.PARAM_HIGH)  # clipped


def test_body_setpoints_amplitude_grows_with_eps():
    t, sp = cpg.simulate(cpg.PAPER_GROUND, 20.0, 0.005)
    amp = 0.5 * (sp[-1000:, :6].max(0) - sp[-1000:, :6].min(0))
    R = 0.065 * 3.01 + 0.196
    np.testing.assert_allclose(amp, 2 * R * cpg.PAPER_GROUND[:6], rtol=0.02)  # 0.39 ... 0.78 rad
    rate = (sp[-1, 6:] - sp[-1001, 6:]) / (t[-1] - t[-1001])
    # The within-limb biases are antisymmetric, so the limbs turn at their own 2 pi nu.
    P = cpg.PAPER_GROUND
    np.testing.assert_allclose(rate, 2 * np.pi * (P[10] * 3.01 + P[11]), rtol=2e-3)  # ~3.76 rad/s


def _rk4_numpy(params, n, dt):
    """float64 numpy reference of the same ODE (independent of the JAX code path)."""
    u = cpg.unpack(jnp.asarray(params), CFG)
    nu, R, rho = (np.asarray(x, np.float64) for x in (u.nu, u.R, u.rho))
    W, PHI = cpg.coupling_matrices(params)
    s0 = cpg.initial_state()
    th, r, rd = (np.asarray(x, np.float64) for x in s0)

    def f(th, r, rd):
        c = np.sum(W * r[None, :] * np.sin(th[None, :] - th[:, None] + PHI), axis=1)
        return 2 * np.pi * nu + c, rd, rho * (rho / 4 * (R - r) - rd)

    for _ in range(n):
        k1 = f(th, r, rd)
        k2 = f(*(x + 0.5 * dt * k for x, k in zip((th, r, rd), k1)))
        k3 = f(*(x + 0.5 * dt * k for x, k in zip((th, r, rd), k2)))
        k4 = f(*(x + dt * k for x, k in zip((th, r, rd), k3)))
        th, r, rd = (
            x + dt / 6 * (a + 2 * b + 2 * c + e) for x, a, b, c, e in zip((th, r, rd), k1, k2, k3, k4)
        )
    return th, r


def test_float32_accurate_over_60s_episode():
    """Wrapped float32 phases at the env's dt stay within 1e-3 rad of a float64 integration."""
    dt, n = 0.005, 12000
    _, traj = _run(cpg.PAPER_GROUND, n, dt)
    th64, r64 = _rk4_numpy(cpg.PAPER_GROUND, n, dt)
    err = np.abs(np.angle(np.exp(1j * (np.asarray(traj.phase[-1], np.float64) - th64))))
    assert err.max() < 1e-3, err.max()
    np.testing.assert_allclose(np.asarray(traj.amplitude[-1]), r64, atol=1e-5)


# ----- antisymmetric couplings (phi_ji = -phi_ij for pairs coupled both ways) -----------------
COLUMNS = {"ground": cpg.PAPER_GROUND, "mud": cpg.PAPER_MUD}
IDX = {n: i for i, n in enumerate(cpg.PARAM_NAMES)}


def _rates(params, seconds=30.0, dt=0.001):
    t, ph = cpg.simulate_phases(params, seconds, dt)
    k = len(t) // 2
    return (ph[-1] - ph[k]) / (t[-1] - t[k]), ph[-1]


def test_bidirectional_biases_are_antisymmetric():
    W, PHI = cpg.coupling_matrices(cpg.PAPER_MUD)
    both = (W > 0) & (W.T > 0)
    assert both.sum() == 2 * (14 + 8 + 4)  # body chain, contralateral, within-limb pairs
    for kind in (cpg.CONTRA, cpg.WITHIN_LIMB):  # one Table 1 bias: +phi one way, -phi back
        pair = (cpg.KIND_MASK[kind] > 0) & (cpg.KIND_MASK[kind].T > 0)
        assert pair.sum() == (16 if kind == cpg.CONTRA else 8)
        np.testing.assert_allclose(PHI[pair], -PHI.T[pair], atol=1e-6)
    # The body chain's two Table 1 biases (-0.675 down, 0.7 up) are nearly opposite.
    chain = (cpg.KIND_MASK[cpg.DOWN] > 0) | (cpg.KIND_MASK[cpg.UP] > 0)
    np.testing.assert_allclose(PHI[chain], -PHI.T[chain], atol=0.03)
    assert np.all(np.sign(PHI[chain]) == -np.sign(PHI.T[chain]))


@pytest.mark.parametrize("column", ["ground", "mud"])
def test_within_limb_locked_differences_equal_bias_and_frequency_is_2_pi_nu(column):
    p = COLUMNS[column]
    rate, ph = _rates(p)
    phi = float(p[IDX["phi_within_limb"]])
    rel = np.mod(ph[16:20] - ph[16], 2 * np.pi)  # LF, RF, LH, RH relative to LF
    np.testing.assert_allclose(rel, np.mod([0.0, phi, phi, 2 * phi], 2 * np.pi), atol=2e-3)
    nu_limb = p[IDX["limb_cv1"]] * p[IDX["drive"]] + p[IDX["limb_cv0"]]
    np.testing.assert_allclose(rate[16:20], 2 * np.pi * nu_limb, rtol=1e-3)


@pytest.mark.parametrize("column", ["ground", "mud"])
def test_contralateral_locked_difference_equals_bias_without_limb_drive(column):
    p = np.array(COLUMNS[column])
    p[IDX["w_limb_to_body"]] = 0.0  # the body network alone,
    p[IDX["phi_body_up"]] = -p[IDX["phi_body_down"]]  # with consistent chain biases
    rate, ph = _rates(p)
    lr = np.mod(ph[8:16] - ph[0:8], 2 * np.pi)
    np.testing.assert_allclose(lr, p[IDX["phi_contralateral"]], atol=2e-3)
    nu_body = p[IDX["body_cv1"]] * p[IDX["drive"]] + p[IDX["body_cv0"]]
    np.testing.assert_allclose(rate[:16], 2 * np.pi * nu_body, rtol=1e-3)


@pytest.mark.parametrize("column", ["ground", "mud"])
def test_body_wave_travels_head_to_tail_for_both_columns(column):
    _, ph = _rates(COLUMNS[column])
    for side in (0, 8):
        lag = np.mod(ph[side : side + 7] - ph[side + 1 : side + 8], 2 * np.pi)  # rostral minus caudal
        assert np.all(lag > 0.02) and np.all(lag < np.pi), lag


def test_paper_mud_limbs_turn_forward_at_079_of_ground():
    g, _ = _rates(cpg.PAPER_GROUND)
    m, _ = _rates(cpg.PAPER_MUD)
    assert np.all(m[16:20] > 0)
    np.testing.assert_allclose(m[16:20] / g[16:20], 0.79, rtol=0.03)
