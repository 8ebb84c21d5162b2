"""C MuJoCo stepping of the env's physics substeps inside jitted JAX code (`sim.backend = "c"`).

One `mj_step` of every env in a batch runs in MuJoCo's own batched C stepping (`mujoco.batch.Batch`,
a thread pool with the GIL released), called through `jax.pure_callback`; everything around it (the
CPG ODE, servo targets, the terrain's contact properties and mud forces, reward, guards, resets)
stays in JAX, as with the MJX backend. The state makes a round trip each substep:

  JAX -> C   time, qpos [17], qvel [16], qacc_warmstart [16], ctrl [10], qfrc_applied [16], and the
             contact geoms' friction [n_contact, 3] and margin [n_contact] (per env: the mud);
  C -> JAX   the new time, qpos, qvel, qacc_warmstart, and the fields of the forward pass of that
             step that the env reads (body and geom poses, subtree_com, cvel, cdof, the mass matrix,
             actuator forces), i.e. what `mjx.step` leaves in its Data, in float32.

As with `mj_step` and `mjx.step`, the derived fields describe the positions before the step's
integration. `pipeline_state` stays an `mjx.Data`; its contact and constraint arrays are not filled
(nothing in the env reads them; use the MJX backend to inspect contacts).

A simulation that MuJoCo flags as diverging (bad qacc / qpos / qvel warnings: C MuJoCo then resets
it to the model's rest pose) comes back as NaN, so the env's bad-state guard resets it exactly as an
exploding MJX env. `jax.grad` / `jax.jvp` through this backend raises `CBackendGradientError`; the
MJX backend is the differentiable one.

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

# Fields of the forward pass copied back (MjData names; xmat and geom_xmat are [.., 9] in C).
_DERIVED = ("xpos", "xmat", "xipos", "geom_xpos", "geom_xmat", "subtree_com", "cvel", "cdof",
            "actuator_force", "M")
_STATE = ("time", "qpos", "qvel", "qacc_warmstart")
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
      contact_geoms: [n] ids of the geoms whose friction and margin the terrain sets per env.
      nthread: threads of the C batch (0: one per CPU core).
    """

    def __init__(self, mj_model: mujoco.MjModel, contact_geoms: np.ndarray, nthread: int = 0):
        self.model = mj_model
        self.contact_geoms = np.asarray(contact_geoms)
        self.nthread = int(nthread)
        self._batches: dict[int, mj_batch.Batch] = {}
        self._lock = threading.Lock()  # a Batch must not be used from two threads at once
        d = mujoco.MjData(mj_model)
        self._shapes = {f: np.shape(getattr(d, f)) for f in _STATE + ("ctrl", "qfrc_applied") + _DERIVED}
        self._shapes["time"] = ()
        # The C mass matrix is sparse (the lower triangle, row by row); MJX's Data holds it dense.
        # dense[i, j] = M[_m_index[i, j]], an index into the sparse values with one zero appended
        # (a gather: XLA's CPU scatter of the same was a large share of the substep).
        nv, nm = mj_model.nv, len(mj_model.M_colind)
        self._m_index = np.full((nv, nv), nm, np.int32)
        rows = np.repeat(np.arange(nv), mj_model.M_rownnz)
        self._m_index[rows, mj_model.M_colind] = np.arange(nm)
        self._m_index[mj_model.M_colind, rows] = np.arange(nm)
        self.step = self._make_step()

    # ----- host side ----------------------------------------------------------------------
    def _batch(self, n: int):
        """The C batch for n simulations with its bound arrays (made on first use)."""
        if n not in self._batches:
            b = mj_batch.Batch(self.model, n, nthread=self.nthread)
            views = {f: b.bind(f) for f in _STATE + ("ctrl", "qfrc_applied") + _DERIVED}
            views["geom_friction"] = b.expand("geom_friction")
            views["geom_margin"] = b.expand("geom_margin")
            self._batches[n] = (b, views)
        return self._batches[n]

    def _host_step(self, time, qpos, qvel, warm, ctrl, qfrc, friction, margin):
        lead = qpos.shape[:-1]
        n = math.prod(lead)
        flat = lambda x, tail: np.asarray(x, np.float64).reshape((n,) + tail)  # noqa: E731
        with self._lock:
            b, v = self._batch(n)
            v["time"][:] = flat(time, ())
            v["qpos"][:] = flat(qpos, self._shapes["qpos"])
            v["qvel"][:] = flat(qvel, self._shapes["qvel"])
            v["qacc_warmstart"][:] = flat(warm, self._shapes["qacc_warmstart"])
            v["ctrl"][:] = flat(ctrl, self._shapes["ctrl"])
            v["qfrc_applied"][:] = flat(qfrc, self._shapes["qfrc_applied"])
            g = self.contact_geoms
            v["geom_friction"][:, g] = flat(friction, (len(g), 3))
            v["geom_margin"][:, g] = flat(margin, (len(g),))
            before = b.warning[:, _DIVERGED, 1].copy()
            failed = np.zeros(n, bool)
            try:
                b.step(nstep=1)
            except mj_batch.SimulationError as e:  # those kept their state; count them as diverged
                failed[np.asarray(e.ids)] = True
            failed |= np.any(b.warning[:, _DIVERGED, 1] > before, axis=1)
            out = []
            for f in _STATE + _DERIVED:
                x = np.array(v[f], np.float32).reshape(lead + self._shapes[f])
                if failed.any() and f != "time":
                    x.reshape((n, -1))[failed] = np.nan
                out.append(x)
        return tuple(out)

    # ----- JAX side -----------------------------------------------------------------------
    def _make_step(self):
        shapes = tuple(jax.ShapeDtypeStruct(self._shapes[f], jnp.float32) for f in _STATE + _DERIVED)

        @jax.custom_jvp
        def raw(time, qpos, qvel, warm, ctrl, qfrc, friction, margin):
            return jax.pure_callback(
                self._host_step, shapes, time, qpos, qvel, warm, ctrl, qfrc, friction, margin,
                vmap_method="broadcast_all",
            )

        @raw.defjvp
        def _refuse(primals, tangents):
            raise CBackendGradientError(GRADIENT_MESSAGE)

        def step(data: mjx.Data, friction: jax.Array, margin: jax.Array) -> mjx.Data:
            """`mj_step` of one env (vmap for a batch) from `data`'s state, controls and applied
            forces, with the contact geoms' friction [n_contact, 3] and margin [n_contact]; returns
            `data` with the new state and the step's forward-pass fields."""
            outs = raw(data.time, data.qpos, data.qvel, data.qacc_warmstart, data.ctrl, data.qfrc_applied,
                       friction, margin)
            new = dict(zip(_STATE + _DERIVED, outs))
            m_sparse = new.pop("M")
            m_dense = jnp.concatenate([m_sparse, jnp.zeros((1,), m_sparse.dtype)])[self._m_index]
            new["xmat"] = new["xmat"].reshape(data.xmat.shape)
            new["geom_xmat"] = new["geom_xmat"].reshape(data.geom_xmat.shape)
            return data.replace(**new, _impl=data._impl.replace(M=m_dense))

        return step
