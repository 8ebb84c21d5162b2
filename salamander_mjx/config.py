"""Typed, validated configuration: frozen dataclasses, YAML presets in `configs/`, dotted overrides.

Every field carries its unit and allowed values in `metadata`; `load_config` and `validate` are the
one validator shared by the CLI, notebooks and tests. A bad key or value raises `ConfigError`
naming the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import pathlib
from typing import Any, Sequence

import yaml

from salamander_mjx.constants import SOLIMP_DMAX, TERRAIN_KINDS, TERRAIN_SLOTS

CONFIG_DIR = pathlib.Path(__file__).resolve().parent.parent / "configs"


class ConfigError(ValueError):
    """A configuration key or value is not allowed (message names field, value, allowed)."""


def _f(default, doc: str, lo=None, hi=None, lo_open=False, hi_open=False, choices=None):
    """A dataclass field with documentation and an allowed range or set of choices."""
    return dataclasses.field(
        default=default,
        metadata=dict(doc=doc, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices),
    )


# fmt: off
@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Physics timing and MJX solver settings (static: changing them recompiles)."""

    sim_dt: float = _f(0.005,
                       "physics timestep [s]; 5 ms keeps the PD servos and soft mud contact stable with 2 "
                       "solver iterations", 1e-4, 0.05)
    ctrl_dt: float = _f(1.0, "control interval: one env step, one action [s]; a multiple of sim_dt. 1 s is "
                        "about "
                        "one gait cycle, so each action's reward shows its gait (0.1 s steps learned "
                        "nothing: docs/learning.md)", 1e-3, 5.0)
    solver: str = _f("newton", "MuJoCo constraint solver; newton converges in the 2 iterations we can afford",
                     choices=("newton", "cg"))
    iterations: int = _f(2, "constraint solver iterations (1 is needed for jax.grad; 1 is unstable for this "
                         "robot in C MuJoCo)", 1, 100)
    ls_iterations: int = _f(4,
                            "solver line-search iterations (fewer did not change the gait, more cost time)",
                            1, 100)
    integrator: str = _f("euler",
                         "MuJoCo integrator. euler: semi-implicit (joint damping implicit, the servos' kv "
                         "explicit: dt kv / I <= ~0.4 here by estimate, stable at 5 ms); under implicitfast "
                         "at 2 solver iterations a 1e-6 rad start perturbation grows ~1000x in a second and "
                         "MJX and C disagree (docs/performance.md). The mud's drag is implicit in the env "
                         "either way",
                         choices=("implicitfast", "euler"))
    backend: str = _f("c", "physics stepping: c (C MuJoCo's batched stepping with the env's laws compiled "
                      "for the host, one JAX callback per control step: the CPU default, ~4x MJX's env "
                      "steps/s here; one process; no jax.grad) or mjx (MJX in JAX: differentiable, runs on "
                      "accelerators and over several processes; the reference the C backend is tested "
                      "against; docs/performance.md)", choices=("mjx", "c"))
    c_threads: int = _f(0, "threads of the C backend's batch (0: one per CPU core)", 0, 1024)
    cone: str = _f("elliptic", "friction cone; elliptic is stable at few solver iterations here, pyramidal "
                   "is needed for jax.grad (elliptic gives NaN gradients at zero slip)",
                   choices=("elliptic", "pyramidal"))


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """Salamander geometry, masses and PD servo gains (docs/model.md has the full table and the
    reasons: a 135 cm, 4.3 kg robot that walks with Table 1's gait at the paper's speeds)."""

    link_mass: float = _f(0.5, "mass of each of the 7 body links [kg]", 0.0, 100.0, lo_open=True)
    limb_mass: float = _f(0.1, "mass of each of the 4 limbs [kg]", 0.0, 10.0, lo_open=True)
    limb_length: float = _f(0.10, "girdle axis to foot centre [m]", 0.02, 0.5)
    body_kp: float = _f(30.0, "body joint servo stiffness [N m / rad]", 0.0, 1e4, lo_open=True)
    body_kv: float = _f(0.5, "body joint servo damping [N m s / rad]", 0.0, 1e3)
    body_torque: float = _f(10.0, "body joint torque limit [N m]", 0.0, 1e4, lo_open=True)
    limb_kp: float = _f(20.0, "limb joint servo stiffness [N m / rad]", 0.0, 1e4, lo_open=True)
    limb_kv: float = _f(0.3, "limb joint servo damping [N m s / rad]", 0.0, 1e3)
    limb_torque: float = _f(6.0, "limb joint torque limit [N m]", 0.0, 1e4, lo_open=True)
    armature: float = _f(0.002, "body joint armature (reflected rotor inertia) [kg m^2]", 0.0, 10.0)
    limb_armature: float = _f(0.02,
                              "limb joint armature (reflected inertia of the geared limb servo) [kg m^2]",
                              0.0, 10.0)
    joint_damping: float = _f(0.05, "passive joint damping [N m s / rad]", 0.0, 100.0)
    servo_no_load_speed: float = _f(16.0,
                                    "joint speed at which a servo can no longer drive its joint [rad/s]: "
                                    "above servo_rated_speed the torque it applies in the direction the "
                                    "joint turns falls linearly to 0 here (braking keeps the full limit; "
                                    "`servo.py`); 16 with rated 8: the Table 1 gaits and the mud band stay "
                                    "below 11 rad/s, random gaits without it whipped links to 50-60 rad/s. "
                                    "0: no speed limit (course v2)", 0.0, 1e4)
    servo_rated_speed: float = _f(8.0, "joint speed up to which a servo has its full torque limit in both "
                                  "directions [rad/s] (used when servo_no_load_speed > 0)", 0.0, 1e4)


@dataclasses.dataclass(frozen=True)
class CPGConfig:
    """Drive saturation and integration of the Ijspeert (2007) CPG (docs: shared cpg.md)."""

    body_d_low: float = _f(1.0, "body oscillators silent below this drive (Ijspeert 2007)", 0.0, 10.0)
    body_d_high: float = _f(5.0, "body oscillators silent above this drive (Ijspeert 2007)", 0.0, 10.0)
    limb_d_low: float = _f(1.0, "limb oscillators silent below this drive (Ijspeert 2007)", 0.0, 10.0)
    limb_d_high: float = _f(3.5,
                            "limb oscillators silent above this drive (Ijspeert: 3; raised because Table 1 "
                            "walks at 3.01)", 0.0, 10.0)
    saturation: str = _f("smooth",
                         "gate rule outside [d_low, d_high]: smooth sigmoid (differentiable) or hard step",
                         choices=("smooth", "hard"))
    gate_width: float = _f(0.02, "width of the smooth saturation gate [drive units]", 0.0, 1.0, lo_open=True)
    integrator: str = _f("rk4",
                         "ODE integrator, one step per physics substep (rk4 matches a 0.1 ms reference)",
                         choices=("rk4", "euler"))
    limb_gain: float = _f(1.0, "g of eq. (8): limb setpoint = g * theta", 0.0, 10.0, lo_open=True)


@dataclasses.dataclass(frozen=True)
class TerrainConfig:
    """Firm ground, then mud along +y (docs/terrain.md). Every field may differ per env."""

    mud_start: float = _f(2.0,
                          "distance from the start line where mud begins [m] (negative: start in mud); the "
                          "paper's course", -1000.0, 1000.0)
    mud_end: float = _f(6.0,
                        "distance from the start line where mud ends [m] (past the target)", -1000.0, 1000.0)
    transition_width: float = _f(
        0.1,
        "length scale w of the smooth ground-to-mud blend [m]: its steepest slope is 1 / (4 w) (as a "
        "logistic of scale w) and it spans 7.5 w (+-0.375 m at 0.1) about each edge; beyond that the "
        "mud has exactly no effect (docs/terrain.md)", 0.0, 5.0, lo_open=True)
    ground_friction: float = _f(1.0, "Coulomb friction coefficient on firm ground [-]", 0.0, 5.0)
    mud_friction: float = _f(1.0,
                             "Coulomb friction coefficient in mud (of a foot on the intact mud that carries "
                             "it, and of a belly resting on the mud) [-]", 0.0, 5.0)
    contact_stiffness: float = _f(2500.0,
                                  "stiffness of every robot-terrain contact, on the ground and on the mud's "
                                  "firm bottom (MuJoCo direct solref) [1/s^2]; with damping 100 critically "
                                  "damped", 1.0, 1e7)
    contact_damping: float = _f(100.0,
                                "damping of every robot-terrain contact (direct solref) [1/s]; at most "
                                "1 / (sim.sim_dt x 0.95), beyond which one step over-corrects the contact "
                                "velocity (190 at 5 ms; 300 bounced feet back at restitution 0.8)", 0.0, 1e5)
    mud_depth: float = _f(0.01,
                          "depth at which the body links' bellies find support in mud (a negative contact "
                          "margin -mud_depth x s(y) on each belly geom) [m]; 0.01: the bellies rest near the "
                          "surface (course v2: 0.10)", 0.0, 0.5)
    mud_foot_depth_intact: float = _f(0.03,
                                      "depth below the surface z = 0 at which a foot finds support in intact "
                                      "(unyielded) mud, structure 1 [m]", 0.0, 0.5)
    mud_foot_depth_liquid: float = _f(0.25,
                                      "depth at which a foot finds support in fully liquefied mud, structure "
                                      "0 [m]; below a foot's reach (> limb length), liquefied mud carries no "
                                      "foot; equal to mud_foot_depth_intact: the mud never yields (course "
                                      "v2)",
                                      0.0, 0.5)
    mud_support_exponent: float = _f(3.0,
                                     "shape p of the support depth against structure lambda: intact + "
                                     "(liquid - intact) x (1 - lambda)^p [-]; p > 1 keeps partly broken-down "
                                     "mud carrying a foot near the intact depth", 1.0, 10.0)
    mud_critical_speed: float = _f(0.55,
                                   "foot speed through the mud at which its structure breaks down as fast as "
                                   "it heals [m/s] (the mud's critical shear rate times a foot radius); "
                                   "0.55 puts the edge of the walking band at drive ~2.6 under Euler "
                                   "(docs/terrain.md)",
                                   1e-3, 10.0)
    mud_breakdown_exponent: float = _f(20.0,
                                       "sharpness m of the breakdown: rate ~ (speed / critical speed)^m [-]",
                                       1.0, 30.0)
    mud_heal_time: float = _f(0.05,
                              "time constant of the mud's structure: healing at rest, and breakdown at the "
                              "critical speed [s]", 1e-3, 10.0)
    mud_drag_foot: float = _f(2.0,
                              "mud resistance on a fully immersed foot, isotropic [N s / m]; the yielding "
                              "mud carries and grips the feet through its support surface, so the viscous "
                              "part is small (course v2's unyielding sticky clay: 8000)", 0.0, 1e5)
    mud_drag_normal: float = _f(450.0,
                                "mud resistance on a fully immersed body link, across it and vertically "
                                "[N s / m]", 0.0, 1e5)
    mud_drag_tangential: float = _f(150.0,
                                    "mud resistance on a fully immersed body link, along it [N s / m]", 0.0,
                                    1e5)


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """Course, target and episode end conditions (Sect. 3.3, 4)."""

    target_distance: float = _f(4.0,
                                "target on +y this far from the start line [m] (the paper's 4 m)",
                                0.1, 1000.0)
    course_half_width: float = _f(2.5,
                                  "episode ends if |x| of the girdle midpoint exceeds this [m] (the paper "
                                  "has no side limit; 2.5 m keeps a 35 deg heading error on a 4 m course)",
                                  0.1, 100.0)
    behind_limit: float = _f(1.0,
                             "episode ends if the robot goes this far behind the start line [m]", 0.0, 100.0)
    terrain_kinds: str = _f("ground,mud",
                            "the terrain kinds the observation's one-hot names, in slot order, "
                            "comma-separated: ground and mud first, then at most one more of "
                            + ", ".join(TERRAIN_KINDS[2:])
                            + " (`constants.TERRAIN_KINDS`; the flag is the last listed kind that holds "
                            "under the fore girdle). Evaluation, sweeps and reports give their per-terrain "
                            "figures for each")
    reward: str = _f("progress",
                     "per-step reward [m/s]. progress: (dy - d|x|) / dt, forward speed minus the rate "
                     "of moving away from the centre line (its sum telescopes to y - |x|, so sway within a "
                     "gait "
                     "cycle cancels; eq11 charges it at every step and learned less); eq11: V cos(delta) - "
                     "V |sin(delta)| of the girdle velocity over the control step (the paper's eq. 11)",
                     choices=("progress", "eq11"))
    episode_length_s: float = _f(60.0, "time limit of an episode (truncation, not termination) [s]", 0.1, 1e5)
    reset_phase_noise: float = _f(3.1416,
                                  "each body oscillator's initial phase is shifted by U(-this, this) "
                                  "at every reset, drawn from the env's key (pi: uniform, every episode "
                                  "differs; 0: one deterministic start); when > 0 the limbs' trot "
                                  "pattern is also turned a quarter turn either way at random, so the "
                                  "robot starts on its belly with its limbs sprawled [rad]", 0.0, 3.1416)
    reset_limb_jitter: float = _f(0.3,
                                  "each limb oscillator's initial phase differs from that trot pattern by "
                                  "U(-this, this) [rad] (independent random limb phases levered 2 robots in "
                                  "256 over in the first second; a random common phase, 1 in 256)",
                                  0.0, 3.1416)
    max_speed: float = _f(50.0,
                          "any |qvel| above this, in any substep, counts as an exploding state "
                          "[rad/s or m/s]",
                          1.0, 1e6)
    max_girdle_speed: float = _f(8.0, "a girdle-midpoint displacement faster than this over one control step "
                                 "counts as an exploding state [m/s]: above every physical peak of 256 "
                                 "random gaits with the guards off (4.45 m/s), below the numerical "
                                 "explosions it exists for (a girdle thrown 16 m in 1 s); course v2: 3",
                                 0.01, 1e6)


@dataclasses.dataclass(frozen=True)
class DDPGConfig:
    """DDPG hyper-parameters (Sect. 3.2, 3.4 of the paper; docs/learning.md has each departure's
    measured effect). `--config paper` restores the paper's values."""

    actor_lr: float = _f(1e-4, "actor Adam learning rate (paper)", 0.0, 1.0, lo_open=True)
    critic_lr: float = _f(1e-3, "critic Adam learning rate (paper)", 0.0, 1.0, lo_open=True)
    gamma: float = _f(0.9,
                      "discount factor per control step: a 10 s horizon at 1 s steps (paper: 0.99 at its "
                      "shorter steps)", 0.0, 1.0, hi_open=True)
    tau: float = _f(5e-3,
                    "soft target update rate (paper: 1e-3; 5e-3 lets the targets follow 256 updates per "
                    "step)", 0.0, 1.0, lo_open=True)
    batch_size: int = _f(256,
                         "minibatch size per gradient update (paper: 64; 256 uses the 2 cores better)",
                         1, 1 << 20)
    replay_capacity: int = _f(1_000_000, "replay buffer capacity [transitions] (paper)", 1, 1 << 30)
    updates_per_step: int = _f(256, "gradient updates per batched env step: the critic is update-limited "
                               "(success 0.64 vs 0.30 at 128)", 0, 1024)
    warmup_steps: int = _f(5, "batched env steps collected before the first update (fills the replay with "
                           "5 x num_envs transitions)", 0, 1 << 30)
    anchor_weight: float = _f(0.25,
                              "weight of the actor's pull towards its pre-trained outputs, lambda * sum_i "
                              "(mu_i - mu0_i)^2 (0: plain DDPG; keeps the 25 parameters the critic knows "
                              "little about from drifting)", 0.0, 1e3)
    anchor_drive_factor: float = _f(1.0,
                                    "the anchor's weight on the drive is anchor_weight x this (0: the "
                                    "drive is free to follow the critic; the other 25 keep anchor_weight)",
                                    0.0, 1e3)
    anchor_drive_mud_factor: float = _f(0.0,
                                        "the anchor's weight on the drive at states the pre-training set "
                                        "does not cover (mud: the pre-trained mud drive is an extrapolation "
                                        "of the ground's, not Table 1's 2.49) is anchor_weight x this; "
                                        "on firm ground it stays anchor_weight x anchor_drive_factor, "
                                        "the other 25 keep anchor_weight everywhere (0: the critic alone "
                                        "sets the mud drive; course v3, seeds 0-2: success 0.97, 0.98, 1.00 "
                                        "and mud drive 1.9-2.1, against 0.78, 0.92, 1.00 and 2.8-3.0 at 1)",
                                        0.0, 1e3)
    critics: int = _f(2, "critics: 1 (DDPG) or 2 (a pair; TD targets use the smaller target Q, clipped "
                      "double-Q as in TD3: 0.30 vs 0.23 success)", choices=(1, 2))
    critic_warmup_updates: int = _f(2560, "gradient updates that train only the critic; the actor keeps its "
                                    "pre-trained weights until then (the first 10 env steps at the default)",
                                    0, 1 << 30)
    noise_mu: float = _f(0.0, "OU noise mean on the drive (eq. 12; paper 0.3) [drive units]", -10.0, 10.0)
    noise_beta: float = _f(0.02,
                           "OU mean-reversion rate on the drive (paper 0.5; 0.02 holds a gait ~50 s, long "
                           "enough for its 1 s reward to show it) [1/s]", 0.0, 100.0)
    noise_sigma: float = _f(0.1, "OU volatility on the drive (paper) [drive units / sqrt(s)]", 0.0, 10.0)
    noise_episode_sd: float = _f(0.0,
                                 "sd of a held drive offset drawn per episode: the drive's OU state restarts "
                                 "at noise_mu + N(0, sd) at every episode start (0: it runs on across "
                                 "episodes, as in the paper) [drive units]", 0.0, 10.0)
    noise_sigma_other: float = _f(0.02, "OU volatility on the other 25 normalized actions (paper: 0, no "
                                  "exploration there) [1 / sqrt(s)]", 0.0, 10.0)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Training-loop sizes (static: they change shapes) and schedule."""

    num_envs: int = _f(1024,
                       "parallel salamanders (sim.backend=c: one C batch; mjx: sharded over as many devices "
                       "as divide it); 1024 x 64 steps train in 12-16 minutes on 2 cores with sim.backend=c "
                       "(512 x 64 with mjx took ~15)", 1, 1 << 20)
    total_env_steps: int = _f(65_536,
                              "env steps summed over all envs (64 batched steps of 1 s at the default)",
                              1, 1 << 40)
    steps_per_chunk: int = _f(1, "batched env steps per jitted training chunk: the progress bar, the log and "
                              "a SIGTERM see the run once per chunk (10-20 s at the default; the bar's clock "
                              "redraws every 5 s)", 1, 100_000)
    checkpoint_every: int = _f(20, "chunks between checkpoints (and at the end and on SIGTERM)", 1, 1 << 30)
    pretrain_samples: int = _f(2000, "supervised pre-training states (Sect. 3.1)", 1, 1 << 24)
    pretrain_epochs: int = _f(100, "supervised pre-training epochs (MSE reaches ~1e-5)", 0, 100_000)
    pretrain_batch: int = _f(64, "supervised pre-training minibatch", 1, 1 << 20)
    pretrain_lr: float = _f(1e-3, "supervised pre-training Adam learning rate", 0.0, 1.0, lo_open=True)
    curve_every: int = _f(16,
                          "chunks between the small evaluations of the learning curve (and after the "
                          "last chunk); 0: none", 0, 1 << 30)
    curve_episodes: int = _f(32,
                             "episodes of each learning-curve evaluation (fixed starts, the same every "
                             "time; deterministic policy)", 1, 1 << 20)
    eval_episodes: int = _f(128,
                            "evaluation episodes from the start line (deterministic policy; the same "
                            "starts for the policy, PAPER_GROUND and the best fixed switch)", 1, 1 << 20)


@dataclasses.dataclass(frozen=True)
class AdaptConfig:
    """Gradient adaptation of the mud gait through MJX (`adaptation.adapt`, the `gradient` learner),
    run in the differentiable mode (`DIFFERENTIABLE`). Only that learner reads this section."""

    iterations: int = _f(40, "Adam steps on the mud gait", 1, 1 << 20)
    lr: float = _f(0.05, "Adam step size on z (mud gait = tanh z)", 0.0, 10.0, lo_open=True)
    horizon_s: float = _f(6.0, "rollout length per start [s] (each also costs a backward pass)", 0.0, 1000.0,
                          lo_open=True)
    starts: int = _f(8, "random starts per iteration (vmapped; fresh ones each iteration)", 1, 1 << 16)
    mud_start: float = _f(0.6, "where the mud begins, ahead of the girdle's start [m] (short rollouts "
                          "reach it)", -1000.0, 1000.0)
    clip: float = _f(1.0, "largest gradient norm used: a larger gradient is rescaled to it (one spike "
                     "costs one bounded step)", 0.0, 1e6, lo_open=True)


@dataclasses.dataclass(frozen=True)
class BraxConfig:
    """Brax's own PPO and SAC (`brax_agents`, the `ppo` and `sac` learners). Their budget (envs, env
    steps, discount; SAC's batch, updates, warm-up, replay and tau) is DDPG's, from `train` and
    `ddpg`; only those learners read this section."""

    learning_rate: float = _f(3e-4, "Adam step size of both agents (the SAC and PPO papers')", 0.0, 1.0,
                              lo_open=True)
    normalize_observations: bool = _f(True, "Brax's running observation normalisation")
    ppo_unroll_length: int = _f(4, "PPO's unroll per update [env steps]: an update every num_envs x this "
                                "many env steps (longer unrolls give fewer updates in the same budget)",
                                1, 1 << 16)
    ppo_updates_per_batch: int = _f(4, "PPO's epochs over each batch of unrolls", 1, 1 << 10)
    ppo_entropy_cost: float = _f(1e-3, "PPO's entropy bonus weight", 0.0, 10.0)


@dataclasses.dataclass(frozen=True)
class Config:
    """The whole configuration of a salamander_mjx run. The field defaults are the default run
    (`load_config("default")`); presets in configs/ override some of them."""

    sim: SimConfig = dataclasses.field(default_factory=SimConfig)
    robot: RobotConfig = dataclasses.field(default_factory=RobotConfig)
    cpg: CPGConfig = dataclasses.field(default_factory=CPGConfig)
    terrain: TerrainConfig = dataclasses.field(default_factory=TerrainConfig)
    task: TaskConfig = dataclasses.field(default_factory=TaskConfig)
    ddpg: DDPGConfig = dataclasses.field(default_factory=DDPGConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    adapt: AdaptConfig = dataclasses.field(default_factory=AdaptConfig)
    brax: BraxConfig = dataclasses.field(default_factory=BraxConfig)
    seed: int = _f(0, "master random seed", 0, 2**31 - 1)

    @property
    def n_substeps(self) -> int:
        """Physics substeps per control step, round(ctrl_dt / sim_dt)."""
        return int(round(self.sim.ctrl_dt / self.sim.sim_dt))
# fmt: on


def _allowed(meta: dict, ftype) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    if ftype is bool:
        return "true or false"
    lo, hi = meta.get("lo"), meta.get("hi")
    lb = "(" if meta.get("lo_open") else "["
    rb = ")" if meta.get("hi_open") else "]"
    kind = {"int": "an integer", "float": "a number"}.get(ftype.__name__, f"a {ftype.__name__}")
    return f"{kind} in {lb}{lo}, {hi}{rb}"


def _check_value(name: str, value: Any, ftype, meta: dict) -> Any:
    """Return `value` coerced to `ftype`, or raise ConfigError naming field, value and allowed."""
    allowed = _allowed(meta, ftype)
    if ftype is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name}={value!r}: wrong type {type(value).__name__}; allowed: {allowed}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{name}={value!r}: not finite; allowed: {allowed}")
    elif ftype is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}={value!r}: wrong type {type(value).__name__}; allowed: {allowed}")
    elif ftype is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}={value!r}: wrong type {type(value).__name__}; allowed: {allowed}")
    elif ftype is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}={value!r}: wrong type {type(value).__name__}; allowed: true or false")
    if meta.get("choices") is not None and value not in meta["choices"]:
        raise ConfigError(f"{name}={value!r}: not allowed; allowed: {allowed}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        raise ConfigError(f"{name}={value!r}: out of range; allowed: {allowed}")
    if hi is not None and (value > hi or (meta.get("hi_open") and value == hi)):
        raise ConfigError(f"{name}={value!r}: out of range; allowed: {allowed}")
    return value


_TYPES = {"float": float, "int": int, "str": str, "bool": bool}


def _field_type(f: dataclasses.Field):
    t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    return _TYPES.get(t)


def _build(cls, data: dict, prefix: str):
    """Build dataclass `cls` from a (possibly partial) nested dict, validating every leaf."""
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}={data!r}: expected a mapping of fields")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            hint = difflib.get_close_matches(key, list(fields), n=1)
            did = f'; did you mean "{prefix}{hint[0]}"?' if hint else ""
            raise ConfigError(
                f"unknown config key {prefix}{key!r}{did} allowed keys under "
                f"{prefix.rstrip('.') or 'the top level'}: {', '.join(fields)}"
            )
    kwargs = {}
    for name, f in fields.items():
        ftype = _field_type(f)
        if name in data:
            if ftype is None:  # a nested section
                kwargs[name] = _build(f.default_factory, data[name], f"{prefix}{name}.")
            else:
                value = data[name]
                if isinstance(value, str) and ftype in (float, int, bool):  # YAML 1.1 reads 1e-4 as a string
                    value = parse_value(prefix + name, value, ftype)
                kwargs[name] = _check_value(prefix + name, value, ftype, f.metadata)
    return cls(**kwargs)


DIFFERENTIABLE = ("sim.backend=mjx", "sim.iterations=1", "sim.cone=pyramidal", "sim.ctrl_dt=0.1")
"""The differentiable mode as overrides, for `load_config(name, [*DIFFERENTIABLE, *overrides])`
(a user's overrides come after it and win; `gradients.require_differentiable` then refuses a
config jax.grad cannot go through): the MJX backend (JAX cannot differentiate C MuJoCo), whose
solver loop is reverse-differentiable at one iteration,
the elliptic cone gives NaN gradients at zero slip, and 0.1 s control steps keep the backward
pass's memory in bounds (docs/gradients.md)."""


def terrain_kinds(cfg: Config) -> tuple[str, ...]:
    """`task.terrain_kinds` as a tuple of names, in one-hot slot order (validated by `from_dict`)."""
    return tuple(k.strip() for k in cfg.task.terrain_kinds.split(","))


def _check_terrain_kinds(text: str) -> None:
    kinds = tuple(k.strip() for k in text.split(","))
    allowed = (
        f"'ground,mud', optionally followed by one of {', '.join(TERRAIN_KINDS[2:])} "
        f"(at most {TERRAIN_SLOTS} kinds, each once)"
    )
    unknown = [k for k in kinds if k not in TERRAIN_KINDS]
    if unknown:
        raise ConfigError(f"task.terrain_kinds={text!r}: unknown kind {unknown[0]!r}; allowed: {allowed}")
    if kinds[:2] != ("ground", "mud") or len(set(kinds)) != len(kinds) or len(kinds) > TERRAIN_SLOTS:
        raise ConfigError(f"task.terrain_kinds={text!r}: not allowed; allowed: {allowed}")


def _cross_checks(cfg: Config) -> None:
    s, t, c = cfg.sim, cfg.terrain, cfg.cpg
    _check_terrain_kinds(cfg.task.terrain_kinds)
    ratio = s.ctrl_dt / s.sim_dt
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ConfigError(
            f"sim.ctrl_dt={s.ctrl_dt!r}: must be a whole multiple (>= 1) of sim.sim_dt={s.sim_dt!r}"
        )
    if t.mud_end <= t.mud_start:
        raise ConfigError(
            f"terrain.mud_end={t.mud_end!r}: must be greater than terrain.mud_start={t.mud_start!r}"
        )
    if t.mud_foot_depth_liquid < t.mud_foot_depth_intact:
        raise ConfigError(
            f"terrain.mud_foot_depth_liquid={t.mud_foot_depth_liquid!r}: must be at least "
            f"terrain.mud_foot_depth_intact={t.mud_foot_depth_intact!r} (liquefied mud cannot carry a foot "
            "higher than intact mud)"
        )
    limit = 1.0 / (s.sim_dt * SOLIMP_DMAX)
    if t.contact_damping > limit:
        raise ConfigError(
            f"terrain.contact_damping={t.contact_damping!r}: over-corrects the contact velocity in one "
            f"step of sim.sim_dt={s.sim_dt!r} "
            f"(h x b x dmax = {s.sim_dt * t.contact_damping * SOLIMP_DMAX:.2f} "
            f"> 1); allowed: at most {limit:.1f} at this sim_dt"
        )
    if cfg.ddpg.batch_size > cfg.ddpg.replay_capacity:
        raise ConfigError(
            f"ddpg.batch_size={cfg.ddpg.batch_size!r}: must not exceed ddpg.replay_capacity="
            f"{cfg.ddpg.replay_capacity!r}"
        )
    if cfg.train.num_envs > cfg.ddpg.replay_capacity:
        raise ConfigError(
            f"train.num_envs={cfg.train.num_envs!r}: must not exceed ddpg.replay_capacity="
            f"{cfg.ddpg.replay_capacity!r} (one batched step is inserted at once)"
        )
    r = cfg.robot
    if r.servo_no_load_speed > 0 and not r.servo_rated_speed < r.servo_no_load_speed:
        raise ConfigError(
            f"robot.servo_rated_speed={r.servo_rated_speed!r}: must be below robot.servo_no_load_speed="
            f"{r.servo_no_load_speed!r} (the torque falls from its limit at the rated speed to 0 at the "
            "no-load speed)"
        )
    for part in ("body", "limb"):
        lo, hi = getattr(c, f"{part}_d_low"), getattr(c, f"{part}_d_high")
        if hi <= lo:
            raise ConfigError(f"cpg.{part}_d_high={hi!r}: must be greater than cpg.{part}_d_low={lo!r}")


def to_dict(cfg) -> dict:
    """Nested plain-dict form of a config (for YAML, checkpoints)."""
    return dataclasses.asdict(cfg)


LEARNER_SECTIONS = ("adapt", "brax")
"""Sections that only one learner reads (the gradient adaptation's, Brax's agents')."""


def core_dict(cfg: Config) -> dict:
    """`to_dict(cfg)` without `LEARNER_SECTIONS`: what a DDPG run, an evaluation or a report depends
    on, so that a run is reused (or resumed) whatever the other learners' settings are."""
    return {k: v for k, v in to_dict(cfg).items() if k not in LEARNER_SECTIONS}


def from_dict(data: dict) -> Config:
    """Validated Config from a nested dict (unknown keys and bad values raise ConfigError)."""
    cfg = _build(Config, data, "")
    _cross_checks(cfg)
    return cfg


def parse_value(name: str, raw: str, ftype) -> Any:
    """An override's text as the field's type, read as a user writes it: floats `1e-4`, `3E2`, `.5`,
    `-2`, `inf`; ints `-2`, `300`, `1_000` (and `1e6` when it is a whole number); bools `true`,
    `false`, `yes`, `no`, `1`, `0`; strings as written. Raises ConfigError naming the field."""
    text = raw.strip()
    try:
        if ftype is float:
            return float(text)
        if ftype is int:
            try:
                return int(text)
            except ValueError:
                v = float(text)
                if not v.is_integer():
                    raise ValueError from None
                return int(v)
        if ftype is bool:
            low = text.lower()
            if low in ("true", "yes", "on", "1"):
                return True
            if low in ("false", "no", "off", "0"):
                return False
            raise ValueError
    except (ValueError, OverflowError):
        allowed = "true or false" if ftype is bool else f"a {ftype.__name__}"
        raise ConfigError(
            f"{name}={text!r}: not a number of type {ftype.__name__}; allowed: {allowed}"
        ) from None
    return text


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """Apply `a.b=value` strings to a nested dict; each value is parsed as its field's type
    (`parse_value`), then validated with the rest by `from_dict`."""
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for text in overrides:
        if "=" not in text:
            raise ConfigError(f"override {text!r}: expected the form section.field=value")
        key, raw = text.split("=", 1)
        path = key.strip().split(".")
        node, cls, prefix = data, Config, ""
        for depth, part in enumerate(path):
            fields = {f.name: f for f in dataclasses.fields(cls)}
            if part not in fields:
                hint = difflib.get_close_matches(part, list(fields), n=1)
                did = f'; did you mean "{prefix}{hint[0]}"?' if hint else ""
                raise ConfigError(f"unknown config key {prefix}{part!r} in override {text!r}{did}")
            f = fields[part]
            last = depth == len(path) - 1
            if _field_type(f) is None:  # section
                if last:
                    raise ConfigError(
                        f"override {text!r}: {prefix}{part} is a section, name one of its fields"
                    )
                node = node.setdefault(part, {})
                cls, prefix = f.default_factory, f"{prefix}{part}."
            else:
                if not last:
                    raise ConfigError(f"override {text!r}: {prefix}{part} is a field, not a section")
                node[part] = parse_value(prefix + part, raw, _field_type(f))
    return data


def load_config(name: str = "default", overrides: Sequence[str] = ()) -> Config:
    """Load preset `configs/<name>.yaml` (or a path to a YAML file) and apply dotted overrides.
    "default" is the field defaults of `Config` (the one source of defaults); a preset file
    overrides some of them.

    Args:
      name: "default", a preset name in `configs/` or a path to a YAML file.
      overrides: strings like "terrain.mud_friction=0.3".
    Returns:
      The validated, frozen `Config`.
    Raises:
      ConfigError: unknown preset, key or bad value (the message names field, value, allowed).
    """
    path = pathlib.Path(name)
    if not path.suffix:
        path = CONFIG_DIR / f"{name}.yaml"
    if not path.is_file() and name == "default":
        return from_dict(apply_overrides({}, list(overrides)))
    if not path.is_file():
        presets = sorted({"default", *(p.stem for p in CONFIG_DIR.glob("*.yaml"))})
        raise ConfigError(f"config {name!r}: no such preset or file; presets: {', '.join(presets)}")
    data = yaml.safe_load(path.read_text()) or {}
    data = apply_overrides(data, list(overrides))
    return from_dict(data)


def describe(cls=Config, prefix: str = "") -> list[tuple[str, Any, str, str]]:
    """(dotted name, default, doc, allowed) for every field: used by docs and `--help`."""
    rows = []
    for f in dataclasses.fields(cls):
        ftype = _field_type(f)
        if ftype is None:
            rows += describe(f.default_factory, f"{prefix}{f.name}.")
        else:
            rows.append((prefix + f.name, f.default, f.metadata["doc"], _allowed(f.metadata, ftype)))
    return rows
