"""What every learner's training run shares: the stop flag (SIGTERM / Ctrl-C), config diffs,
the final evaluation (the policy beside PAPER_GROUND, the best fixed switch and the pre-trained
actor on paired starts), eval.json, the progress bar, TensorBoard, the multi-seed summary.

The DDPG run itself (pre-training, jitted chunks, metrics, checkpoints, resume) is
`learners.ddpg.trainer`; every learner is reached by name through `learners`.
"""

from __future__ import annotations

import signal
import threading

import numpy as np

from salamander_mjx import config as C
from salamander_mjx.rundir import RunDir


class StopFlag:
    """Set by SIGTERM / SIGINT while `train` runs; the loop checks it after every chunk."""

    def __init__(self):
        self.requested = False
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):  # noqa: ARG002
        self.requested = True

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def config_diff(saved: dict, current: dict, prefix: str = "") -> str:
    """The first field that differs: 'ddpg.tau: 0.005 in the checkpoint, 0.01 in config.yaml'."""
    for k in sorted(set(saved) | set(current)):
        a, b = saved.get(k, "<missing>"), current.get(k, "<missing>")
        if isinstance(a, dict) and isinstance(b, dict):
            d = config_diff(a, b, f"{prefix}{k}.")
            if d:
                return d
        elif a != b:
            return f"{prefix}{k}: {a!r} in the checkpoint, {b!r} in config.yaml"
    return ""


def _listify(a):
    return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, np.float64)]


def _eval_entry(ev: dict, name: str) -> dict:
    """One policy's block of eval.json (`evaluation.evaluate` dict -> JSON-ready)."""
    from salamander_mjx import evaluation

    n = len(ev["reached"])
    return {
        "name": name,
        "success_rate": ev["success_rate"],
        "success_se": evaluation.binomial_se(ev["success_rate"], n),
        "outcome": ev["outcome"],
        "flipped_rate": ev["flipped_rate"],
        "mean_progress_m": float(np.mean(ev["progress"])),
        "mean_time_to_target_s": float(np.nanmean(ev["time_to_target"])) if ev["reached"].any() else None,
        **{k: _listify(v) for k, v in ev.items() if k.startswith("mean_params_")},  # one per terrain kind
    }


def eval_report(
    cfg: C.Config,
    ev: dict,
    base: dict,
    extra: dict,
    oracle: dict | None = None,
    pretrained: dict | None = None,
) -> dict:
    """eval.json: the policy (`ev`) beside the fixed PAPER_GROUND gait (`base`), the best fixed
    terrain switch (`oracle`, `policy.load("best_switch")`) and the pre-trained actor the run
    started from (`pretrained`: what DDPG added is the difference), all on the same starts.

    Top-level keys summarise (success_rate, baseline_*, oracle_*, each with its binomial standard
    error); `policies` holds every outcome, time to target and the mean CPG parameters per terrain
    (physical units, Table 1 order, `param_names`) of each."""
    from salamander_mjx import cpg

    entries = {"policy": _eval_entry(ev, "policy"), "paper_ground": _eval_entry(base, "PAPER_GROUND")}
    if oracle is not None:
        entries["oracle"] = _eval_entry(oracle, "best fixed switch (policy.load('best_switch'))")
    if pretrained is not None:
        entries["pretrained"] = _eval_entry(pretrained, "pre-trained actor (no DDPG update)")
    p, b = entries["policy"], entries["paper_ground"]
    out = {
        "success_rate": p["success_rate"],
        "success_se": p["success_se"],
        "baseline_success_rate": b["success_rate"],
        "baseline_success_se": b["success_se"],
        "eval_episodes": cfg.train.eval_episodes,
        "eval_seed": cfg.seed,
        "mean_progress_m": p["mean_progress_m"],
        "baseline_mean_progress_m": b["mean_progress_m"],
        "mean_time_to_target_s": p["mean_time_to_target_s"],
        "outcome": p["outcome"],
        "baseline_outcome": b["outcome"],
        "flipped_rate": p["flipped_rate"],
        "baseline_flipped_rate": b["flipped_rate"],
        "param_names": list(cpg.PARAM_NAMES),
        **{k: v for k, v in p.items() if k.startswith("mean_params_")},
        "paper_ground": _listify(cpg.PAPER_GROUND),
        "paper_mud": _listify(cpg.PAPER_MUD),
    }
    summarised = {  # top-level copies of these policies' figures, as <name>_<field>
        "oracle": ("success_rate", "success_se", "outcome", "flipped_rate"),
        "pretrained": ("success_rate", "success_se", "mean_params_mud"),
    }
    for name, fields in summarised.items():
        if name in entries:
            out.update({f"{name}_{f}": entries[name][f] for f in fields})
    return {**out, "policies": entries, **extra}


def tensorboard(run: RunDir):
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(run.path / "tb"))


def final_evaluation(cfg: C.Config, actor_weights, env=None, pretrained=None):
    """The run's evaluation: the deterministic actor (its weights, or any `policy.Policy`: another
    learner's final policy), the fixed PAPER_GROUND gait and the best
    fixed switch in one batched rollout on the same `train.eval_episodes` starts (drawn from
    `cfg.seed`), and, given its weights, the `pretrained` actor on the same starts in a rollout of
    its own (so the first three figures do not depend on whether it is evaluated: XLA's CPU kernels
    round differently at another batch size). Returns the four `evaluation.evaluate` dicts (the
    fourth None without `pretrained`). Deterministic: the same weights and config give the same
    figures."""
    from salamander_mjx import evaluation, policy

    pol = actor_weights if isinstance(actor_weights, policy.Policy) else policy.actor(actor_weights)
    ev, base, oracle = evaluation.evaluate(
        cfg,
        [pol, policy.load("paper_ground"), policy.load("best_switch")],
        cfg.train.eval_episodes,
        env=env,
    )
    pre = None
    if pretrained is not None:
        pre = evaluation.evaluate(cfg, policy.actor(pretrained), cfg.train.eval_episodes, env=env)
    return ev, base, oracle, pre


class _Bar:
    """A tqdm bar over env steps whose clock (elapsed time, rate, ETA) is redrawn every
    `tick_s` seconds by a daemon thread while a chunk runs (XLA releases the GIL), so the display
    never goes stale for a whole chunk; the figures change once per chunk."""

    def __init__(self, total: int, initial: int, tick_s: float = 5.0, file=None):
        from tqdm.auto import tqdm

        self.tqdm = tqdm(
            total=total,
            initial=min(initial, total),
            unit="env step",
            unit_scale=True,
            dynamic_ncols=True,
            desc="train",
            mininterval=1.0,
            file=file,
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, args=(tick_s,), daemon=True)
        self._thread.start()

    def _tick(self, tick_s: float):
        while not self._stop.wait(tick_s):
            self.tqdm.refresh()

    def update(self, env_steps: int, postfix: str):
        self.tqdm.set_postfix_str(postfix, refresh=False)
        self.tqdm.update(min(env_steps, self.tqdm.total) - self.tqdm.n)

    def close(self):
        self._stop.set()
        self._thread.join()
        self.tqdm.close()


def progress_bar(enabled: bool, total: int, initial: int):
    return _Bar(total, initial) if enabled else None


def _mean_over_seeds(rows) -> list:
    """Mean over seeds of per-seed parameter vectors (None or null entries: a terrain a run never
    saw); a parameter no seed measured is NaN (null in JSON)."""
    import warnings

    rows = [r for r in rows if r is not None]
    if not rows:
        return []
    a = np.array([[np.nan if v is None else v for v in r] for r in rows], np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
        return np.nanmean(a, axis=0).tolist()


def seeds_summary(evals: dict) -> dict:
    """summary.json of a multi-seed run: {seed: eval.json dict} -> mean, spread (std, min, max)
    of the success rates of the policy, PAPER_GROUND and the best fixed switch, and each seed's
    figures."""
    seeds = sorted(evals)

    def stats(key):
        v = np.array([evals[s][key] for s in seeds if evals[s].get(key) is not None], np.float64)
        if not len(v):
            return None
        return {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()), "max": float(v.max())}

    keep = (
        "success_rate",
        "success_se",
        "baseline_success_rate",
        "oracle_success_rate",
        "pretrained_success_rate",
        "flipped_rate",
        "mean_time_to_target_s",
        "eval_episodes",
        "wall_time_s",
        "env_steps",
    )
    return {
        "seeds": seeds,
        "success_rate": stats("success_rate"),
        "baseline_success_rate": stats("baseline_success_rate"),
        "oracle_success_rate": stats("oracle_success_rate"),
        "pretrained_success_rate": stats("pretrained_success_rate"),
        "wall_time_s": stats("wall_time_s"),
        "per_seed": {str(s): {k: evals[s].get(k) for k in keep} for s in seeds},
        "mean_params_mud": _mean_over_seeds([evals[s]["mean_params_mud"] for s in seeds]),
        "mean_params_ground": _mean_over_seeds([evals[s].get("mean_params_ground") for s in seeds]),
        "param_names": evals[seeds[0]]["param_names"],
    }
