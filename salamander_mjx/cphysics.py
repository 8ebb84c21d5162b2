"""C MuJoCo stepping of the env's physics inside jitted JAX code (`sim.backend = "c"`).

One host call per control step (`jax.pure_callback`) runs the whole substep loop of every env in the
batch: per substep the env's laws (servo law and envelope, the mud's state, the mud forces, the
terrain's contact properties: `hostlaws`, the same equations compiled with Numba, float64), then one
`mj_step` of every env in MuJoCo's own batched C stepping (`mujoco.batch.Batch`, a thread pool with
the GIL released), then the peak speeds the env's guard reads. The CPG does not depend on the
physics, so its setpoints for the whole control step are computed in JAX first and passed in, as on
the MJX path. The state makes one round trip per control step:

  JAX -> host  the terrain parameters [17], time, qpos [17], qvel [16], qacc_warmstart [16], the mud
               state [8], the forward-pass fields of the incoming state that the first substep's
               laws read, and the CPG's body setpoints [n_substeps, 6] and limb phases
               [n_substeps, 4];
  host -> JAX  the new time, qpos, qvel, qacc_warmstart, mud state, the last substep's ctrl and
               qfrc_applied, its forward-pass fields (body and geom poses, subtree_com, cvel, cdof,
               the mass matrix, actuator forces), i.e. what `mjx.step` leaves in its Data, in
               float32, and the peak |qvel| and girdle speed over the substeps [2].

Within a control step the state stays in C's float64 (the MJX path is float32 throughout). As with
`mj_step` and `mjx.step`, the derived fields describe the positions before the step's integration.
`pipeline_state` stays an `mjx.Data`; its contact and constraint arrays are not filled (nothing in
the env reads them; use the MJX backend to inspect contacts).

A simulation that MuJoCo flags as diverging (bad qacc / qpos / qvel warnings: C MuJoCo then resets
it to the model's rest pose) comes back as NaN with an infinite peak speed, so the env's bad-state
guard resets it exactly as an exploding MJX env. `jax.grad` / `jax.jvp` through this backend raises
`CBackendGradientError`; the MJX backend is the differentiable one.

Works under `jit`, `vmap` (any number of batch axes: they are flattened into one C batch), `lax.scan`
and inside the trainer; one `Batch` per batch size is kept and reused.
"""

from __future__ import annotations

import math
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import batch as mj_batch
from mujoco import mjx

from salamander_mjx import constants as C
from salamander_mjx import cpg, hostlaws, terrain

# Fields of the forward pass copied back (MjData names; xmat and geom_xmat are [.., 9] in C).
_DERIVED = ("xpos", "xmat", "xipos", "geom_xpos", "geom_xmat", "subtree_com", "cvel", "cdof",
            "actuator_force", "M")
_STATE = ("time", "qpos", "qvel", "qacc_warmstart")
_INPUTS = ("ctrl", "qfrc_applied")
# The incoming forward-pass fields the first substep's laws read (M: dense [nv, nv] from JAX).
_DERIVED_IN = ("geom_xpos", "geom_xmat", "subtree_com", "cdof", "M")
_OUT = _STATE + _INPUTS + _DERIVED + ("userdata", "peak")
# The CPG's parameters (`cpg.Unpacked` fields) when the host runs the CPG too (`cpg_control_step`).
_CPG_IN = ("nu", "R", "rho", "eps", "w_in", "phi_in")
_DIVERGED = np.array([int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                                       mujoco.mjtWarning.mjWARN_BADQVEL)])


class CBackendGradientError(ValueError):
    """Differentiating through the C backend was attempted."""


GRADIENT_MESSAGE = (
    "sim.backend='c' steps C MuJoCo, which JAX cannot differentiate: use sim.backend=mjx for "
    "jax.grad / jax.jvp through the physics"
)


class CPhysics:
    """Batched C MuJoCo stepping of `mj_model` for the env (see the module docstring).

    Args:
      mj_model: the env's compiled model (not modified: the batch works on its own copy).
      mjx_model: the same model in MJX (for the dense mass matrix of an incoming `mjx.Data`).
      robot: the tables the substep laws read (`hostlaws.Robot`).
      contact_geoms: [n] ids of the geoms whose friction and margin the terrain sets per env (the
        bellies, then the feet: `robot.belly_geoms`, `robot.foot_geoms`).
      nthread: threads of the C batch (0: one per CPU core).
      cpg_integrator: "rk4" or "euler", the CPG's integrator in `cpg_control_step` (cpg.integrator).
      limb_gain: g of the limb setpoints g theta (cpg.limb_gain).
    """

    def __init__(self, mj_model: mujoco.MjModel, mjx_model, robot: hostlaws.Robot, contact_geoms,
                 nthread: int = 0, cpg_integrator: str = "rk4", limb_gain: float = 1.0):
        self.model = mj_model
        self.mjx_model = mjx_model
        self.robot = robot
        self.contact_geoms = np.asarray(contact_geoms)
        if not np.array_equal(self.contact_geoms, np.concatenate([robot.belly_geoms, robot.foot_geoms])):
            raise ValueError("contact_geoms must be the belly geoms, then the foot geoms (hostlaws)")
        self.nthread = int(nthread)
        if cpg_integrator not in ("rk4", "euler"):
            raise ValueError(f"cpg_integrator={cpg_integrator!r}: must be 'rk4' or 'euler'")
        self.cpg_integrator, self.limb_gain = cpg_integrator, float(limb_gain)
        self._cpg_calls: dict[int, object] = {}
        self._batches: dict[int, tuple] = {}
        # A Batch (and Numba's thread pool) must not be used from two threads at once.
        self._lock = threading.Lock()
        d = mujoco.MjData(mj_model)
        self._shapes = {f: np.shape(getattr(d, f)) for f in _STATE + _INPUTS + _DERIVED}
        self._shapes["time"] = ()
        self._shapes["userdata"] = (C.MUD_STATE_SIZE,)
        self._shapes["peak"] = (2,)
        # The C mass matrix is sparse (the lower triangle, row by row); MJX's Data holds it dense.
        # dense[i, j] = M[_m_index[i, j]], an index into the sparse values with one zero appended
        # (a gather: XLA's CPU scatter of the same was a large share of the substep).
        nv, nm = mj_model.nv, len(mj_model.M_colind)
        self._m_index = np.full((nv, nv), nm, np.int32)
        self._m_rows = np.repeat(np.arange(nv), mj_model.M_rownnz)
        self._m_cols = np.asarray(mj_model.M_colind)
        self._m_index[self._m_rows, self._m_cols] = np.arange(nm)
        self._m_index[self._m_cols, self._m_rows] = np.arange(nm)
        self.control_step = self._make_control_step()

    # ----- host side ----------------------------------------------------------------------
    def _batch(self, n: int):
        """The C batch for n simulations with its bound arrays and the laws' buffers (made on first
        use)."""
        if n not in self._batches:
            b = mj_batch.Batch(self.model, n, nthread=self.nthread)
            views = {f: b.bind(f) for f in _STATE + _INPUTS + _DERIVED}
            views["geom_friction"] = b.expand("geom_friction")
            views["geom_margin"] = b.expand("geom_margin")
            self._batches[n] = (b, views, self._buffers(n))
        return self._batches[n]

    def _buffers(self, n: int) -> dict:
        """The laws' outputs for n envs (float64 zeros) and their work arrays ("work")."""
        nc, nv = len(self.contact_geoms), self.model.nv
        return dict(ctrl=np.zeros((n, self.model.nu)), qfrc=np.zeros((n, nv)),
                    mud=np.zeros((n, C.MUD_STATE_SIZE)), friction=np.zeros((n, nc, 3)),
                    margin=np.zeros((n, nc)), work=hostlaws.work_arrays(n, nv))

    def _sparse_m(self, m_dense) -> np.ndarray:
        """C's sparse mass-matrix values [n, nM] (float64) from dense matrices [n, nv, nv]."""
        return np.ascontiguousarray(np.asarray(m_dense, np.float64)[:, self._m_rows, self._m_cols])

    def _laws(self, tp, state, fields, m_sparse, mud, body, limb, buf):
        """`hostlaws.before_step` of every env into `buf` (ctrl, qfrc, mud, friction, margin)."""
        r = self.robot
        hostlaws.before_step(
            tp, state["qpos"], state["qvel"], fields["geom_xpos"], fields["geom_xmat"], fields["cdof"],
            fields["subtree_com"], m_sparse, self._m_index, mud, body, limb, r.belly_geoms, r.foot_geoms,
            r.point_chain, r.root_body, r.limb_qpos, r.joint_qpos, r.joint_dof, r.kp, r.kv, r.torque,
            r.rated_speed, r.no_load_speed, r.limb_ahead, r.sim_dt, r.link_radius, r.foot_radius,
            buf["ctrl"], buf["qfrc"], buf["mud"], buf["friction"], buf["margin"],
            *(buf["work"][k] for k in ("jac", "dj", "cmat", "amat", "d", "mv")),
        )

    def substep_laws(self, tp_values, qpos, qvel, fields: dict, mud, body_setpoints, limb_phase) -> dict:
        """The host twin of what `SalamanderEnv.physics_substep` applies before it steps, for n envs
        (numpy, float64): tp_values [n, 17] (`terrain.FIELDS` order), qpos [n, nq], qvel [n, nv],
        fields the forward pass ("geom_xpos" [n, ngeom, 3], "geom_xmat" [n, ngeom, 3, 3] or [.., 9],
        "subtree_com", "cdof", "M" dense [n, nv, nv]), mud [n, 8], body_setpoints [n, 6],
        limb_phase [n, 4]. Returns ctrl, qfrc (qfrc_applied), mud (the new mud state), friction
        [n, n_contact, 3] and margin [n, n_contact] (the contact geoms')."""
        f64 = lambda x: np.ascontiguousarray(x, np.float64)  # noqa: E731
        n = np.shape(qpos)[0]
        f = {k: f64(fields[k]) for k in ("geom_xpos", "subtree_com", "cdof")}
        f["geom_xmat"] = f64(fields["geom_xmat"]).reshape(n, -1, 9)
        m_sparse = self._sparse_m(fields["M"])
        buf = self._buffers(n)
        self._laws(f64(tp_values), {"qpos": f64(qpos), "qvel": f64(qvel)}, f, m_sparse, f64(mud),
                   f64(body_setpoints), f64(limb_phase), buf)
        return buf

    def _host_control_step(self, tp_values, time, qpos, qvel, warm, userdata, *rest):
        """The substep loop of one control step for every env (module docstring); rest: the
        incoming forward-pass fields (`_DERIVED_IN`, M dense), then body setpoints [.., n_substeps, 6]
        and limb phases [.., n_substeps, 4]."""
        lead = qpos.shape[:-1]
        n = math.prod(lead)
        # [n_substeps, n, 6 / 4], each substep's slice contiguous
        setpoints = rest[len(_DERIVED_IN):]
        body, limb = (np.ascontiguousarray(np.moveaxis(_flat(x, lead), 1, 0)) for x in setpoints)
        return self._substep_loop(lead, n, tp_values, time, qpos, qvel, warm, userdata,
                                  rest[: len(_DERIVED_IN)], body, limb)

    def _host_cpg_control_step(self, n_substeps, tp_values, time, qpos, qvel, warm, userdata, *rest):
        """The CPG's n_substeps steps (`hostlaws.cpg_substeps`), then the substep loop reading their
        setpoints; rest: the incoming forward-pass fields (`_DERIVED_IN`, M dense), then the CPG's
        fields (`_CPG_IN`). Returns the loop's outputs, then the CPG state (phase, amplitude, rate)."""
        lead = qpos.shape[:-1]
        n = math.prod(lead)
        nu, R, rho, eps, w_in, phi_in, phase, amplitude, rate = (
            np.ascontiguousarray(_flat(x, lead)) for x in rest[len(_DERIVED_IN):])
        body, limb = np.empty((n_substeps, n, 6)), np.empty((n_substeps, n, 4))
        with self._lock:  # Numba's thread pool, like the batch, serves one caller at a time
            hostlaws.cpg_substeps(nu, R, rho, eps, w_in, phi_in, phase, amplitude, rate, self.robot.sim_dt,
                                  self.cpg_integrator == "rk4", self.limb_gain, body, limb)
        out = self._substep_loop(lead, n, tp_values, time, qpos, qvel, warm, userdata,
                                 rest[: len(_DERIVED_IN)], body, limb)
        state = (phase, amplitude, rate)
        return out + tuple(np.asarray(x, np.float32).reshape(lead + (cpg.N_OSC,)) for x in state)

    def _substep_loop(self, lead, n, tp_values, time, qpos, qvel, warm, userdata, fields_in, body, limb):
        """Every substep of every env (n of them, batch shape `lead`) reading body [n_substeps, n, 6]
        and limb [n_substeps, n, 4]: the laws, `mj_step`, the peak speeds; the outputs of `_OUT`."""
        fields = dict(zip(_DERIVED_IN, (_flat(x, lead) for x in fields_in)))
        m_sparse = self._sparse_m(fields.pop("M"))
        fields["geom_xmat"] = fields["geom_xmat"].reshape(n, -1, 9)
        tp = np.ascontiguousarray(_flat(tp_values, lead))
        mud = np.ascontiguousarray(_flat(userdata, lead))
        peak = np.zeros((n, 2))
        failed = np.zeros(n, bool)
        g = self.contact_geoms
        r = self.robot
        with self._lock:
            b, v, buf = self._batch(n)
            v["time"][:] = _flat(time, lead)
            v["qpos"][:] = _flat(qpos, lead)
            v["qvel"][:] = _flat(qvel, lead)
            v["qacc_warmstart"][:] = _flat(warm, lead)
            # The first substep reads the incoming state's forward pass; later ones the batch's own.
            for k in range(body.shape[0]):
                self._laws(tp, v, fields, m_sparse, mud, body[k], limb[k], buf)
                mud = buf["mud"].copy()
                v["ctrl"][:] = buf["ctrl"]
                v["qfrc_applied"][:] = buf["qfrc"]
                v["geom_friction"][:, g] = buf["friction"]
                v["geom_margin"][:, g] = buf["margin"]
                before = b.warning[:, _DIVERGED, 1].copy()
                try:
                    b.step(nstep=1)
                except mj_batch.SimulationError as e:  # those kept their state; count them as diverged
                    failed[np.asarray(e.ids)] = True
                failed |= np.any(b.warning[:, _DIVERGED, 1] > before, axis=1)
                fields, m_sparse = v, v["M"]
                hostlaws.update_peak(v["qvel"], v["cvel"], v["subtree_com"], v["xipos"], r.girdle_bodies,
                                     r.root_body, peak)
            out = {f: v[f] for f in _STATE + _INPUTS + _DERIVED}
            out["userdata"] = mud
            out["peak"] = np.where(failed[:, None], np.inf, peak)
            result = []
            for f in _OUT:
                x = np.array(out[f], np.float32).reshape(lead + self._shapes[f])
                if failed.any() and f not in ("time", "peak"):
                    x.reshape((n, -1))[failed] = np.nan
                result.append(x)
        return tuple(result)

    # ----- JAX side -----------------------------------------------------------------------
    def _make_control_step(self):
        shapes = tuple(jax.ShapeDtypeStruct(self._shapes[f], jnp.float32) for f in _OUT)
        raw = _host_call(self._host_control_step, shapes)

        def control_step(tp, data: mjx.Data, body_setpoints: jax.Array, limb_phase: jax.Array):
            """The physics substeps of one control step of one env (vmap for a batch) from `data`,
            with the CPG's body setpoints [n_substeps, 6] and limb phases [n_substeps, 4] (rad):
            (data after the last substep, the peak |qvel| and girdle speed over them [2])."""
            return self._unpack(data, raw(*self._inputs(tp, data), body_setpoints, limb_phase))

        return control_step

    def cpg_control_step(self, tp, data: mjx.Data, u: cpg.Unpacked, cs: cpg.CPGState, n_substeps: int):
        """One control step of one env (vmap for a batch) with the CPG on the host too: n_substeps
        CPG steps of sim_dt from `cs` with the parameters `u` (`hostlaws.cpg_substeps`, float64: the
        same equations as `cpg.step`), then the physics substeps reading their setpoints. Returns
        (data after the last substep, the CPG state after it, the peak |qvel| and girdle speed [2])."""
        n_substeps = int(n_substeps)
        if n_substeps not in self._cpg_calls:
            osc = jax.ShapeDtypeStruct((cpg.N_OSC,), jnp.float32)
            shapes = tuple(jax.ShapeDtypeStruct(self._shapes[f], jnp.float32) for f in _OUT) + (osc,) * 3
            self._cpg_calls[n_substeps] = _host_call(
                lambda *a: self._host_cpg_control_step(n_substeps, *a), shapes)
        outs = self._cpg_calls[n_substeps](*self._inputs(tp, data), *(jnp.asarray(getattr(u, f), jnp.float32)
                                                                      for f in _CPG_IN), *cs)
        data, peak = self._unpack(data, outs[: len(_OUT)])
        return data, cpg.CPGState(*outs[len(_OUT):]), peak

    def _inputs(self, tp, data: mjx.Data) -> tuple:
        """What the host call reads of one env's state (module docstring), before the CPG's part."""
        tp_values = jnp.stack([jnp.asarray(getattr(tp, f), jnp.float32) for f in terrain.FIELDS])
        fields_in = [getattr(data, f) for f in _DERIVED_IN if f != "M"]
        return (tp_values, data.time, data.qpos, data.qvel, data.qacc_warmstart, data.userdata, *fields_in,
                mjx.full_m(self.mjx_model, data))

    def _unpack(self, data: mjx.Data, outs) -> tuple:
        """(data with the host call's `_OUT` fields, peak [2])."""
        new = dict(zip(_OUT, outs))
        peak = new.pop("peak")
        m_sparse = new.pop("M")
        m_dense = jnp.concatenate([m_sparse, jnp.zeros((1,), m_sparse.dtype)])[self._m_index]
        new["xmat"] = new["xmat"].reshape(data.xmat.shape)
        new["geom_xmat"] = new["geom_xmat"].reshape(data.geom_xmat.shape)
        return data.replace(**new, _impl=data._impl.replace(M=m_dense)), peak


def _flat(x, lead) -> np.ndarray:
    """x [*lead, ...] as float64 [prod(lead), ...]."""
    return np.asarray(x, np.float64).reshape((math.prod(lead),) + np.shape(x)[len(lead):])


def _host_call(fn, shapes):
    """`fn` as a `jax.pure_callback` (batch axes broadcast) that refuses differentiation."""

    @jax.custom_jvp
    def raw(*args):
        return jax.pure_callback(fn, shapes, *args, vmap_method="broadcast_all")

    @raw.defjvp
    def _refuse(primals, tangents):
        raise CBackendGradientError(GRADIENT_MESSAGE)

    return raw
