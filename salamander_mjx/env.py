"""The salamander Brax env: CPG ODE, PD servos, MJX contact physics and mud in one jitted step.

This module owns the env's schema; nothing outside it indexes an observation by number:
  observation [7]  one-hot terrain kind under the fore girdle (3 slots: the env's `terrain_kinds`,
                   `task.terrain_kinds`: ground, mud and an optional third; `terrain_y`), then x, y [m]
                   and vx, vy [m/s] of the girdle midpoint (velocity averaged over the control
                   interval). Read it with `terrain_slot`, `on_terrain`, `on_ground`, `in_mud`,
                   `girdle_xy`, `girdle_y`, `girdle_velocity`.
  action [26]      the CPG parameters of Table 1 normalized to [-1, 1] (`ACTION_SPEC`,
                   `cpg.from_action`).
  outcome          `info["outcome"]`, an int32 code of `OUTCOMES` set on the step that ends an
                   episode (0 while it runs): bad_state > reached > left_side > behind > time_limit
                   when several hold at once.
  metrics          progress (girdle y [m]), speed [m/s], in_mud (0/1), drive (the CPG drive in
                   force), uprightness (`SalamanderEnv.uprightness`).
Reward (`task.reward`, see `task_reward`): "progress" (default), forward speed minus the rate of
moving away from the centre line; or "eq11", the paper's r = V cos(delta) - V |sin(delta)|.

`step` never leaves a non-finite value in an observation or reward: an env whose physics or CPG
state becomes non-finite or explodes (|qvel| > task.max_speed in any substep, or the girdle
moving faster than task.max_girdle_speed in any substep) ends with outcome bad_state and is reset in place to
the initial state; the other envs are untouched. Ordinary ends (target reached, left the course,
time limit) set `done`; `reset_done` restarts finished envs (the trainer's auto-reset), and
rollouts that record whole episodes simply keep stepping and read the outcome of the first end.
The time limit is reported as `info["time_limit"]` (truncation, not termination).

Brax's training wrappers work unchanged on it (`brax.training.agents.ppo` / `sac`, tests/test_compare.py):
the env's own bookkeeping uses info keys that Brax does not (`episode_step`, `time_limit`, not
Brax's `steps` and `truncation`), the previous girdle position is read from the observation, and
the physics time tells a fresh episode: a step that starts from `pipeline_state.time == 0` (after
`reset`, an in-place reset, or Brax's `AutoResetWrapper` putting back the first pipeline state and
observation) restarts the CPG from `info["start_cpg"]`, the oscillator state the episode began with.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

from salamander_mjx import constants as C
from salamander_mjx import cphysics, cpg, hostlaws, robot, servo, terrain
from salamander_mjx import config as config_lib
from salamander_mjx.config import Config, load_config

# ----- observation schema ------------------------------------------------------------------
OBS_SIZE = 7
_GROUND, _MUD = 0, 1  # terrain one-hot slots of the two kinds every course has (`task.terrain_kinds`)
_SLOTS = C.TERRAIN_SLOTS
_XY = slice(3, 5)
_VEL = slice(5, 7)


def make_observation(kind: jax.Array, xy: jax.Array, vel: jax.Array) -> jax.Array:
    """Observation [7] from the terrain kind (int: its slot, 0 ground, 1 mud, 2 the third kind), girdle
    xy [2] and velocity [2]."""
    onehot = jax.nn.one_hot(kind, _SLOTS, dtype=jnp.float32)
    return jnp.concatenate([onehot, xy, vel]).astype(jnp.float32)


def terrain_slot(obs: jax.Array) -> jax.Array:
    """[..] int32: the terrain kind's slot (its index in the env's `terrain_kinds`) in obs [.., 7]."""
    return jnp.argmax(obs[..., :_SLOTS], axis=-1).astype(jnp.int32)


def on_terrain(obs: jax.Array, slot: int) -> jax.Array:
    """[..] bool: the fore girdle is on the terrain kind of `slot` (obs [.., 7])."""
    return obs[..., slot] > 0.5


def on_ground(obs: jax.Array) -> jax.Array:
    """[..] bool: the fore girdle is on firm ground (obs [.., 7])."""
    return obs[..., _GROUND] > 0.5


def in_mud(obs: jax.Array) -> jax.Array:
    """[..] bool: the fore girdle is in mud (obs [.., 7])."""
    return obs[..., _MUD] > 0.5


def girdle_xy(obs: jax.Array) -> jax.Array:
    """[.., 2] girdle-midpoint position [m]."""
    return obs[..., _XY]


def girdle_y(obs: jax.Array) -> jax.Array:
    """[..] girdle-midpoint distance along the course (+y) [m]."""
    return obs[..., _XY.start + 1]


def girdle_velocity(obs: jax.Array) -> jax.Array:
    """[.., 2] girdle-midpoint velocity over the last control interval [m/s]."""
    return obs[..., _VEL]


# ----- episode outcomes ---------------------------------------------------------------------
OUTCOMES = ("running", "reached", "left_side", "behind", "bad_state", "time_limit")
"""`info["outcome"]` codes, by index: reached the target line; left the course sideways (|x| >
task.course_half_width); fell behind the start (y < -task.behind_limit); exploding physics
(reset in place); hit the time limit."""
RUNNING, REACHED, LEFT_SIDE, BEHIND, BAD_STATE, TIME_LIMIT = range(len(OUTCOMES))


# ----- action schema ------------------------------------------------------------------------
class ActionSpec(NamedTuple):
    """What the agent needs to know of the action: names, physical ranges, output heads."""

    names: tuple  # the 26 CPG parameters, Table 1 order
    low: np.ndarray  # [26] physical value at action -1
    high: np.ndarray  # [26] physical value at action +1
    tanh_heads: np.ndarray  # [26] bool: tanh output head (angle scalings eps_k); the rest sigmoid
    exploration: int  # the action the OU noise of ddpg.noise_mu / noise_sigma acts on (the drive)


ACTION_SPEC = ActionSpec(
    cpg.PARAM_NAMES,
    cpg.PARAM_LOW,
    cpg.PARAM_HIGH,
    np.array([n.startswith("eps_") for n in cpg.PARAM_NAMES]),
    cpg.PARAM_NAMES.index("drive"),
)


def task_reward(kind: str, xy: jax.Array, prev_xy: jax.Array, dt: float) -> jax.Array:
    """Reward of one control step [m/s] from the girdle midpoint before and after it [2] (m).

    "eq11": V cos(delta) - V |sin(delta)| with V the speed and delta the angle between the step's
      velocity and the target direction +y (the paper's eq. 11) = v_y - |v_x|.
    "progress": (dy - d|x|) / dt: forward speed minus the rate of moving away from the centre
      line x = 0. Over an episode it sums to (y - |x|) at the end minus at the start (divided by
      dt), so the lateral sway of the girdles within a gait cycle cancels instead of costing
      |v_x| at every step; a robot walking straight along the centre line gets the same as eq11.
    """
    if kind == "eq11":
        vel = (xy - prev_xy) / dt
        return vel[1] - jnp.abs(vel[0])
    if kind == "progress":
        return ((xy[1] - prev_xy[1]) - (jnp.abs(xy[0]) - jnp.abs(prev_xy[0]))) / dt
    raise ValueError(f"task.reward={kind!r}: allowed: 'progress', 'eq11'")


class SalamanderEnv(Env):
    """Salamander crossing firm ground into mud towards a target on +y.

    Args:
      config: a `Config` (default: `load_config("default")`).
    """

    def __init__(self, config: Config | None = None, **_unused):
        self.cfg = config if config is not None else load_config("default")
        self.mj_model: mujoco.MjModel = robot.build_model(self.cfg)
        # This process's first device (MJX's default, jax.devices()[0], belongs to process 0 when
        # several processes run one program: `runtime.setup_distributed`).
        self.mjx_model = mjx.put_model(self.mj_model, device=jax.local_devices()[0])
        self.idx = robot.Indices(self.mj_model)
        self.n_substeps = self.cfg.n_substeps
        self.ctrl_dt = self.n_substeps * self.cfg.sim.sim_dt
        self.terrain_default = terrain.TerrainParams.from_config(self.cfg.terrain)
        self.terrain_kinds: tuple[str, ...] = config_lib.terrain_kinds(self.cfg)
        """The terrain kinds of the observation's one-hot, in slot order (`task.terrain_kinds`)."""
        m = self.mj_model
        # Per actuator (ctrl order = idx.joint_qpos order: 6 body, 4 limbs): kp, kv, torque limit.
        self._servo = (
            np.asarray(m.actuator_gainprm[:, 0], np.float32),
            np.asarray(-m.actuator_biasprm[:, 2], np.float32),
            np.asarray(m.actuator_forcerange[:, 1], np.float32),
        )
        if self.cfg.sim.backend == "c" and jax.process_count() > 1:
            raise config_lib.ConfigError(
                f"sim.backend=c: runs in one process (its C batch steps this process's envs), not over "
                f"{jax.process_count()} processes; use sim.backend=mjx to run over several processes"
            )
        self.c_physics = (
            cphysics.CPhysics(self.mj_model, self.mjx_model, hostlaws.robot_tables(self),
                              self.idx.contact_geoms, self.cfg.sim.c_threads, self.cfg.cpg.integrator,
                              self.cfg.cpg.limb_gain)
            if self.cfg.sim.backend == "c"
            else None
        )
        mj_data = mujoco.MjData(self.mj_model)
        mujoco.mj_forward(self.mj_model, mj_data)
        self.init_qpos = np.array(mj_data.qpos, np.float32)
        # MJX's own data layout (static contact set); `_at_rest` fills in kinematics and inertia.
        # One jitted call, not MJX's ops one by one (eagerly each op is compiled on its own and too
        # fast to compile for the persistent cache: 22 s of every start-up, measured).
        self._init_data = jax.jit(self._at_rest)(
            mjx.make_data(self.mjx_model, device=jax.local_devices()[0]), jnp.asarray(self.init_qpos)
        )
        # Trace-time caches: JAX traces (and vmaps) a jitted function once per argument shapes and
        # reuses it in every later trace that calls it, so the start state and the physics substep,
        # which each appear in many traced functions (step, bad-state reset, rollouts, training
        # chunks), are traced once per env. XLA inlines the calls: the compiled code is the same.
        self._reset_traced = jax.jit(self._reset)
        self._physics_substep_traced = jax.jit(self._physics_substep_peak)

    def _at_rest(self, data: mjx.Data, qpos: jax.Array) -> mjx.Data:
        """`data` at rest at `qpos`: kinematics, centre of mass, cdof and the mass matrix (the mud
        forces of the first substep need them)."""
        data = data.replace(qpos=qpos, qvel=jnp.zeros_like(data.qvel))
        m = self.mjx_model
        return mjx.crb(m, mjx.com_pos(m, mjx.kinematics(m, data)))

    # ----- Brax Env interface -------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return OBS_SIZE

    @property
    def action_size(self) -> int:
        return cpg.N_PARAMS

    @property
    def backend(self) -> str:
        """Physics backend (Brax's name for the pipeline): `sim.backend`, "mjx" or "c"."""
        return self.cfg.sim.backend

    @property
    def dt(self) -> float:
        """Control interval [s]."""
        return self.ctrl_dt

    @property
    def action_spec(self) -> ActionSpec:
        """Names, physical ranges and output heads of the 26 actions."""
        return ACTION_SPEC

    def reset(self, rng: jax.Array, terrain_params: terrain.TerrainParams | None = None) -> State:
        """Initial state at the start line: the robot at rest, the CPG phases shifted at random
        (`task.reset_phase_noise`, `task.reset_limb_jitter`, from `rng`; 0 and 0 give the same
        start every time), each limb
        already at the angle of its oscillator's phase (so the servos do not swing the limbs round
        at t = 0) and the body lowered until its lowest foot or belly touches the ground.

        Args:
          rng: PRNG key.
          terrain_params: this env's terrain (default: from the config).
        """
        tp = self.terrain_default if terrain_params is None else terrain_params
        return self._reset_traced(rng, tp)

    def _reset(self, rng: jax.Array, tp: terrain.TerrainParams) -> State:
        k_next, k_phase = jax.random.split(rng)
        cs = cpg.initial_state()
        t = self.cfg.task
        if t.reset_phase_noise > 0 or t.reset_limb_jitter > 0:
            # Amplitudes start at 0, so a shifted phase moves no body joint at t = 0. The limbs keep
            # the trot pattern of `cpg.initial_state`, turned by a quarter turn either way (the
            # robot rests on its belly with its limbs sprawled), up to a jitter each.
            k_body, k_side, k_jitter = jax.random.split(k_phase, 3)
            noise, jitter = t.reset_phase_noise, t.reset_limb_jitter
            body = jax.random.uniform(k_body, (cpg.N_BODY_OSC,), jnp.float32, -noise, noise)
            side = jnp.where(jax.random.bernoulli(k_side), 0.5, -0.5) * jnp.pi * (noise > 0)
            limbs = side + jax.random.uniform(k_jitter, (cpg.N_LIMB_OSC,), jnp.float32, -jitter, jitter)
            cs = cs._replace(phase=jnp.mod(cs.phase + jnp.concatenate([body, limbs]), 2.0 * jnp.pi))
        data = self._start_pose(cs)
        xy = self._girdle_xy(data)
        info = {
            "cpg": cs,
            "terrain": tp,
            "params": jnp.zeros(cpg.N_PARAMS, jnp.float32),
            "start_cpg": cs,  # the oscillators at t = 0, for a restart from an outside auto-reset
            "episode_step": jnp.int32(0),
            "time_limit": jnp.float32(0.0),
            "reached": jnp.float32(0.0),
            "bad_state": jnp.float32(0.0),
            "outcome": jnp.int32(RUNNING),
            "rng": k_next,  # the next reset of this env draws from here
        }
        obs = self._obs(tp, data, xy, jnp.zeros(2, jnp.float32))
        zero = jnp.float32(0.0)
        metrics = {
            "progress": xy[1],
            "speed": zero,
            "in_mud": self._in_mud(tp, data),
            "drive": zero,
            "uprightness": self.uprightness(data),
        }
        return State(data, obs, zero, zero, metrics, info)

    def reset_done(self, state: State) -> State:
        """Auto-reset (one env): a finished episode (`done`) restarts at the start line from the
        env's own key, on the same terrain; a running one is returned unchanged. vmap it for a
        batch."""
        fresh = self.reset(state.info["rng"], state.info["terrain"])
        return jax.tree.map(lambda f, c: jnp.where(state.done > 0, f, c), fresh, state)

    def pretrain_dataset(self, n: int, key: jax.Array):
        """The supervised pre-training set of Sect. 3.1: n random states on firm ground (x in [-1, 1],
        y in [-0.5, 6] m, planar velocities in [-0.3, 0.3] m/s) labelled with the Table 1 ground
        parameters as actions. Returns (obs [n, 7], action [n, 26])."""
        kx, ky, kv = jax.random.split(key, 3)
        x = jax.random.uniform(kx, (n,), minval=-1.0, maxval=1.0)
        y = jax.random.uniform(ky, (n,), minval=-0.5, maxval=6.0)
        v = jax.random.uniform(kv, (n, 2), minval=-0.3, maxval=0.3)
        obs = jax.vmap(make_observation)(jnp.zeros(n, jnp.int32), jnp.stack([x, y], axis=1), v)
        label = jnp.broadcast_to(cpg.to_action(cpg.PAPER_GROUND), (n, cpg.N_PARAMS))
        return obs, label

    @staticmethod
    def pretrain_coverage(obs: jax.Array) -> jax.Array:
        """[...] 1.0 where `pretrain_dataset` holds states like `obs` [..., 7] (firm ground), 0.0
        elsewhere (mud): there the pre-trained actor's outputs are an extrapolation, not Table 1."""
        return obs[..., _GROUND]

    def step(self, state: State, action: jax.Array) -> State:
        """One control interval: n_substeps CPG steps, then n_substeps physics substeps (servo
        targets, terrain, mud, physics step) reading their setpoints (`_integrate`)."""
        state = self._episode_start(state)
        params = cpg.from_action(action)
        u = cpg.unpack(params, self.cfg.cpg)
        data, cs, peak = self._integrate(
            u, state.info["terrain"], state.pipeline_state, state.info["cpg"], self.n_substeps
        )
        return self._finish_step(state, params, data, cs, peak)

    @staticmethod
    def _episode_start(state: State) -> State:
        """One env: at physics time 0 the episode starts here, so the CPG starts from the episode's
        start state and the step count from 0, whoever reset the physics (this env's `reset`, its
        in-place reset of a bad state, or a wrapper such as Brax's AutoResetWrapper, which restores
        only `pipeline_state` and `obs`)."""
        fresh = state.pipeline_state.time <= 0.0
        info = state.info
        cs = jax.tree.map(lambda a, b: jnp.where(fresh, a, b), info["start_cpg"], info["cpg"])
        step = jnp.where(fresh, 0, info["episode_step"]).astype(jnp.int32)
        return state.replace(info={**info, "cpg": cs, "episode_step": step})

    def step_batch(self, state: State, action: jax.Array) -> State:
        """`jax.vmap(step)` for a batch (state leaves [num_envs, ...], action [num_envs, 26]), built
        for speed: the CPG does not depend on the physics, so its n_substeps steps run first, in
        one scan with the env axis last (`cpg` takes batch axes after the oscillator axis: each op
        is then a contiguous vector over the envs), giving each substep's body setpoints and limb
        phases; then one scan over substeps of the batched physics substep (servo law, terrain,
        mud, physics) reads them (the C backend: one host call for both, `_integrate`). The same
        computation as `vmap(step)` (tests/test_env.py), and the same traced physics substep
        (traced once per env, `__init__`)."""
        state = jax.vmap(self._episode_start)(state)
        params = jax.vmap(cpg.from_action)(action)
        u = jax.vmap(lambda p: cpg.unpack(p, self.cfg.cpg))(params)
        data, cs, peak = self._integrate(u, state.info["terrain"], state.pipeline_state, state.info["cpg"],
                                         self.n_substeps, batched=True)
        return jax.vmap(self._finish_step)(state, params, data, cs, peak)

    def _finish_step(
        self, state: State, params: jax.Array, data: mjx.Data, cs: cpg.CPGState, peak_speed: jax.Array
    ) -> State:
        """After the substeps of one env: reward, outcome, bad-state reset, observation.
        peak_speed: [2] the largest |qvel| and the largest girdle speed seen in any substep of
        this control step (inf if NaN)."""
        info = state.info
        tp = info["terrain"]
        xy = self._girdle_xy(data)
        prev_xy = girdle_xy(state.obs)  # where this step started (also after an outside reset)
        vel = (xy - prev_xy) / self.ctrl_dt
        reward = task_reward(self.cfg.task.reward, xy, prev_xy, self.ctrl_dt)
        steps = info["episode_step"] + 1

        bad = ~(
            _all_finite(data.qpos)
            & _all_finite(data.qvel)
            & _all_finite(cs.phase)
            & _all_finite(cs.amplitude)
            & _all_finite(cs.amplitude_rate)
        )
        # An explosion can pass within one control step (measured: a girdle thrown 16 m in 1 s,
        # back to moderate speeds by the step's end), so the guard uses the peak over substeps.
        bad = bad | ~(peak_speed[0] <= self.cfg.task.max_speed)
        bad = bad | ~(peak_speed[1] <= self.cfg.task.max_girdle_speed)  # in any substep,
        bad = bad | ~(jnp.linalg.norm(vel) <= self.cfg.task.max_girdle_speed)  # or over the whole step
        t = self.cfg.task
        reached = xy[1] >= t.target_distance
        left_side = jnp.abs(xy[0]) > t.course_half_width
        behind = xy[1] < -t.behind_limit
        timeout = steps.astype(jnp.float32) * self.ctrl_dt >= t.episode_length_s - 1e-6
        terminated = reached | left_side | behind | bad
        truncated = timeout & ~terminated
        outcome = jnp.select(
            [bad, reached, left_side, behind, timeout],
            [BAD_STATE, REACHED, LEFT_SIDE, BEHIND, TIME_LIMIT],
            RUNNING,
        ).astype(jnp.int32)

        # Reset a bad env in place: select the initial state leaf by leaf (other envs untouched).
        fresh = self.reset(info["rng"], tp)
        pick = lambda a, b: jnp.where(bad, a, b)  # noqa: E731
        data = jax.tree.map(pick, fresh.pipeline_state, data)
        cs = jax.tree.map(pick, fresh.info["cpg"], cs)
        start_cpg = jax.tree.map(pick, fresh.info["start_cpg"], info["start_cpg"])
        xy = jnp.where(bad, girdle_xy(fresh.obs), xy)
        vel = jnp.where(bad, 0.0, vel)
        reward = jnp.where(bad, 0.0, reward)
        obs = self._obs(tp, data, xy, vel)

        info = {
            **info,
            "cpg": cs,
            "params": params,
            "start_cpg": start_cpg,
            "episode_step": jnp.where(bad, 0, steps).astype(jnp.int32),
            "time_limit": truncated.astype(jnp.float32),
            "reached": reached.astype(jnp.float32),
            "bad_state": bad.astype(jnp.float32),
            "outcome": outcome,
        }
        metrics = {
            **state.metrics,  # keys a wrapper added (Brax's EvalWrapper: "reward") stay
            "progress": xy[1],
            "speed": jnp.linalg.norm(vel),
            "in_mud": self._in_mud(tp, data),
            "drive": params[ACTION_SPEC.exploration],
            "uprightness": self.uprightness(data),
        }
        done = (terminated | truncated).astype(jnp.float32)
        return state.replace(
            pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics, info=info
        )

    # ----- physics -------------------------------------------------------------------------
    def _start_pose(self, cs: cpg.CPGState) -> mjx.Data:
        """Data at rest with each limb at g theta of its oscillator (wrapped to [-pi, pi)) and the
        body (all links level) at the height where its lowest contact point touches z = 0."""
        q_limb = cpg.wrap_angle(cpg.limb_phase(cs, self.cfg.cpg.limb_gain))
        foot_drop = self.cfg.robot.limb_length * jnp.cos(q_limb) + C.FOOT_RADIUS  # girdle to foot bottom
        height = jnp.maximum(C.LINK_HALF_HEIGHT, jnp.max(foot_drop)) + 1e-3
        qpos = jnp.asarray(self.init_qpos).at[self.idx.limb_qpos].set(q_limb)
        qpos = qpos.at[self.idx.root_qpos + 2].set(height)
        return self._at_rest(self._init_data, qpos)

    def physics_substep(self, tp: terrain.TerrainParams, data: mjx.Data, body_setpoints, limb_phase):
        """One physics substep after the CPG's: servo targets from the CPG's body setpoints [6] and limb
        phases [4] (rad), the mud's state under each foot (`terrain.mud_state`, in `data.userdata`),
        terrain contact properties and mud forces from `data`, then `mjx.step` (sim.backend=mjx) or
        C MuJoCo's `mj_step` (sim.backend=c, `cphysics`)."""
        if self.c_physics is not None:  # the same laws, compiled for the host (`hostlaws`)
            return self.c_physics.control_step(tp, data, body_setpoints[None], limb_phase[None])[0]
        ctrl = self.servo_targets_from(body_setpoints, limb_phase, data.qpos)
        ctrl = self.limit_servo_speed(ctrl, data)
        mud = terrain.mud_state(tp, data, self.idx, self.cfg.sim.sim_dt, C.FOOT_RADIUS)
        data = data.replace(ctrl=ctrl, qfrc_applied=self.mud_forces(tp, data), userdata=mud)
        return mjx.step(terrain.apply_to_model(self.mjx_model, tp, self.idx, data), data)

    def _integrate(self, u, tp, data, cs, n: int, batched: bool = False):
        """`n` physics substeps of one env, or of a batch (every leaf [num_envs, ...]) when `batched`:
        (data, cpg state, the peak |qvel| and girdle speed over the substeps [2], `_peak`). MJX: the
        CPG's n steps first in one scan (it does not depend on the physics), then one scan of the
        physics substeps reading their setpoints. The C backend: one host call runs both
        (`cphysics.CPhysics.cpg_control_step`: the same equations, compiled for the host)."""
        if self.c_physics is not None:
            step = lambda tp, d, u, c: self.c_physics.cpg_control_step(tp, d, u, c, n)  # noqa: E731
            data, cs, peak = (jax.vmap(step) if batched else step)(tp, data, u, cs)
            return data, cs, peak
        if not batched:
            cs, setpoints = self._cpg_substeps(u, cs, n)
            data, peak = self._substeps(tp, data, setpoints, batched=False)
            return data, cs, peak
        env_last = lambda t: jax.tree.map(lambda x: jnp.moveaxis(x, 0, -1), t)  # noqa: E731
        cs_t, (body, limb) = self._cpg_substeps(env_last(u), env_last(cs), n)
        setpoints = (jnp.moveaxis(body, -1, 1), jnp.moveaxis(limb, -1, 1))  # [n, num_envs, 6 / 4]
        data, peak = self._substeps(tp, data, setpoints, batched=True)
        return data, jax.tree.map(lambda x: jnp.moveaxis(x, -1, 0), cs_t), peak

    def _substeps(self, tp, data, setpoints, batched: bool):
        """The MJX physics substeps reading the CPG's setpoints (body [n, ..., 6], limb [n, ..., 4]; the
        env axis second when `batched`): one scan of the traced physics substep; (data, peak [..., 2])."""
        substep = jax.vmap(self._physics_substep_traced) if batched else self._physics_substep_traced
        peak = jnp.zeros(data.qpos.shape[:1] + (2,) if batched else (2,), jnp.float32)
        return self._physics_substeps(substep, tp, data, setpoints, peak)

    def _cpg_substeps(self, u: cpg.Unpacked, cs: cpg.CPGState, n: int):
        """`n` CPG steps of sim_dt in one scan: the final state and each substep's body setpoints
        [n, 6, ...] and limb phases [n, 4, ...] (rad). Batch axes, if any, follow the oscillator
        axis (as `cpg` takes them)."""
        dt, gain, integrator = self.cfg.sim.sim_dt, self.cfg.cpg.limb_gain, self.cfg.cpg.integrator

        def one(c, _):
            c = cpg.step(u, c, dt, integrator)
            return c, (cpg.body_setpoints(u, c), cpg.limb_phase(c, gain))

        return jax.lax.scan(one, cs, None, length=n)

    @staticmethod
    def _physics_substeps(physics_substep_peak, tp, data, setpoints, peak):
        """One scan of `physics_substep_peak(tp, data, peak, body_setpoints, limb_phase)` over the
        leading (substep) axis of `setpoints`; returns (data, peak)."""

        def one(c, sp):
            return physics_substep_peak(tp, *c, *sp), None

        return jax.lax.scan(one, (data, peak), setpoints)[0]

    def _physics_substep_peak(self, tp, data, peak, body_setpoints, limb_phase):
        data = self.physics_substep(tp, data, body_setpoints, limb_phase)
        return data, self._peak(data, peak)

    def _peak(self, data, peak):
        """peak [2]: the largest |qvel| and the largest girdle speed [m/s] seen in any substep so
        far, updated with `data` (inf if NaN)."""
        speed = jnp.max(jnp.abs(jnp.nan_to_num(data.qvel, nan=jnp.inf)))
        g = self.idx.girdle_bodies
        girdle = terrain.point_velocity(data.cvel, data.subtree_com, g, self.idx.root_body, data.xipos[g])
        girdle = jnp.max(jnp.nan_to_num(jnp.linalg.norm(girdle, axis=-1), nan=jnp.inf))
        return jnp.maximum(peak, jnp.stack([speed, girdle]))

    def servo_targets_from(self, body_setpoints: jax.Array, limb_phase: jax.Array, qpos: jax.Array):
        """Actuator targets [10]: body Theta_k (eq. 7), then each limb's q + e (eq. 8), with e the
        limb's lag behind g theta (`limb_lag`) where it lags and 0 (hold) where it runs ahead."""
        q_limb = qpos[self.idx.limb_qpos]
        lag = limb_lag(limb_phase, q_limb)
        return jnp.concatenate([body_setpoints, q_limb + jnp.maximum(lag, 0.0)])

    def limit_servo_speed(self, ctrl: jax.Array, data) -> jax.Array:
        """Targets [10] after the servos' torque-speed envelope at the state of `data` (`servo`;
        unchanged when robot.servo_no_load_speed is 0)."""
        kp, kv, torque = self._servo
        r = self.cfg.robot
        q, qdot = data.qpos[self.idx.joint_qpos], data.qvel[self.idx.joint_dof]
        return servo.limit_speed(ctrl, q, qdot, kp, kv, torque, r.servo_rated_speed, r.servo_no_load_speed)

    def mud_forces(self, tp: terrain.TerrainParams, data) -> jax.Array:
        """Mud resistance as qfrc_applied [nv] for the current state of `data`."""
        return terrain.mud_forces(
            tp, self.mjx_model, data, self.idx, self.cfg.sim.sim_dt, C.LINK_HALF_HEIGHT, C.FOOT_RADIUS
        )

    # ----- observation ---------------------------------------------------------------------
    def uprightness(self, data) -> jax.Array:
        """The smaller of the two girdle links' up-vector z components [] (1 upright, 0 on its
        side, < 0 upside down). Not part of the 7-d observation (the paper's state has no
        orientation); `metrics["uprightness"]`; evaluation reports the episodes in which it went
        below 0."""
        return jnp.min(data.xmat[self.idx.girdle_bodies, 2, 2])

    def _girdle_xy(self, data) -> jax.Array:
        g = self.idx.girdle_bodies
        return 0.5 * (data.xpos[g[0], :2] + data.xpos[g[1], :2])

    def terrain_y(self, data) -> jax.Array:
        """Where the terrain flag is read: y of the fore (shoulder) girdle [m]. The fore feet step
        within a limb length of it, so the flag turns to mud when the fore feet reach the mud,
        about one control step before the girdle midpoint does (the midpoint is 0.58 m behind)."""
        return data.xpos[self.idx.girdle_bodies[0], 1]

    def _obs(self, tp: terrain.TerrainParams, data, xy: jax.Array, vel: jax.Array) -> jax.Array:
        return make_observation(self._terrain_kind(tp, data), xy, vel)

    def _terrain_kind(self, tp: terrain.TerrainParams, data) -> jax.Array:
        """The terrain kind's slot under the fore girdle (int32; `terrain_kinds`)."""
        return terrain.terrain_kind(tp, self.terrain_y(data), self.terrain_kinds)

    def _in_mud(self, tp: terrain.TerrainParams, data) -> jax.Array:
        """1.0 where the terrain flag is mud, else 0.0 (`metrics["in_mud"]`)."""
        return (self._terrain_kind(tp, data) == _MUD).astype(jnp.float32)


LIMB_AHEAD = 0.5 * np.pi
"""How far a limb may run ahead of its oscillator and still count as ahead (held), not as lagging
by almost a whole turn [rad]."""


def limb_lag(target_phase: jax.Array, q: jax.Array) -> jax.Array:
    """How far each limb angle q lags its wrapped setpoint g theta, in [-LIMB_AHEAD, 2 pi -
    LIMB_AHEAD) [rad]. A limb stalled behind its oscillator keeps a positive lag (it is pushed
    forwards) until it is lapped; a symmetric wrap to [-pi, pi) would command it backwards as
    soon as it fell half a turn behind."""
    return jnp.mod(target_phase - q + LIMB_AHEAD, 2.0 * np.pi) - LIMB_AHEAD


def _all_finite(x: jax.Array) -> jax.Array:
    return jnp.all(jnp.isfinite(x))
