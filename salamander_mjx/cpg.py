"""Ijspeert et al. (2007) CPG of eq. (6)-(8): 16 body + 4 limb phase oscillators, 26 parameters.

Oscillators: 0-7 left body (head to tail), 8-15 right body, 16-19 limbs (LF, RF, LH, RH).

    theta_dot_i = 2 pi nu_i + sum_j r_j w_ij sin(theta_j - theta_i - phi_ij)
    r_ddot_i    = rho (rho / 4 (R_i - r_i) - r_dot_i)
    x_i         = r_i (1 + cos theta_i)

Sign convention of the phase biases. Table 1 gives one (w, phi) per coupling kind; a connection
from sender s to receiver i with bias phi contributes r_s w sin(theta_s - theta_i + phi) to
theta_dot_i, i.e. phi_is = -phi in eq. (6): at lock theta_i = theta_s + phi, the receiver is ahead
of the sender by phi. With the downwards bias -0.783 each caudal oscillator lags its rostral
neighbour by 0.783 rad, so the wave travels head to tail (tested in tests/test_cpg.py). Pairs
coupled both ways carry +phi one way and -phi the other (`_connections`), so every locked phase
difference equals its bias and the coupling leaves the frequency at 2 pi nu.

Drive: nu = gate(d) (c_v1 d + c_v0), R = gate(d) (c_R1 d + c_R0) with separate (c_1, c_0) and
saturation thresholds for body and limb oscillators; gate is 1 inside [d_low, d_high] and 0
outside ("hard"), or a product of two sigmoids of width `gate_width` ("smooth", differentiable).

Joint setpoints: body joint k (head to tail) is driven by body pair `BODY_JOINT_PAIR[k]`:
Theta_k = eps_k (x_left - x_right); the girdle pairs 1 and 5 (0-based, where the limbs attach)
drive no joint and only couple. Limb setpoint Theta = g theta (one turn per oscillator cycle).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from salamander_mjx.config import CPGConfig

N_BODY_OSC = 16
N_LIMB_OSC = 4
N_OSC = N_BODY_OSC + N_LIMB_OSC
N_PARAMS = 26
TWO_PI = 2.0 * np.pi

PARAM_NAMES: tuple[str, ...] = (
    "eps_1",
    "eps_2",
    "eps_3",
    "eps_4",
    "eps_5",
    "eps_6",
    "rho",
    "drive",
    "body_cv1",
    "body_cv0",
    "limb_cv1",
    "limb_cv0",
    "body_cR1",
    "body_cR0",
    "limb_cR1",
    "limb_cR0",
    "w_body_down",
    "phi_body_down",
    "w_body_up",
    "phi_body_up",
    "w_contralateral",
    "phi_contralateral",
    "w_limb_to_body",
    "phi_limb_to_body",
    "w_within_limb",
    "phi_within_limb",
)
"""The 26 CPG parameters in Table 1 order."""

PAPER_GROUND = np.array(
    [
        0.500,
        0.600,
        0.700,
        0.799,
        0.899,
        1.00,
        19.995,
        3.01,
        0.199,
        0.301,
        0.199,
        0.0,
        0.065,
        0.196,
        0.1305,
        0.1306,
        10.00,
        -0.7833,
        9.998,
        0.784,
        10.001,
        3.137,
        30.006,
        3.135,
        10.001,
        3.136,
    ],
    dtype=np.float32,
)
"""Table 1, firm-ground column, physical units."""

PAPER_MUD = np.array(
    [
        0.524,
        0.627,
        0.732,
        0.837,
        0.942,
        1.04,
        20.96,
        2.49,
        0.21,
        0.314,
        0.19,
        0.0,
        0.068,
        0.205,
        0.128,
        0.128,
        10.47,
        -0.675,
        10.3,
        0.7,
        10.3,
        3.137,
        31.33,
        3.10,
        10.461,
        2.76,
    ],
    dtype=np.float32,
)
"""Table 1, mud column, physical units."""

# Physical range of each parameter; the action a in [-1, 1] maps affinely onto [low, high].
# Every range contains both Table 1 columns (tested).
_RANGES = {
    **{f"eps_{k}": (0.0, 1.5) for k in range(1, 7)},  # body amplitude gain [rad / osc. unit]
    "rho": (5.0, 40.0),  # amplitude convergence rate [1/s]
    "drive": (0.5, 5.5),  # drive d [-]; body saturates outside [1, 5], limbs outside [1, 3.5]
    "body_cv1": (0.0, 0.4),
    "body_cv0": (0.0, 0.6),  # nu = c1 d + c0 [Hz]
    "limb_cv1": (0.0, 0.4),
    "limb_cv0": (-0.2, 0.4),
    "body_cR1": (0.0, 0.15),
    "body_cR0": (0.0, 0.4),  # R = c1 d + c0 [-]
    "limb_cR1": (0.0, 0.3),
    "limb_cR0": (0.0, 0.3),
    "w_body_down": (0.0, 20.0),
    "phi_body_down": (-np.pi, np.pi),  # [1/s], [rad]
    "w_body_up": (0.0, 20.0),
    "phi_body_up": (-np.pi, np.pi),
    "w_contralateral": (0.0, 20.0),
    "phi_contralateral": (-np.pi, np.pi),
    "w_limb_to_body": (0.0, 60.0),
    "phi_limb_to_body": (-np.pi, np.pi),
    "w_within_limb": (0.0, 20.0),
    "phi_within_limb": (-np.pi, np.pi),
}
PARAM_LOW = np.array([_RANGES[n][0] for n in PARAM_NAMES], dtype=np.float32)
PARAM_HIGH = np.array([_RANGES[n][1] for n in PARAM_NAMES], dtype=np.float32)

BODY_JOINT_PAIR = np.array([0, 2, 3, 4, 6, 7])
"""Body oscillator pair (0-7) driving each body joint, head to tail; pairs 1 and 5 are girdles."""

# Coupling kinds, in Table 1 order.
DOWN, UP, CONTRA, LIMB_TO_BODY, WITHIN_LIMB = range(5)


def _connections() -> np.ndarray:
    """(sender, receiver, kind, sign) rows of the coupling graph.

    sign is the sign of the kind's phase bias on this connection: a pair coupled both ways
    (contralateral body pairs, within-limb pairs) carries +phi one way and -phi the other
    (phi_ji = -phi_ij, Ijspeert 2007), so the locked phase difference equals the bias and the
    coupling does not shift the common frequency. (The same bias both ways is frustrated unless
    phi is 0 or pi: with Table 1's mud bias 2.76 it slows each limb by 2 w R sin(2.76) = 3.5 rad/s,
    more than its own 2 pi nu = 3.0 rad/s, and the limbs turned backwards.) The body's
    downwards/upwards pair is already antisymmetric through its two Table 1 biases.
    """
    rows = []
    for side in (0, 8):
        for k in range(7):
            rows.append((side + k, side + k + 1, DOWN, 1))
            rows.append((side + k + 1, side + k, UP, 1))
    for k in range(8):  # left -> right +phi (the right side ahead by phi), right -> left -phi
        rows.append((k, k + 8, CONTRA, 1))
        rows.append((k + 8, k, CONTRA, -1))
    # limb -> body, one way: fore limbs to the front half, hind limbs to the rear half, own side.
    limb_targets = {16: range(0, 4), 17: range(8, 12), 18: range(4, 8), 19: range(12, 16)}
    for limb, targets in limb_targets.items():
        rows += [(limb, b, LIMB_TO_BODY, 1) for b in targets]
    # within limbs, both ways: LF -> RF, LH -> RH (left-right) and LF -> LH, RF -> RH (fore-hind)
    # carry +phi (the receiver ahead by phi), the reverse connections -phi. The four-limb loop is
    # consistent: RF and LH lead LF by phi, RH leads it by 2 phi.
    for a, b in ((16, 17), (18, 19), (16, 18), (17, 19)):
        rows += [(a, b, WITHIN_LIMB, 1), (b, a, WITHIN_LIMB, -1)]
    return np.array(rows, dtype=np.int32)


CONNECTIONS = _connections()
# KIND_MASK[k, i, j] = 1 where oscillator i receives from j through coupling kind k;
# BIAS_SIGN[k, i, j] = the sign of kind k's phase bias on that connection (0 where none).
KIND_MASK = np.zeros((5, N_OSC, N_OSC), np.float32)
BIAS_SIGN = np.zeros((5, N_OSC, N_OSC), np.float32)
for _s, _r, _k, _sign in CONNECTIONS:
    KIND_MASK[_k, _r, _s] = 1.0
    BIAS_SIGN[_k, _r, _s] = float(_sign)


# The coupling as incoming edges: oscillator i receives from INCOMING[i, m] (m < MAX_INCOMING; at
# most 4: two body neighbours, the contralateral partner and a limb), through kind INCOMING_KIND
# with bias sign INCOMING_SIGN; INCOMING_MASK is 0 for unused slots (which point at i itself).
MAX_INCOMING = int(max(np.sum(CONNECTIONS[:, 1] == i) for i in range(N_OSC)))
INCOMING = np.tile(np.arange(N_OSC, dtype=np.int32)[:, None], (1, MAX_INCOMING))
INCOMING_KIND = np.zeros((N_OSC, MAX_INCOMING), np.int32)
INCOMING_SIGN = np.zeros((N_OSC, MAX_INCOMING), np.float32)
INCOMING_MASK = np.zeros((N_OSC, MAX_INCOMING), np.float32)
for _s, _r, _k, _sign in CONNECTIONS:
    _m = int(INCOMING_MASK[_r].sum())
    INCOMING[_r, _m], INCOMING_KIND[_r, _m], INCOMING_SIGN[_r, _m], INCOMING_MASK[_r, _m] = _s, _k, _sign, 1.0


class CPGState(NamedTuple):
    """Oscillator state; every field [20] (or [..., 20] batched)."""

    phase: jax.Array  # theta [rad], wrapped to [0, 2 pi)
    amplitude: jax.Array  # r [-]
    amplitude_rate: jax.Array  # r_dot [1/s]


class Unpacked(NamedTuple):
    """The 26 parameters as the arrays the ODE uses (shapes for one env; `derivative`, `step`,
    `body_setpoints` and `limb_phase` also take every field and state with batch axes after the
    oscillator axis, e.g. nu [20, num_envs], the layout `SalamanderEnv.step_batch` uses)."""

    eps: jax.Array  # [6]
    rho: jax.Array  # []
    nu: jax.Array  # [20] intrinsic frequencies [Hz] after saturation
    R: jax.Array  # [20] target amplitudes after saturation
    w_in: jax.Array  # [20, MAX_INCOMING] weight of each incoming edge (INCOMING; 0: unused slot)
    phi_in: jax.Array  # [20, MAX_INCOMING] phase bias of each incoming edge [rad]


def to_action(params) -> jax.Array:
    """Physical parameters [..., 26] -> normalized action in [-1, 1] (affine, PARAM_LOW/HIGH)."""
    p = jnp.asarray(params, jnp.float32)
    return 2.0 * (p - PARAM_LOW) / (PARAM_HIGH - PARAM_LOW) - 1.0


def from_action(action) -> jax.Array:
    """Normalized action [..., 26] -> physical parameters; the action is clipped to [-1, 1]."""
    a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
    return PARAM_LOW + 0.5 * (a + 1.0) * (PARAM_HIGH - PARAM_LOW)


def drive_gate(d: jax.Array, low: float, high: float, cfg: CPGConfig) -> jax.Array:
    """Saturation gate in [0, 1]: 1 for low <= d <= high, 0 outside (smooth: sigmoid edges)."""
    if cfg.saturation == "hard":
        return ((d >= low) & (d <= high)).astype(jnp.float32)
    w = cfg.gate_width
    return jax.nn.sigmoid((d - low) / w) * jax.nn.sigmoid((high - d) / w)


def unpack(params: jax.Array, cfg: CPGConfig) -> Unpacked:
    """Split a physical parameter vector [26] into the ODE's arrays (drive -> nu, R)."""
    p = jnp.asarray(params, jnp.float32)
    eps, rho, d = p[0:6], p[6], p[7]
    gb = drive_gate(d, cfg.body_d_low, cfg.body_d_high, cfg)
    gl = drive_gate(d, cfg.limb_d_low, cfg.limb_d_high, cfg)
    nu_body = gb * (p[8] * d + p[9])
    nu_limb = gl * (p[10] * d + p[11])
    R_body = gb * (p[12] * d + p[13])
    R_limb = gl * (p[14] * d + p[15])
    nu = jnp.concatenate([jnp.full(16, nu_body), jnp.full(4, nu_limb)])
    R = jnp.concatenate([jnp.full(16, R_body), jnp.full(4, R_limb)])
    w, phi = p[16:26:2], p[17:26:2]
    w_in = w[INCOMING_KIND] * INCOMING_MASK
    phi_in = phi[INCOMING_KIND] * INCOMING_SIGN
    return Unpacked(eps, rho, nu, R, w_in, phi_in)


def coupling_matrices(params) -> tuple[np.ndarray, np.ndarray]:
    """The coupling of eq. (6) as dense matrices: weights W [20, 20] and phase biases PHI [20, 20]
    (receiver x sender; 0 where no edge), from a physical parameter vector [26]. The ODE uses the
    edge lists (`INCOMING`); this form is for reading and for independent reference code."""
    p = np.asarray(params, np.float64)
    w, phi = p[16:26:2], p[17:26:2]
    return np.einsum("k,kij->ij", w, KIND_MASK), np.einsum("k,kij->ij", phi, BIAS_SIGN)


def derivative(u: Unpacked, s: CPGState) -> CPGState:
    """Time derivative of the oscillator state, eq. (6)."""
    th, r, rd = s
    # sum_j W_ij r_j sin(theta_j - theta_i + phi_ij) over the (at most 4) incoming edges of each
    # oscillator rather than the 20 x 20 matrix (80 sines instead of 400: the CPG was the costliest
    # part of a batched substep with the C backend). Indexing is on the leading (oscillator) axis,
    # so batch axes may follow it.
    coupling = 0.0
    for m in range(MAX_INCOMING):
        src = INCOMING[:, m]
        coupling = coupling + u.w_in[:, m] * r[src] * jnp.sin(th[src] - th + u.phi_in[:, m])
    th_dot = TWO_PI * u.nu + coupling
    r_ddot = u.rho * (0.25 * u.rho * (u.R - r) - rd)
    return CPGState(th_dot, rd, r_ddot)


def step(u: Unpacked, s: CPGState, dt: float, integrator: str = "rk4") -> CPGState:
    """Advance the CPG by dt [s] (RK4 or forward Euler); the phase is wrapped to [0, 2 pi)."""
    add = lambda a, b, h: CPGState(*(x + h * y for x, y in zip(a, b)))  # noqa: E731
    if integrator == "euler":
        out = add(s, derivative(u, s), dt)
    else:
        k1 = derivative(u, s)
        k2 = derivative(u, add(s, k1, 0.5 * dt))
        k3 = derivative(u, add(s, k2, 0.5 * dt))
        k4 = derivative(u, add(s, k3, dt))
        out = CPGState(*(x + dt / 6.0 * (a + 2 * b + 2 * c + e) for x, a, b, c, e in zip(s, k1, k2, k3, k4)))
    return out._replace(phase=jnp.mod(out.phase, TWO_PI))


def initial_state() -> CPGState:
    """The env's initial CPG state: amplitudes 0 at rest, right body side and a trot pattern of
    the limbs in antiphase (deterministic; the couplings lock the rest within a few cycles)."""
    phase = np.zeros(N_OSC, np.float32)
    phase[8:16] = np.pi
    phase[16:20] = [0.0, np.pi, np.pi, 0.0]  # LF, RF, LH, RH: diagonal pairs in phase
    z = jnp.zeros(N_OSC, jnp.float32)
    return CPGState(jnp.asarray(phase), z, z)


def output(s: CPGState) -> jax.Array:
    """Oscillator outputs x_i = r_i (1 + cos theta_i), [20]."""
    return s.amplitude * (1.0 + jnp.cos(s.phase))


def body_setpoints(u: Unpacked, s: CPGState) -> jax.Array:
    """Body joint setpoints Theta_k = eps_k (x_left - x_right), head to tail, [6] rad (eq. 7)."""
    x = output(s)
    pairs = jnp.asarray(BODY_JOINT_PAIR)
    return u.eps * (x[pairs] - x[pairs + 8])


def limb_phase(s: CPGState, gain: float = 1.0) -> jax.Array:
    """Wrapped limb setpoints g theta_i mod 2 pi for the 4 limbs, [4] rad (eq. 8)."""
    return jnp.mod(gain * s.phase[16:20], TWO_PI)


def wrap_angle(a: jax.Array) -> jax.Array:
    """Wrap angles to [-pi, pi)."""
    return jnp.mod(a + np.pi, TWO_PI) - np.pi


def simulate(params, duration_s: float, dt_s: float, cfg: CPGConfig | None = None):
    """Open-loop CPG from the env's initial state.

    Args:
      params: physical CPG parameters [26] (Table 1 order).
      duration_s: length of the run [s].
      dt_s: integration step [s].
      cfg: saturation and integrator settings (default: CPGConfig()).
    Returns:
      t: [T] times [s] (t[0] = 0 is the initial state).
      sp: [T, 10] joint setpoints [rad]: 6 body then 4 limb; limb setpoints cumulative (unwrapped).
    """
    cfg = cfg or CPGConfig()
    n = int(round(duration_s / dt_s))
    t, sp, _ = _simulate(jnp.asarray(params, jnp.float32), n, float(dt_s), cfg)
    t, sp = np.asarray(t), np.asarray(sp).copy()
    sp[:, 6:] = np.unwrap(sp[:, 6:], axis=0)
    return t, sp


def _simulate_impl(params, n, dt, cfg):
    u = unpack(params, cfg)

    def body(s, _):
        s = step(u, s, dt, cfg.integrator)
        return s, (body_setpoints(u, s), limb_phase(s, cfg.limb_gain), s.phase)

    s0 = initial_state()
    _, (b, limb, ph) = jax.lax.scan(body, s0, None, length=n)
    b = jnp.concatenate([body_setpoints(u, s0)[None], b])
    limb = jnp.concatenate([limb_phase(s0, cfg.limb_gain)[None], limb])
    ph = jnp.concatenate([s0.phase[None], ph])
    t = jnp.arange(n + 1, dtype=jnp.float32) * dt
    return t, jnp.concatenate([b, limb], axis=1), ph


_simulate = jax.jit(_simulate_impl, static_argnums=(1, 2, 3))


def simulate_phases(params, duration_s: float, dt_s: float, cfg: CPGConfig | None = None):
    """Like `simulate` but returns (t [T], phases [T, 20] unwrapped) for analysis and tests."""
    cfg = cfg or CPGConfig()
    n = int(round(duration_s / dt_s))
    t, _, ph = _simulate(jnp.asarray(params, jnp.float32), n, float(dt_s), cfg)
    return np.asarray(t), np.unwrap(np.asarray(ph, np.float64), axis=0)
