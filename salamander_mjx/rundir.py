"""A training run's directory, written and read by this module only.

    runs/<name>/
      config.yaml          the resolved config (every field)
      pretrain_loss.json   supervised pre-training MSE per epoch
      metrics.jsonl        one row per training chunk (`learners.ddpg.trainer.summarize`)
      episodes.json        every finished training episode: chunk, return, qmax, reached, progress
      startup.json         seconds from the call to a compiled chunk, and its phases
      eval.json            the final evaluation (`training.eval_report`)
      checkpoints/         `checkpoint` files: the whole training state, atomically replaced
      plots/*.png          figures (`plots`)
      tb/                  TensorBoard events, if tensorboardX is installed

Every file is replaced atomically (temporary name, fsync, rename) or appended line by line, so a
crash or SIGTERM never leaves a half-written file in place of a good one.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import time

import numpy as np
import yaml

from salamander_mjx import checkpoint

ACTOR_PREFIX = "ddpg/actor"
"""Checkpoint leaf names of the actor's layers: ddpg/actor/<i>/w and ddpg/actor/<i>/b."""


def _atomic_text(path: pathlib.Path, text: str) -> None:
    checkpoint.atomic_write(path, text.encode())


def _json_safe(x):
    """JSON-ready copy: numpy arrays and scalars as lists and floats, non-finite floats as None."""
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return _json_safe(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    return x


def save_json(path, obj) -> None:
    """Write `obj` as JSON to `path` atomically (numpy values converted, non-finite as null)."""
    _atomic_text(pathlib.Path(path), json.dumps(_json_safe(obj), indent=1))


def load_json(path):
    """Read a JSON file written by `save_json`."""
    return json.loads(pathlib.Path(path).read_text())


class RunDir:
    """The files of one run directory (see the module docstring)."""

    def __init__(self, path, writes: bool = True):
        """writes=False: a reader of the run (every save and append is skipped, the checks still
        run): the processes other than process 0 of a run over several processes."""
        self.path = pathlib.Path(path)
        self.checkpoints = self.path / "checkpoints"
        self.plots = self.path / "plots"
        self.writes = writes

    def create(self, config: dict) -> None:
        """Start a new run here: refuses a directory that already holds checkpoints."""
        if self.checkpoints.exists() and any(self.checkpoints.iterdir()):
            raise ValueError(
                f"run directory {self.path} already has checkpoints: resume it or use another one"
            )
        if not self.writes:
            return
        self.plots.mkdir(parents=True, exist_ok=True)
        _atomic_text(self.path / "config.yaml", yaml.safe_dump(config, sort_keys=False))

    def is_run(self) -> bool:
        return (self.path / "config.yaml").is_file()

    def config(self) -> dict:
        if not self.is_run():
            raise ValueError(f"{self.path} is not a run directory (no config.yaml)")
        return yaml.safe_load((self.path / "config.yaml").read_text())

    # ----- logs ---------------------------------------------------------------------------
    def append_metrics(self, row: dict) -> None:
        """One line per chunk; a figure not measured in that chunk is NaN (Python's json reads it)."""
        if not self.writes:
            return
        with open(self.path / "metrics.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()

    def metrics(self) -> list[dict]:
        p = self.path / "metrics.jsonl"
        return [json.loads(x) for x in p.read_text().splitlines() if x.strip()] if p.is_file() else []

    def episodes(self) -> list[dict]:
        p = self.path / "episodes.json"
        return json.loads(p.read_text()) if p.is_file() else []

    def save_episodes(self, episodes: list[dict]) -> None:
        if not self.writes:
            return
        _atomic_text(self.path / "episodes.json", json.dumps(episodes))

    def truncate(self, chunk: int) -> None:
        """Drop metric rows and episodes logged after `chunk` (a resume recomputes them)."""
        if not self.writes:
            return
        rows = [r for r in self.metrics() if r["chunk"] <= chunk]
        _atomic_text(self.path / "metrics.jsonl", "".join(json.dumps(r) + "\n" for r in rows))
        if (self.path / "episodes.json").is_file():
            self.save_episodes([e for e in self.episodes() if e["chunk"] <= chunk])

    def pretrain_loss(self) -> list[float] | None:
        p = self.path / "pretrain_loss.json"
        return json.loads(p.read_text()) if p.is_file() else None

    def save_pretrain_loss(self, losses) -> None:
        if not self.writes:
            return
        _atomic_text(self.path / "pretrain_loss.json", json.dumps([float(x) for x in np.asarray(losses)]))

    def startup(self) -> dict | None:
        p = self.path / "startup.json"
        return json.loads(p.read_text()) if p.is_file() else None

    def save_startup(self, phases: dict) -> None:
        if not self.writes:
            return
        _atomic_text(self.path / "startup.json", json.dumps(_json_safe(phases), indent=1))

    def eval(self) -> dict | None:
        p = self.path / "eval.json"
        return json.loads(p.read_text()) if p.is_file() else None

    def save_eval(self, result: dict) -> None:
        if not self.writes:
            return
        _atomic_text(self.path / "eval.json", json.dumps(_json_safe(result), indent=1))

    # ----- checkpoints --------------------------------------------------------------------
    def save_checkpoint(
        self, chunk: int, state, config: dict, meta: dict | None = None
    ) -> pathlib.Path | None:
        """Write checkpoint `chunk` of `state` (host arrays, or arrays this process can read);
        None for a reader."""
        if not self.writes:
            return None
        return checkpoint.save(self.checkpoints, chunk, state, config, meta)

    def latest_checkpoint(self) -> pathlib.Path | None:
        return checkpoint.latest(self.checkpoints)

    def load(self) -> dict:
        """The run as data: dir, config (dict), metrics and episodes (pandas DataFrames),
        pretrain_loss (list), eval (dict, None until the run has finished)."""
        import pandas as pd

        return {
            "dir": self.path,
            "config": self.config(),
            "metrics": pd.DataFrame(self.metrics()),
            "episodes": pd.DataFrame(self.episodes()),
            "eval": self.eval(),
            "pretrain_loss": self.pretrain_loss() or [],
        }


def load_run(run_dir) -> dict:
    """`RunDir(run_dir).load()`: a training run directory as data."""
    return RunDir(run_dir).load()


def load_actor(path, part: str = "actor") -> list:
    """The actor weights of a run: `path` is a run directory (latest checkpoint), its
    `checkpoints/` folder or a checkpoint `.npz`. Read by name (ACTOR_PREFIX/<i>/w, b).
    part "anchor": the frozen pre-trained actor the run started from (`DDPGState.anchor`)."""
    if part not in ("actor", "anchor"):
        raise ValueError(f"policy: part={part!r}; allowed: 'actor' (trained) or 'anchor' (pre-trained)")
    prefix = ACTOR_PREFIX.rsplit("/", 1)[0] + "/" + part
    p = pathlib.Path(path)
    if p.is_dir():
        npz = checkpoint.latest(p / "checkpoints" if (p / "checkpoints").is_dir() else p)
        if npz is None:
            raise ValueError(
                f"policy: {p} holds no checkpoint (expected a run directory or checkpoints/ with LATEST)"
            )
    elif p.suffix == ".npz" and p.is_file():
        npz = p
    else:
        raise ValueError(f"policy: {str(path)!r} is neither a run directory nor a checkpoint .npz")
    manifest = json.loads(npz.with_suffix(".json").read_text())
    n_layers = sum(
        1 for name in manifest["names"] if name.startswith(prefix + "/") and name.endswith("/w")
    )
    names = [f"{prefix}/{i}/{k}" for i in range(n_layers) for k in ("w", "b")]
    leaves = checkpoint.read_leaves(npz, names)
    if n_layers == 0 or len(leaves) != len(names):
        raise ValueError(f"policy: checkpoint {npz} holds no complete actor ({prefix}/<i>/w, b)")
    return [{"w": leaves[f"{prefix}/{i}/w"], "b": leaves[f"{prefix}/{i}/b"]} for i in range(n_layers)]


class Stages:
    """Results saved as they finish (DIR/stages/<name>.json), keyed by a hash of their inputs: a
    re-run with the same inputs reuses every finished stage, so an interrupted long command loses at
    most the stage in progress (experiments.reproduce, experiments.compare).

        stages = Stages(out, {"config": ..., "runs": ...})
        rows = stages.get("course", lambda: report.outcomes(cfg, runs, 128))   # JSON form
    """

    def __init__(self, root: pathlib.Path, inputs: dict, writes: bool = True):
        """writes=False: a process of a run over several processes that does not write
        (`runtime.is_writer`): it reads saved stages as the writer does (a shared file system) and
        computes the others with it (their collectives need every process), saving nothing."""
        self.root = root / "stages"
        self.writes = writes
        if writes:
            self.root.mkdir(parents=True, exist_ok=True)
        self.key = hashlib.sha256(json.dumps(inputs, sort_keys=True, default=str).encode()).hexdigest()[:16]
        self.timings: dict[str, float] = {}

    def saved(self, name: str):
        """The saved value of stage `name` for these inputs (JSON form), or None (a stage's value is
        never None: `get` would compute it again)."""
        path = self.root / f"{name}.json"
        if path.is_file():
            saved = load_json(path)
            if saved.get("key") == self.key:
                self.timings[name] = saved["wall_s"]
                return saved["value"]
        return None

    def get(self, name: str, fn):
        value = self.saved(name)
        if value is not None:
            return value
        path = self.root / f"{name}.json"
        t = time.perf_counter()
        value = fn()
        wall = time.perf_counter() - t
        self.timings[name] = wall
        if not self.writes:
            return json.loads(json.dumps(_json_safe(value)))  # the JSON form the writer reads back
        save_json(path, {"key": self.key, "wall_s": wall, "value": value})
        return load_json(path)["value"]  # the JSON form, as a re-run would see it
