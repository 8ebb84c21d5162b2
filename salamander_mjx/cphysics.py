"""C MuJoCo stepping of the env's physics substeps inside jitted JAX code (`sim.backend = "c"`).

One host call per control step (`jax.pure_callback`) runs the whole substep loop of every env in the
batch: per substep the servo law, the mud's state, the mud forces and the terrain's contact
properties (the env's own equations, `SalamanderEnv.substep_laws` and `contact_properties`, written
once against an array namespace and run here in numpy, float64, vectorised over the envs), then
one `mj_step` of every env in MuJoCo's own batched C stepping (`mujoco.batch.Batch`, a thread pool
with the GIL released), and the peak speeds the env's guard reads. The CPG does not depend on the
physics, so its setpoints for the whole control step are computed in JAX first and passed in, as
on the MJX path. The state makes one round trip per control step:

  JAX -> host  the terrain parameters, time, qpos [17], qvel [16], qacc_warmstart [16], the mud state
               [8], the forward-pass fields of the incoming state that the first substep's laws read,
               and the CPG's body setpoints [n_substeps, 6] and limb phases [n_substeps, 4];
  host -> JAX  the new time, qpos, qvel, qacc_warmstart, mud state, the last substep's ctrl and
               qfrc_applied, its forward-pass fields (body and geom poses, subtree_com, cvel, cdof,
               the mass matrix, actuator forces), i.e. what `mjx.step` leaves in its Data, in
               float32, and the peak |qvel| and girdle speed over the substeps [2].

As with `mj_step` and `mjx.step`, the derived fields describe the positions before the step's
integration. `pipeline_state` stays an `mjx.Data`; its contact and constraint arrays are not filled
(nothing in the env reads them; use the MJX backend to inspect contacts).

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
from types import SimpleNamespace
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import batch as mj_batch
from mujoco import mjx

from salamander_mjx import constants as C
from salamander_mjx import terrain

# Fields of the forward pass copied back (MjData names; xmat and geom_xmat are [.., 9] in C).
_DERIVED = ("xpos", "xmat", "xipos", "geom_xpos", "geom_xmat", "subtree_com", "cvel", "cdof",
            "actuator_force", "M")
_STATE = ("time", "qpos", "qvel", "qacc_warmstart")
_INPUTS = ("ctrl", "qfrc_applied")
# The incoming forward-pass fields the first substep's laws read (M: dense [nv, nv] from JAX).
_DERIVED_IN = ("xipos", "geom_xpos", "geom_xmat", "subtree_com", "cvel", "cdof", "M")
_OUT = _STATE + _INPUTS + _DERIVED + ("userdata", "peak")
_DIVERGED = np.array([int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                                       mujoco.mjtWarning.mjWARN_BADQVEL)])


class CBackendGradientError(ValueError):
    """Differentiating through the C backend was attempted."""


GRADIENT_MESSAGE = (
    "sim.backend='c' steps C MuJoCo, which JAX cannot differentiate: use sim.backend=mjx for "
    "jax.grad / jax.jvp through the physics"
)


class Laws(NamedTuple):
    """The env's equations the host loop runs with `xp=numpy` (`SalamanderEnv`): `substep(tp, data,
    body_setpoints, limb_phase, M, xp) -> (ctrl, qfrc_applied, mud_state)`, `contact(tp, data, mud,
    xp) -> (friction, margin)`, `peak(data, peak, xp) -> peak`."""

    substep: Callable
    contact: Callable
    peak: Callable


class CPhysics:
    """Batched C MuJoCo stepping of `mj_model` for the env (see the module docstring).

    Args:
      mj_model: the env's compiled model (not modified: the batch works on its own copy).
      contact_geoms: [n] ids of the geoms whose friction and margin the terrain sets per env.
      nthread: threads of the C batch (0: one per CPU core).
      laws: the env's substep equations (`Laws`).
    """

    def __init__(self, mj_model: mujoco.MjModel, contact_geoms: np.ndarray, nthread: int, laws: Laws):
        self.model = mj_model
        self.contact_geoms = np.asarray(contact_geoms)
        self.nthread = int(nthread)
        self.laws = laws
        self._mjx_model = mjx.put_model(mj_model)  # for the dense mass matrix of an incoming mjx.Data
        self._batches: dict[int, tuple] = {}
        self._lock = threading.Lock()  # a Batch must not be used from two threads at once
        d = mujoco.MjData(mj_model)
        self._shapes = {f: np.shape(getattr(d, f)) for f in _STATE + _INPUTS + _DERIVED}
        self._shapes["time"] = ()
        self._shapes["userdata"] = (C.MUD_STATE_SIZE,)
        # The C mass matrix is sparse (the lower triangle, row by row); MJX's Data holds it dense.
        # dense[i, j] = M[_m_index[i, j]], an index into the sparse values with one zero appended
        # (a gather: XLA's CPU scatter of the same was a large share of the substep).
        nv, nm = mj_model.nv, len(mj_model.M_colind)
        self._m_index = np.full((nv, nv), nm, np.int32)
        rows = np.repeat(np.arange(nv), mj_model.M_rownnz)
        self._m_index[rows, mj_model.M_colind] = np.arange(nm)
        self._m_index[mj_model.M_colind, rows] = np.arange(nm)
        self.control_step = self._make_control_step()

    # ----- host side ----------------------------------------------------------------------
    def _batch(self, n: int):
        """The C batch for n simulations with its bound arrays (made on first use)."""
        if n not in self._batches:
            b = mj_batch.Batch(self.model, n, nthread=self.nthread)
            views = {f: b.bind(f) for f in _STATE + _INPUTS + _DERIVED}
            views["geom_friction"] = b.expand("geom_friction")
            views["geom_margin"] = b.expand("geom_margin")
            self._batches[n] = (b, views)
        return self._batches[n]

    def _dense_m(self, m_sparse: np.ndarray) -> np.ndarray:
        """Dense mass matrices [n, nv, nv] from C's sparse values [n, nM]."""
        ext = np.concatenate([m_sparse, np.zeros(m_sparse.shape[:-1] + (1,), m_sparse.dtype)], axis=-1)
        return ext[..., self._m_index]

    def _host_control_step(self, tp_values, time, qpos, qvel, warm, userdata, *rest):
        """The substep loop of one control step for every env (module docstring); rest: the
        incoming forward-pass fields (`_DERIVED_IN`), then body setpoints [.., n, 6] and limb phases
        [.., n, 4]."""
        lead = qpos.shape[:-1]
        n = math.prod(lead)
        flat = lambda x: np.asarray(x, np.float64).reshape((n,) + np.shape(x)[len(lead):])  # noqa: E731
        fields = dict(zip(_DERIVED_IN, (flat(x) for x in rest[: len(_DERIVED_IN)])))
        body, limb = (flat(x) for x in rest[len(_DERIVED_IN) :])
        tp = terrain.TerrainParams(**dict(zip(terrain.FIELDS, flat(tp_values).T)))
        mud = flat(userdata)
        peak = np.zeros((n, 2))
        failed = np.zeros(n, bool)
        g = self.contact_geoms
        with self._lock:
            b, v = self._batch(n)
            v["time"][:] = flat(time)
            v["qpos"][:] = flat(qpos)
            v["qvel"][:] = flat(qvel)
            v["qacc_warmstart"][:] = flat(warm)
            # The first substep reads the incoming state's forward pass; later ones the batch's own.
            now = SimpleNamespace(qpos=v["qpos"], qvel=v["qvel"], **fields)
            m_dense = fields.pop("M")
            for k in range(body.shape[1]):
                now.userdata = mud
                ctrl, qfrc, mud = self.laws.substep(tp, now, body[:, k], limb[:, k], m_dense, np)
                friction, margin = self.laws.contact(tp, now, mud, np)
                v["ctrl"][:] = ctrl
                v["qfrc_applied"][:] = qfrc
                v["geom_friction"][:, g] = friction
                v["geom_margin"][:, g] = margin
                before = b.warning[:, _DIVERGED, 1].copy()
                try:
                    b.step(nstep=1)
                except mj_batch.SimulationError as e:  # those kept their state; count them as diverged
                    failed[np.asarray(e.ids)] = True
                failed |= np.any(b.warning[:, _DIVERGED, 1] > before, axis=1)
                now = self._live(v)
                m_dense = self._dense_m(v["M"])
                peak = self.laws.peak(now, peak, np)
            out = {f: v[f] for f in _STATE + _INPUTS + _DERIVED}
            out["userdata"] = mud
            out["peak"] = np.where(failed[:, None], np.inf, peak)
            result = []
            for f in _OUT:
                x = np.array(out[f], np.float32).reshape(lead + self._shapes.get(f, (2,)))
                if failed.any() and f not in ("time", "peak"):
                    x.reshape((n, -1))[failed] = np.nan
                result.append(x)
        return tuple(result)

    def _live(self, v: dict) -> SimpleNamespace:
        """The batch's state and forward-pass fields as the laws read them (views, no copies)."""
        n = v["qpos"].shape[0]
        live = {f: v[f] for f in _DERIVED_IN if f != "M"}
        live["geom_xmat"] = v["geom_xmat"].reshape(n, -1, 3, 3)
        return SimpleNamespace(qpos=v["qpos"], qvel=v["qvel"], **live)

    # ----- JAX side -----------------------------------------------------------------------
    def _make_control_step(self):
        shapes = tuple(
            jax.ShapeDtypeStruct(self._shapes.get(f, (2,)), jnp.float32) for f in _OUT
        )

        @jax.custom_jvp
        def raw(*args):
            return jax.pure_callback(self._host_control_step, shapes, *args, vmap_method="broadcast_all")

        @raw.defjvp
        def _refuse(primals, tangents):
            raise CBackendGradientError(GRADIENT_MESSAGE)

        def control_step(tp, data: mjx.Data, body_setpoints: jax.Array, limb_phase: jax.Array):
            """The physics substeps of one control step of one env (vmap for a batch) from `data`,
            with the CPG's body setpoints [n_substeps, 6] and limb phases [n_substeps, 4] (rad):
            (data after the last substep, the peak |qvel| and girdle speed over them [2])."""
            tp_values = jnp.stack([jnp.asarray(getattr(tp, f), jnp.float32) for f in terrain.FIELDS])
            fields_in = [getattr(data, f) for f in _DERIVED_IN if f != "M"]
            m_dense = mjx.full_m(self._mjx_model, data)
            outs = raw(tp_values, data.time, data.qpos, data.qvel, data.qacc_warmstart, data.userdata,
                       *fields_in, m_dense, body_setpoints, limb_phase)
            new = dict(zip(_OUT, outs))
            peak = new.pop("peak")
            m_sparse = new.pop("M")
            m_dense = jnp.concatenate([m_sparse, jnp.zeros((1,), m_sparse.dtype)])[self._m_index]
            new["xmat"] = new["xmat"].reshape(data.xmat.shape)
            new["geom_xmat"] = new["geom_xmat"].reshape(data.geom_xmat.shape)
            return data.replace(**new, _impl=data._impl.replace(M=m_dense)), peak

        return control_step
