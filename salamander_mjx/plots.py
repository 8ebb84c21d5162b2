"""Matplotlib figures used by the commands and notebooks. Each function returns its Figure; the
caller saves or shows it. Nothing here runs physics."""

from __future__ import annotations

import pathlib

import numpy as np

from salamander_mjx import constants as C
from salamander_mjx import cpg


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _labelled(fig, ax, xlabel: str, ylabel: str, title: str):
    """Axis labels, title, a small legend and a tight layout; returns the figure."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def cpg_traces(t, sp, title: str = "CPG setpoints"):
    """Body joint setpoints [rad] (6) and limb setpoints (unwrapped, mod 2 pi) against time [s]."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for k in range(6):
        a1.plot(t, sp[:, k] + 0.6 * k, lw=0.9, label=f"joint {k + 1}")
    a1.set_ylabel("body setpoint + 0.6 k [rad]")
    a1.legend(fontsize=7, ncol=6, loc="upper right")
    for k, n in enumerate(C.LIMB_NAMES):
        a2.plot(t, np.mod(sp[:, 6 + k], 2 * np.pi), lw=0.9, label=n)
    a2.set_ylabel("limb angle mod 2 pi [rad]")
    a2.set_xlabel("time [s]")
    a2.legend(fontsize=7, ncol=4, loc="upper right")
    a1.set_title(title)
    fig.tight_layout()
    return fig


def rhythm(r: dict):
    """Frequency and amplitude against drive (output of `analysis.rhythm`)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    a1.plot(r["drive"], r["nu_body"], label="body")
    a1.plot(r["drive"], r["nu_limb"], label="limb")
    a1.set_xlabel("drive d")
    a1.set_ylabel("intrinsic frequency [Hz]")
    a1.legend()
    a2.plot(r["drive"], r["R_body"], label="body")
    a2.plot(r["drive"], r["R_limb"], label="limb")
    a2.set_xlabel("drive d")
    a2.set_ylabel("target amplitude R")
    a2.legend()
    a1.set_title("drive -> frequency (saturation outside the thresholds)")
    a2.set_title("drive -> amplitude")
    fig.tight_layout()
    return fig


def phase_lags(lags):
    """Phase lag of each left body oscillator behind the head oscillator [rad]."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    ax.plot(np.arange(len(lags)), lags, "o-")
    ax.set_xlabel("left body oscillator (0 = head)")
    ax.set_ylabel("lag behind the head [rad]")
    ax.set_title("travelling wave along the body")
    fig.tight_layout()
    return fig


def _pretrain_panel(ax, losses):
    if len(losses):
        ax.semilogy(np.arange(1, len(losses) + 1), losses)
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalized actions)")
    ax.set_title("supervised pre-training loss (Fig. 9)")


def _episode_panel(ax, y, ylabel: str, title: str):
    """Per-episode values in order of completion, with a running mean."""
    y = np.asarray(y, float)
    if len(y):
        ax.plot(y, ".", ms=2, alpha=0.4)
        k = max(1, len(y) // 50)
        ax.plot(np.convolve(y, np.ones(k) / k, mode="valid"), "r-", label=f"running mean ({k})")
        ax.legend(fontsize=8)
    ax.set_xlabel("episode (order of completion)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)


_EPISODE_PANELS = (
    ("return", "total reward", "total reward per episode (Fig. 10)"),
    ("qmax", "max Q", "max Q per episode (Fig. 11)"),
)


def training_curves(run: dict):
    """Pre-training loss, total reward per episode, max Q per episode, mean drive per chunk
    (from `rundir.load_run`)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    a = axes.ravel()
    _pretrain_panel(a[0], run["pretrain_loss"])
    ep = run["episodes"]
    for ax, (col, ylabel, title) in zip(a[1:3], _EPISODE_PANELS):
        _episode_panel(ax, ep[col].to_numpy(float) if len(ep) and col in ep else [], ylabel, title)
    m = run["metrics"]
    if len(m) and "drive_mean" in m:
        a[3].plot(m["env_steps"], m["drive_mean"])
    a[3].axhline(
        cpg.PAPER_GROUND[cpg.PARAM_NAMES.index("drive")], color="k", ls="--", lw=0.8, label="Table 1 ground"
    )
    a[3].axhline(
        cpg.PAPER_MUD[cpg.PARAM_NAMES.index("drive")],
        color="saddlebrown",
        ls="--",
        lw=0.8,
        label="Table 1 mud",
    )
    a[3].set_xlabel("env steps")
    a[3].set_ylabel("mean drive (with noise)")
    a[3].legend(fontsize=8)
    fig.tight_layout()
    return fig


def eval_progress(ev: dict, base: dict, cfg, n: int = 8):
    """Evaluation episodes: y against time for the policy and PAPER_GROUND, and the policy's
    drive (`evaluation.evaluate` results with their traces)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    T = np.arange(ev["trace"]["xy"].shape[0]) * cfg.sim.ctrl_dt
    for i in range(min(n, ev["trace"]["xy"].shape[1])):
        a1.plot(T, ev["trace"]["xy"][:, i, 1], "b-", lw=0.8, label="DDPG" if i == 0 else None)
        a1.plot(T, base["trace"]["xy"][:, i, 1], "k--", lw=0.8, label="PAPER_GROUND" if i == 0 else None)
        a2.plot(T, ev["trace"]["drive"][:, i], "b-", lw=0.8)
    a1.axhline(cfg.terrain.mud_start, color="saddlebrown", ls=":", label="mud starts")
    a1.axhline(cfg.task.target_distance, color="g", ls="--", label="target")
    a1.set_xlabel("time [s]")
    a1.set_ylabel("y [m]")
    a1.set_title("eval progress")
    a1.legend(fontsize=8)
    a2.set_xlabel("time [s]")
    a2.set_ylabel("drive d")
    a2.set_title("drive chosen by the policy")
    fig.tight_layout()
    return fig


def save(figs: dict, out) -> list[pathlib.Path]:
    """Save {file name: Figure} as PNGs in `out` (created) and close them; returns the paths."""
    plt = _plt()
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figs.items():
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        paths.append(out / name)
    return paths


def learning_curve(metrics: list[dict]):
    """Success of the periodic small evaluations (fixed starts, 1 s.e.) and of the finished
    training episodes against env steps and against wall time, episode return (Fig. 10) and
    max Q (Fig. 11) per chunk against env steps (`metrics.jsonl` rows)."""
    plt = _plt()

    def col(k):
        return np.array([r.get(k, np.nan) if r.get(k) is not None else np.nan for r in metrics], float)

    steps, wall = col("env_steps"), col("elapsed_s")
    cs, se = col("curve_success_rate"), col("curve_success_se")
    has = np.isfinite(cs)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    a = axes.ravel()
    for ax, x, xlabel in ((a[0], steps, "env steps"), (a[1], wall, "wall time since launch [s]")):
        ax.errorbar(x[has], cs[has], yerr=se[has], fmt="o-", capsize=3, label="eval, fixed starts")
        ax.plot(x, col("success_rate"), ".", ms=3, alpha=0.5, color="gray", label="training episodes")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("reached the target")
        ax.legend(fontsize=8)
    a[0].set_title("success against env steps")
    a[1].set_title("success against wall time")
    a[2].plot(steps, col("episode_return_mean"), ".-", ms=3)
    a[2].set_xlabel("env steps")
    a[2].set_ylabel("mean return of episodes ended")
    a[2].set_title("episode return (Fig. 10)")
    a[3].plot(steps, col("q_max"), ".-", ms=3)
    a[3].set_xlabel("env steps")
    a[3].set_ylabel("mean over updates of the batch max Q")
    a[3].set_title("average max Q (Fig. 11)")
    fig.tight_layout()
    return fig


def save_training_figures(
    out, losses, episodes: list, ev: dict, base: dict, cfg, metrics: list | None = None
) -> list[pathlib.Path]:
    """A run's plots/: pretrain_loss.png, episode_reward.png, episode_max_q.png, progress.png and,
    given the metrics rows, learning_curve.png."""
    plt = _plt()
    figs = {}
    fig, ax = plt.subplots(figsize=(6, 4))
    _pretrain_panel(ax, losses)
    fig.tight_layout()
    figs["pretrain_loss.png"] = fig
    for name, (col, ylabel, title) in zip(("episode_reward.png", "episode_max_q.png"), _EPISODE_PANELS):
        fig, ax = plt.subplots(figsize=(6, 4))
        _episode_panel(ax, [e[col] for e in episodes], ylabel, title)
        fig.tight_layout()
        figs[name] = fig
    figs["progress.png"] = eval_progress(ev, base, cfg)
    if metrics:
        figs["learning_curve.png"] = learning_curve(metrics)
    return save(figs, out)


def joint_traces(tr: dict, t_max: float | None = None):
    """Body joint angles and limb angles of a recorded rollout (`analysis.trace`), mud shaded."""
    plt = _plt()
    t = tr["time"]
    sel = t <= (t_max if t_max is not None else t[-1])
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    for k in range(6):
        a1.plot(t[sel], tr["joints"][sel, k] + 0.6 * k, lw=0.8)
    a1.set_ylabel("body joint + 0.6 k [rad]")
    for k, n in enumerate(C.LIMB_NAMES):
        a2.plot(t[sel], tr["joints"][sel, 6 + k] / (2 * np.pi), lw=0.9, label=n)
    a2.set_ylabel("limb revolutions")
    a2.legend(fontsize=7, ncol=4)
    a3.plot(t[sel], tr["girdle_xy"][sel, 1])
    a3.set_ylabel("y [m]")
    a3.set_xlabel("time [s]")
    for ax in (a1, a2, a3):
        mud = tr["terrain"][sel] > 0
        if mud.any():
            ax.fill_between(
                t[sel], 0, 1, where=mud, transform=ax.get_xaxis_transform(), color="saddlebrown", alpha=0.12
            )
    a1.set_title(f"{tr['controller']}: joint traces (mud shaded)")
    fig.tight_layout()
    return fig


def snapshots(tr: dict, cfg, n: int = 8):
    """Top view of the body (link centres joined, girdles marked) at `n` evenly spaced times."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 8))
    T = len(tr["time"])
    ts = np.linspace(0, T - 1, n).astype(int)
    cmap = plt.get_cmap("viridis")
    ax.axhspan(cfg.terrain.mud_start, cfg.terrain.mud_end, color="saddlebrown", alpha=0.15, label="mud")
    for j, i in enumerate(ts):
        xy = tr["link_xy"][i]
        c = cmap(j / max(1, n - 1))
        ax.plot(xy[:, 0], xy[:, 1], "-o", color=c, ms=3, lw=2, label=f"t = {tr['time'][i]:.1f} s")
        ax.plot(*xy[C.SHOULDER_LINK], "s", color=c, ms=6)
    ax.axhline(cfg.task.target_distance, color="g", ls="--", label="target")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m] (toward the target)")
    ax.set_title(f"{tr['controller']}: snapshots (square = shoulder)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    return fig


def sweep_speed(df, g: str):
    """Mean forward speed in mud and on ground, and progress, against grid parameter `g`."""
    plt = _plt()
    grid = df.attrs.get("grid", [g])
    name = df.attrs.get("controller", "")
    speed_cols = [c for c in df.columns if c.startswith("mean_speed_")]  # one per terrain kind
    means = df.groupby(g)[[*speed_cols, "progress"]].mean()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    styles = {"mud": ("o-", "saddlebrown", "in mud"), "ground": ("s-", "green", "on ground")}
    for col in sorted(speed_cols, key=lambda c: c != "mean_speed_mud"):  # mud first, as before
        kind = col[len("mean_speed_") :]
        style, color, label = styles.get(kind, ("^-", None, f"on {kind}"))
        if means[col].notna().any():
            a1.plot(means.index, means[col], style, color=color, label=label)
    a1.axhline(0, color="k", lw=0.5)
    a1.set_xlabel(g)
    a1.set_ylabel("mean forward speed [m/s]")
    a1.legend()
    a1.set_title(f"{name}: speed vs {g}" + (" (mean over other grid axes)" if len(grid) > 1 else ""))
    a2.plot(means.index, means["progress"], "o-")
    a2.set_xlabel(g)
    a2.set_ylabel(f"progress in {df.attrs.get('duration_s', float('nan')):g} s [m]")
    fig.tight_layout()
    return fig


def sweep_heatmap(df, g1: str, g2: str, value: str = "mean_speed_mud"):
    """Heat map of `value` over two grid parameters."""
    plt = _plt()
    piv = df.groupby([g1, g2])[value].mean().unstack(g2)
    fig, ax = plt.subplots(figsize=(6.5, 5))
    im = ax.pcolormesh(
        piv.columns.to_numpy(float), piv.index.to_numpy(float), piv.values, shading="nearest", cmap="viridis"
    )
    fig.colorbar(im, ax=ax, label=value)  # one cell per grid point, centred on its value
    ax.set_xlabel(g2)
    ax.set_ylabel(g1)
    ax.set_title(f"{df.attrs.get('controller', '')}: {value}")
    fig.tight_layout()
    return fig


POLICY_PARAMS = (
    "drive",
    "body_cv1",
    "body_cR1",
    "body_cR0",
    "limb_cv1",
    "limb_cR1",
    "phi_body_down",
    "phi_within_limb",
)


def sweep_policy_params(df, g: str, names=POLICY_PARAMS):
    """Mean CPG parameters a controller used in mud against grid parameter `g` (Table 1 dashed)."""
    plt = _plt()
    m = df.groupby(g)[[f"mud_{p}" for p in names]].mean()
    fig, axes = plt.subplots(2, 4, figsize=(14, 6))
    for ax, p in zip(axes.ravel(), names):
        ax.plot(m.index, m[f"mud_{p}"], "o-")
        ax.axhline(
            cpg.PAPER_GROUND[cpg.PARAM_NAMES.index(p)], color="k", ls="--", lw=0.8, label="Table 1 ground"
        )
        ax.axhline(
            cpg.PAPER_MUD[cpg.PARAM_NAMES.index(p)], color="saddlebrown", ls=":", lw=0.8, label="Table 1 mud"
        )
        ax.set_title(p)
        ax.set_xlabel(g)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{df.attrs.get('controller', '')}: mean CPG parameters used in mud")
    fig.tight_layout()
    return fig


def save_sweep_figures(df, out) -> list[pathlib.Path]:
    """All sweep figures of `df` as PNGs in `out`; returns the paths."""
    grid = df.attrs["grid"]
    figs = {f"speed_vs_{g}.png": sweep_speed(df, g) for g in grid}
    if len(grid) >= 2:
        figs[f"heatmap_{grid[0]}_{grid[1]}.png"] = sweep_heatmap(df, grid[0], grid[1])
    mud_cols = [f"mud_{p}" for p in cpg.PARAM_NAMES]
    if df[mud_cols].notna().any().any() and float(df[mud_cols].std().max()) > 1e-6:  # the controller adapts
        figs[f"policy_params_vs_{grid[0]}.png"] = sweep_policy_params(df, grid[0])
    return save(figs, out)


# ----- fixed gaits: open-loop runs and gait searches ----------------------------------------
def open_loop_paths(labels, surfaces, r: dict, cfg):
    """Girdle-midpoint paths of open-loop runs (`rollout.open_loop` result `r`), one panel per
    surface ("ground", "mud", "course"); labels / surfaces: one per env."""
    plt = _plt()
    xy = r["xy"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.5), sharey=True)
    for ax, surface in zip(axes, ("ground", "mud", "course")):
        for i, (g, s) in enumerate(zip(labels, surfaces)):
            if s == surface:
                ax.plot(xy[i, :, 0], xy[i, :, 1], label=g)
        if surface == "course":
            ax.axhspan(
                cfg.terrain.mud_start,
                max(cfg.terrain.mud_end, xy[:, :, 1].max()),
                color="saddlebrown",
                alpha=0.2,
                label="mud",
            )
        ax.axhline(cfg.task.target_distance, color="k", ls="--", lw=0.8, label="target line")
        ax.set_title(f"{surface}: girdle midpoint path")
        ax.set_xlabel("x [m]")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].set_ylabel("y [m] (target direction)")
    axes[-1].legend(fontsize=8)
    fig.tight_layout()
    return fig


def open_loop_course(labels, r: dict, cfg):
    """y against time of open-loop runs on the course (`rollout.open_loop` result), mud marked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i, g in enumerate(labels):
        ax.plot(r["time"], r["xy"][i, :, 1], label=g)
        mud = r["terrain"][i].astype(bool)
        ax.plot(r["time"][mud], r["xy"][i, mud, 1], "o", ms=2, color="saddlebrown")
    ax.axhline(cfg.terrain.mud_start, color="saddlebrown", ls=":", label="mud starts")
    return _labelled(
        fig, ax, "time [s]", "y of girdle midpoint [m]", "fixed gaits on the course (brown dots: in mud)"
    )


def open_loop_spread(labels, progress, abs_heading, n_starts: int, duration_s: float):
    """Progress [m] and |heading| [deg] over random starts, one box per gait/surface row
    (`progress`, `abs_heading`: [rows, starts]); boxes 25-75 %, whiskers 10-90 %."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, data, ylabel in (
        (axes[0], progress, f"progress in {duration_s:.0f} s [m]"),
        (axes[1], abs_heading, "|heading| of the displacement [deg]"),
    ):
        ax.boxplot(list(np.asarray(data)), whis=(10, 90), showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
    axes[1].axhline(30, color="r", ls=":", lw=0.8, label="30 deg")
    axes[1].legend(fontsize=8)
    fig.suptitle(f"fixed gaits from {n_starts} random starts (boxes 25-75 %, whiskers 10-90 %)")
    fig.tight_layout()
    return fig


def drive_scan(drives, speed_ground, speed_mud, cfg):
    """Forward speed on firm ground and in mud against the drive (other parameters Table 1 ground)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    drive = cpg.PARAM_NAMES.index("drive")
    ax.plot(drives, speed_ground, "o-", label="firm ground")
    ax.plot(drives, speed_mud, "s-", color="saddlebrown", label="mud")
    ax.axvline(
        cpg.PAPER_GROUND[drive],
        color="k",
        ls="--",
        lw=0.8,
        label=f"Table 1 ground d = {cpg.PAPER_GROUND[drive]:g}",
    )
    ax.axvline(
        cpg.PAPER_MUD[drive], color="gray", ls=":", lw=0.8, label=f"Table 1 mud d = {cpg.PAPER_MUD[drive]:g}"
    )
    ax.axvline(cfg.cpg.limb_d_high, color="r", ls="-.", lw=0.8, label="limb saturation")
    return _labelled(fig, ax, "drive d (other parameters PAPER_GROUND)", "forward speed [m/s]", "drive scan")


def success_bars(labels, rates, colors, n_episodes: int, title: str):
    """Success rate of several fixed gaits as bars, with the binomial standard error."""
    plt = _plt()
    rates = np.asarray(rates, float)
    se = np.sqrt(rates * (1 - rates) / max(n_episodes, 1))
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(labels) + 2), 4))
    ax.bar(labels, rates, yerr=se, color=colors, capsize=3)
    ax.set_ylabel(f"success rate ({n_episodes} random starts; bars: 1 s.e.)")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    plt.setp(ax.get_xticklabels(), rotation=30, ha="right")
    fig.tight_layout()
    return fig


def sensitivity_bars(rate_minus, rate_plus, rate_centre: float, delta: float, n_episodes: int):
    """Success when one mud-gait parameter moves by -delta / +delta (normalized) from PAPER_GROUND."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4))
    x = np.arange(cpg.N_PARAMS)
    ax.bar(x - 0.2, rate_minus, 0.4, label=f"-{delta}", color="tab:blue")
    ax.bar(x + 0.2, rate_plus, 0.4, label=f"+{delta}", color="tab:orange")
    ax.axhline(rate_centre, color="k", lw=1, label="PAPER_GROUND")
    ax.set_xticks(x, cpg.PARAM_NAMES, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel(f"success rate ({n_episodes} random starts)")
    ax.set_ylim(0, 1)
    ax.set_title("one mud-gait parameter moved from PAPER_GROUND (normalized units); PAPER_GROUND on ground")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def outcome_bars(labels, outcomes: list[dict], flipped, n_episodes: int, title: str):
    """Stacked fractions of every episode outcome (`evaluation.OUTCOME_KEYS`) per gait, and the
    fraction of episodes in which the robot turned upside down."""
    plt = _plt()
    keys = ["reached", "left_side", "behind", "bad_state", "time_limit"]
    colors = ["tab:green", "tab:orange", "tab:purple", "tab:red", "tab:gray"]
    fig, ax = plt.subplots(figsize=(8, 4))
    bottom = np.zeros(len(labels))
    for k, c in zip(keys, colors):
        v = np.array([o[k] for o in outcomes])
        ax.bar(range(len(labels)), v, bottom=bottom, color=c, label=k)
        bottom += v
    ax.plot(range(len(labels)), flipped, "kD", label="upside down (any time)")
    ax.set_xticks(range(len(labels)), labels, rotation=20, ha="right")
    ax.set_ylabel(f"fraction of {n_episodes} episodes")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


def sweep_compare(dfs: dict, g: str, value: str = "mean_speed_mud"):
    """`value` against grid parameter `g` for several sweeps ({label: sweep DataFrame}), e.g. the
    Table 1 gaits side by side."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, df in dfs.items():
        m = df.groupby(g)[value].mean()
        ax.plot(m.index, m.values, "o-", label=name)
    ax.axhline(0, color="k", lw=0.5)
    return _labelled(fig, ax, g, value.replace("_", " "), f"{value} against {g}")


def seeds_success(summary: dict):
    """Success per seed of a multi-seed run (`training.seeds_summary`): the policy, the
    pre-trained actor it started from (where eval.json has it), PAPER_GROUND and the best fixed
    switch on each seed's eval starts, bars with 1 binomial s.e."""
    plt = _plt()
    seeds = summary["seeds"]
    per = summary["per_seed"]
    x = np.arange(len(seeds))
    fig, ax = plt.subplots(figsize=(max(5, 1.6 * len(seeds) + 2), 4))
    bars = [
        ("success_rate", "policy", "tab:blue"),
        ("pretrained_success_rate", "pre-trained actor (no DDPG)", "tab:cyan"),
        ("baseline_success_rate", "PAPER_GROUND", "gray"),
        ("oracle_success_rate", "best fixed switch", "saddlebrown"),
    ]
    bars = [b for b in bars if any(per[str(s)].get(b[0]) is not None for s in seeds)]
    width = 0.8 / len(bars)
    for j, (key, label, color) in enumerate(bars):
        rates = np.array([np.nan if per[str(s)].get(key) is None else per[str(s)][key] for s in seeds], float)
        n = np.array([per[str(s)]["eval_episodes"] for s in seeds], float)
        se = np.sqrt(np.clip(rates * (1 - rates), 0, None) / n)
        off = (j - (len(bars) - 1) / 2) * width
        ax.bar(x + off, rates, width, yerr=se, capsize=3, color=color, label=label)
    ax.set_xticks(x, [f"seed {s}" for s in seeds])
    ax.set_ylim(0, 1)
    ax.set_ylabel("reached the target (eval episodes; bars 1 s.e.)")
    sr = summary["success_rate"]
    ax.set_title(f"policy success over {len(seeds)} seeds: mean {sr['mean']:.2f}, min {sr['min']:.2f}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


# ----- the results report (experiments/reproduce.py) -----------------------------------------
def _running_mean(y, k: int):
    y = np.asarray(y, float)
    k = max(1, min(k, len(y)))
    return np.convolve(y, np.ones(k) / k, mode="valid") if len(y) else y


def seeds_training(runs: dict):
    """Fig. 9-11 analogues for several runs ({label: `rundir.load_run` dict}): pre-training loss
    per epoch, total reward per episode and max Q per episode (running means of 1/20 of the
    episodes), one line per run."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for j, (label, run) in enumerate(runs.items()):
        c = f"C{j}"
        loss = run["pretrain_loss"]
        if len(loss):
            axes[0].semilogy(np.arange(1, len(loss) + 1), loss, color=c, label=label)
        ep = run["episodes"]
        for ax, (col, _, _) in zip(axes[1:], _EPISODE_PANELS):
            if len(ep) and col in ep:
                y = ep[col].to_numpy(float)
                ax.plot(y, ".", color=c, ms=1.5, alpha=0.25)
                k = max(1, len(y) // 20)
                ax.plot(
                    np.arange(len(_running_mean(y, k))) + k // 2, _running_mean(y, k), color=c, label=label
                )
    axes[0].set(xlabel="epoch", ylabel="MSE (normalized actions)", title="pre-training loss (Fig. 9)")
    axes[1].set(
        xlabel="episode (order of completion)", ylabel="total reward", title="reward per episode (Fig. 10)"
    )
    axes[2].set(xlabel="episode (order of completion)", ylabel="max Q", title="max Q per episode (Fig. 11)")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def joint_traces_compare(traces: list, cfg):
    """Fig. 14 analogue: the 6 body joint angles and the 4 cumulative limb angles against time for
    each recorded rollout (`analysis.trace`), one column each, the entry into mud marked."""
    plt = _plt()
    k = len(traces)
    fig, axes = plt.subplots(2, k, figsize=(6 * k, 6), sharex=True, squeeze=False)
    for j, tr in enumerate(traces):
        t = tr["time"]
        a1, a2 = axes[0, j], axes[1, j]
        for i in range(6):
            a1.plot(t, tr["joints"][:, i] + 0.6 * i, lw=0.7, label=f"joint {i + 1}")
        for i, n in enumerate(C.LIMB_NAMES):
            a2.plot(t, tr["joints"][:, 6 + i] - tr["joints"][0, 6 + i], lw=0.9, label=n)
        entry = np.flatnonzero(tr["terrain"] > 0)
        for ax in (a1, a2):
            if len(entry):
                ax.axvline(t[entry[0]], color="saddlebrown", ls="--", lw=1.2, label="enters mud")
                ax.axvspan(t[entry[0]], t[-1], color="saddlebrown", alpha=0.08)
        a1.set_title(tr["controller"])
        a1.set_ylabel("body joint angle + 0.6 k [rad]")
        a2.set_ylabel("cumulative limb angle [rad]")
        a2.set_xlabel("time [s]")
        a2.legend(fontsize=7, ncol=3)
    axes[0, 0].legend(fontsize=6, ncol=2, loc="upper right")
    fig.suptitle(f"joint traces, ground to mud at y = {cfg.terrain.mud_start:g} m (Fig. 14)")
    fig.tight_layout()
    return fig


def outcome_success(rows: list, title: str):
    """Success of each outcome row (`report.outcomes`) with its binomial s.e.; per-seed rates of a
    pooled row as dots."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    x = np.arange(len(rows))
    colors = ["gray", "tan", "saddlebrown", "peru", "tab:blue", "tab:green"]
    ax.bar(
        x,
        [r["success"] for r in rows],
        yerr=[r["success_se"] for r in rows],
        capsize=3,
        color=[colors[i % len(colors)] for i in x],
    )
    for i, r in enumerate(rows):
        if r.get("per_seed_success"):
            ax.plot(np.full(len(r["per_seed_success"]), i), r["per_seed_success"], "k.", ms=5)
    ax.set_xticks(x, [r["label"] for r in rows], rotation=20, ha="right", fontsize=8)
    ax.set_ylim(0, 1)
    n = min(r["episodes"] for r in rows)
    ax.set_ylabel("reached the target (1 s.e.)")
    ax.set_title(f"{title}; >= {n} episodes a row, dots: seeds", fontsize=10)
    fig.tight_layout()
    return fig


def heldout_success(axis: str, points: list):
    """Success against one terrain parameter: points = [(value, rows, trained: bool)], one line per
    row name, error bars 1 s.e.; the trained value marked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    points = sorted(points, key=lambda p: p[0])
    names = [r["name"] for r in points[0][1]]
    for j, name in enumerate(names):
        xs = [p[0] for p in points]
        rs = [next(r for r in p[1] if r["name"] == name) for p in points]
        ax.errorbar(
            xs,
            [r["success"] for r in rs],
            yerr=[r["success_se"] for r in rs],
            marker="o",
            capsize=3,
            label=rs[0]["label"],
            color=f"C{j}",
        )
    for v, _, trained in points:
        if trained:
            ax.axvline(v, color="k", ls=":", lw=1, label="trained value")
    ax.set_ylim(-0.02, 1.02)
    return _labelled(fig, ax, f"terrain.{axis}", "reached the target", f"held-out: success against {axis}")


def gradient_adapt(result: dict):
    """experiments.gradient_adapt: progress and drive per iteration for each seed, and the course
    success of each seed's adapted switch beside the fixed gaits (1 s.e.)."""
    plt = _plt()
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(14, 3.8))
    for j, (s, run) in enumerate(result["runs"].items()):
        h = run["history"]
        a1.plot([x["progress_m"] for x in h], color=f"C{j}", label=f"seed {s}")
        a2.plot([x["drive"] for x in h], color=f"C{j}", label=f"seed {s}")
    a1.set(xlabel="iteration", ylabel="mean progress over the horizon [m]", title="objective")
    a2.set(xlabel="iteration", ylabel="drive of the mud gait", title="drive in mud")
    rows = [run["row"] for run in result["runs"].values()] + list(result["fixed"])
    labels = [f"adapted, seed {s}" for s in result["runs"]] + [r["label"] for r in result["fixed"]]
    a3.bar(range(len(rows)), [r["success"] for r in rows], yerr=[r["success_se"] for r in rows], capsize=3)
    a3.set_xticks(range(len(rows)), labels, rotation=25, ha="right", fontsize=7)
    a3.set(ylim=(0, 1), ylabel="reached the target", title="course success")
    for ax in (a1, a2):
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def compare_curves(curves: dict, labels: dict, fixed_rows: list, target: float):
    """experiments.compare: success on the learning curve's starts against env steps and against
    wall-clock, one faint line per seed and the mean over seeds (points are the seeds' curve
    points), fixed gaits as horizontal lines, the target rate dotted."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2))
    for ax, key, xlabel, scale in (
        (axes[0], "env_steps", "env steps", 1.0),
        (axes[1], "wall_s", "wall-clock [min]", 1 / 60),
    ):
        for j, (name, seeds) in enumerate(curves.items()):
            color = f"C{j}"
            for c in seeds:
                ax.plot([p[key] * scale for p in c], [p["success"] for p in c], color=color, alpha=0.3, lw=1)
            n = min((len(c) for c in seeds), default=0)
            if n:
                x = np.mean([[p[key] * scale for p in c[:n]] for c in seeds], axis=0)
                y = np.mean([[p["success"] for p in c[:n]] for c in seeds], axis=0)
                ax.plot(
                    x, y, "o-", color=color, lw=2, label=f"{labels.get(name, name)} (mean of {len(seeds)})"
                )
        for k, r in enumerate(fixed_rows):
            ax.axhline(r["success"], color=f"C{len(curves) + k}", ls="--", lw=1, label=r["label"])
        ax.axhline(target, color="k", ls=":", lw=1)
        ax.set(
            xlabel=xlabel, ylabel="reached the target", ylim=(-0.02, 1.02), title=f"success against {xlabel}"
        )
    axes[0].set_xscale("log")  # the gradient method's env steps are orders of magnitude fewer
    axes[0].legend(fontsize=7, loc="center")
    fig.tight_layout()
    return fig


def ablation_rows(rows: list[dict]):
    """The ablation (`ablation.row` dicts): success per seed (points, 1 binomial s.e.) and the
    mean over the seeds (bar) per row; the mean mud and ground drive per seed beside Table 1's
    2.49 and 3.01 (hollow: the row's mean drive, where its seeds' own are not recorded). A row
    with no finished seed is an empty slot."""
    plt = _plt()
    names = [r["name"] for r in rows]
    x = np.arange(len(rows))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(max(8, 1.1 * len(rows) + 4), 4.2))
    labelled = False  # the legend's entries: on the first row with finished seeds
    for i, r in enumerate(rows):
        per = [r["per_seed"][str(s)] for s in r["seeds"]]
        if not per:
            continue
        ax.bar(i, r["success_mean"], 0.6, color="tab:blue", alpha=0.35)
        off = np.linspace(-0.15, 0.15, len(per)) if len(per) > 1 else np.zeros(1)
        ax.errorbar(i + off, [p["success"] for p in per], yerr=[p["se"] for p in per], fmt="o",
                    color="tab:blue", ms=4, capsize=2)
        for key, marker, color, label in (("drive_mud", "o", "saddlebrown", "mud"),
                                          ("drive_ground", "s", "tab:green", "firm ground")):
            v = np.array([np.nan if p.get(key) is None else p[key] for p in per], float)
            bx.plot(i + off, v, marker, color=color, ms=4, label=None if labelled else label)
            mean = r.get(f"{key}_mean")
            if np.isnan(v).all() and mean is not None and np.isfinite(mean):
                # runs known only from a record of the row: its mean over the seeds, hollow
                bx.plot(i, mean, marker, color=color, ms=6, mfc="none")
        labelled = True
    for a in (ax, bx):
        a.set_xlim(-0.5, len(rows) - 0.5)
    ax.set_xticks(x, names, rotation=35, ha="right")
    ax.set_ylim(0, 1.02)
    ax.set_ylabel("reached the target (per seed, 1 s.e.; bar: mean)")
    ax.set_title("success: the default with one field at the paper's value")
    for level, label in ((2.49, "Table 1 mud 2.49"), (3.01, "Table 1 ground 3.01")):
        bx.axhline(level, color="gray", ls=":", lw=1)
        bx.text(len(rows) - 0.5, level, label, fontsize=7, va="bottom", ha="right", color="gray")
    bx.set_xticks(x, names, rotation=35, ha="right")
    bx.set_ylabel("mean drive of the final policy")
    bx.set_title("drive per seed (hollow: the row mean, where its seeds' are not recorded)", fontsize=10)
    if labelled:
        bx.legend(fontsize=8)
    fig.tight_layout()
    return fig
