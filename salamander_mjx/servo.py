"""The servos' torque-speed envelope: a DC servo cannot drive a joint faster than its no-load speed.

MuJoCo's position actuator applies tau = kp (ctrl - q) - kv qdot, clamped to +-T (`robot.body_torque`,
`robot.limb_torque`): a clamp on torque alone lets a servo deliver T at any speed, so a random gait
can whip a 0.5 kg link to 50 rad/s on hundreds of watts (docs/model.md, "Servo speed limit"). A real
servo's motor has a back-EMF: the torque it can apply in the direction the joint turns falls with
speed. Here, with w_r `robot.servo_rated_speed` and w_0 `robot.servo_no_load_speed`:

    available(w) = T                                 for |w| <= w_r
                 = T (w_0 - |w|) / (w_0 - w_r)       for w_r < |w| < w_0
                 = 0                                 for |w| >= w_0

in the direction of w (motoring); against it (braking) the full T stays available. Where the PD
torque, clamped to +-T, exceeds what is available, the target is moved so that the actuator's own
law gives exactly the available torque (ctrl' = q + (tau' + kv qdot) / kp); elsewhere ctrl is
untouched (bit for bit). The law is applied before each physics step: here in JAX (the MJX
backend, differentiable almost everywhere) and in its Numba twin for the C backend
(`hostlaws._servo`, checked against this one in tests/test_hostlaws.py). `servo_no_load_speed = 0`
switches it off (course v2).
"""

from __future__ import annotations

import jax.numpy as jnp


def available_torque(speed, torque, rated_speed: float, no_load_speed: float):
    """Torque [N m] a servo can apply in the direction it turns at joint speed `speed` [rad/s]
    (any shape; `torque` its limit, broadcastable)."""
    frac = jnp.clip((no_load_speed - jnp.abs(speed)) / (no_load_speed - rated_speed), 0.0, 1.0)
    return torque * frac


def limit_speed(ctrl, q, qdot, kp, kv, torque, rated_speed: float, no_load_speed: float):
    """Position targets [n_act] whose PD torque respects the torque-speed envelope.

    Args: ctrl [n_act] targets [rad]; q, qdot [n_act] joint angles [rad] and speeds [rad/s]; kp, kv,
    torque [n_act] the actuators' gains and torque limits; rated_speed, no_load_speed [rad/s]
    (module docstring; no_load_speed 0: returns ctrl unchanged).
    """
    if no_load_speed <= 0.0:
        return ctrl
    tau = kp * (ctrl - q) - kv * qdot
    cap = available_torque(qdot, torque, rated_speed, no_load_speed)
    hi = jnp.where(qdot > 0.0, cap, torque)
    lo = jnp.where(qdot < 0.0, -cap, -torque)
    # Only where the envelope is tighter than the actuator's own +-T clamp (which MuJoCo applies).
    bind = (jnp.minimum(tau, torque) > hi) | (jnp.maximum(tau, -torque) < lo)
    return jnp.where(bind, q + (jnp.clip(tau, lo, hi) + kv * qdot) / kp, ctrl)
