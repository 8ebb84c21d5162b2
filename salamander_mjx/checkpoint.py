"""Checkpoints of a whole training state: numpy .npz (no pickle, runs no code on load) + manifest.

Layout of a run's `checkpoints/` folder:
  ckpt_<chunk:08d>.npz   every leaf of the state pytree, stored under its name: the key path
                         joined by "/" (e.g. "ddpg/actor/0/w"), so a reader takes what it needs
                         by name (`read_leaves`)
  ckpt_<chunk:08d>.json  manifest: leaf names, shapes, dtypes, sha256 of the .npz, config, meta
  LATEST                 the file stem of the newest complete checkpoint
Each file is written to a temporary name, fsynced and renamed, and LATEST is replaced last, so a
crash at any point leaves the previous checkpoint intact and LATEST pointing at a complete one.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pathlib

import jax
import numpy as np


def _key_name(k) -> str:
    for attr in ("name", "key", "idx"):  # GetAttrKey, DictKey, SequenceKey / FlattenedIndexKey
        if hasattr(k, attr):
            return str(getattr(k, attr))
    return str(k)


def leaf_names(tree) -> list[str]:
    """The name of every leaf of `tree`: its key path joined by "/" ("ddpg/actor/0/w")."""
    return ["/".join(_key_name(k) for k in p) for p, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def atomic_write(path: pathlib.Path, data: bytes) -> None:
    """Write `data` to a temporary name, fsync it and rename it over `path` (never half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def save(directory, chunk: int, state, config: dict, meta: dict | None = None, keep: int = 2) -> pathlib.Path:
    """Write checkpoint `chunk` of pytree `state`, keep the newest `keep`; returns the .npz path."""
    d = pathlib.Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    leaves = [np.asarray(x) for x in jax.tree.leaves(state)]
    names = leaf_names(state)
    if len(set(names)) != len(names):
        raise ValueError("checkpoint: the state has two leaves of the same name")
    buf = io.BytesIO()
    np.savez(buf, **dict(zip(names, leaves)))
    blob = buf.getvalue()
    stem = f"ckpt_{chunk:08d}"
    manifest = {
        "chunk": chunk,
        "sha256": hashlib.sha256(blob).hexdigest(),
        "names": names,
        "shapes": [list(x.shape) for x in leaves],
        "dtypes": [str(x.dtype) for x in leaves],
        "config": config,
        "meta": meta or {},
        "jax": jax.__version__,
    }
    atomic_write(d / f"{stem}.npz", blob)
    atomic_write(d / f"{stem}.json", json.dumps(manifest, indent=1).encode())
    atomic_write(d / "LATEST", stem.encode())
    for old in sorted(d.glob("ckpt_*.npz"))[:-keep]:  # only after LATEST points at the new one
        old.unlink(missing_ok=True)
        old.with_suffix(".json").unlink(missing_ok=True)
    return d / f"{stem}.npz"


def latest(directory) -> pathlib.Path | None:
    """The newest complete checkpoint's .npz, or None."""
    p = pathlib.Path(directory) / "LATEST"
    if not p.is_file():
        return None
    return pathlib.Path(directory) / (p.read_text().strip() + ".npz")


def load(npz_path, template):
    """Load a checkpoint into the structure of `template`; returns (state, manifest).

    Raises:
      ValueError: the file is corrupt (hash mismatch, truncated) or incompatible with the template
        (the message names the first leaf that differs and both shapes/dtypes).
    """
    npz_path = pathlib.Path(npz_path)
    manifest_path = npz_path.with_suffix(".json")
    if not npz_path.is_file() or not manifest_path.is_file():
        raise ValueError(f"checkpoint {npz_path}: missing .npz or .json manifest")
    try:
        manifest = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"checkpoint {manifest_path}: corrupt manifest ({e})") from None
    blob = npz_path.read_bytes()
    if hashlib.sha256(blob).hexdigest() != manifest.get("sha256"):
        raise ValueError(f"checkpoint {npz_path}: corrupt (sha256 differs from its manifest)")
    names = leaf_names(template)
    t_leaves, treedef = jax.tree.flatten(template)
    if manifest["names"] != names:
        diff = next(
            (i for i, (a, b) in enumerate(zip(manifest["names"], names)) if a != b),
            min(len(names), len(manifest["names"])),
        )
        a = manifest["names"][diff] if diff < len(manifest["names"]) else "<none>"
        b = names[diff] if diff < len(names) else "<none>"
        raise ValueError(
            f"checkpoint {npz_path}: incompatible structure: leaf {diff} is {a} in the "
            f"checkpoint but {b} in this run ({len(manifest['names'])} vs {len(names)} leaves)"
        )
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        leaves = [z[name] for name in names]
    for name, x, t in zip(names, leaves, t_leaves):
        t = np.asarray(t) if not hasattr(t, "shape") else t
        if tuple(x.shape) != tuple(t.shape) or np.dtype(x.dtype) != np.dtype(t.dtype):
            raise ValueError(
                f"checkpoint {npz_path}: incompatible leaf {name}: checkpoint has "
                f"{x.dtype}{list(x.shape)}, this run expects {np.dtype(t.dtype)}{list(t.shape)}"
            )
    return jax.tree.unflatten(treedef, leaves), manifest


def read_leaves(npz_path, names) -> dict:
    """{name: array} of the named leaves of a checkpoint (verified against its manifest's sha256);
    a name not in the checkpoint is left out."""
    npz_path = pathlib.Path(npz_path)
    manifest_path = npz_path.with_suffix(".json")
    if not npz_path.is_file() or not manifest_path.is_file():
        raise ValueError(f"checkpoint {npz_path}: missing .npz or .json manifest")
    blob = npz_path.read_bytes()
    if hashlib.sha256(blob).hexdigest() != json.loads(manifest_path.read_text()).get("sha256"):
        raise ValueError(f"checkpoint {npz_path}: corrupt (sha256 differs from its manifest)")
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        return {n: z[n] for n in names if n in z.files}
