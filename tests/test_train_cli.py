"""experiments.train end to end on the smoke config: outputs, kill-and-resume equivalence, bad input."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _train(*args, env=None, timeout=600):
    e = dict(os.environ, **(env or {}))
    e.setdefault("SALAMANDER_CPU_DEVICES", "1")
    return subprocess.run(
        [sys.executable, "-m", "experiments.train", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=e,
    )


def _arrays(npz):
    with np.load(npz, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def golden(smoke_run):
    """The session's smoke training run (tests/conftest.py; read-only: tests copy it to change it)."""
    return smoke_run


def test_smoke_run_writes_everything(golden):
    for f in ("config.yaml", "metrics.jsonl", "eval.json", "pretrain_loss.json", "checkpoints/LATEST"):
        assert (golden / f).is_file(), f
    for f in ("pretrain_loss", "episode_reward", "episode_max_q", "progress", "learning_curve"):
        assert (golden / "plots" / f"{f}.png").stat().st_size > 1000
    ev = json.loads((golden / "eval.json").read_text())
    for k in (
        "success_rate",
        "success_se",
        "baseline_success_rate",
        "oracle_success_rate",
        "mean_params_ground",
        "mean_params_mud",
    ):
        assert k in ev
    assert len(ev["mean_params_ground"]) == 26
    assert set(ev["policies"]) == {"policy", "paper_ground", "oracle", "pretrained"}
    assert 0.0 <= ev["pretrained_success_rate"] <= 1.0
    for entry in ev["policies"].values():  # every outcome, the s.e., time to target, params per terrain
        assert set(entry["outcome"]) == {"reached", "left_side", "behind", "bad_state", "time_limit"}
        assert abs(sum(entry["outcome"].values()) - 1.0) < 1e-6
        for k in ("success_se", "flipped_rate", "mean_time_to_target_s", "mean_params_mud"):
            assert k in entry
    rows = [json.loads(x) for x in (golden / "metrics.jsonl").read_text().splitlines()]
    assert [r["chunk"] for r in rows] == list(range(1, 7))
    # learning-curve evaluations after chunks 3 and 6 (smoke: curve_every 3), NaN in between
    curve = [r["curve_success_rate"] for r in rows]
    assert [c == c for c in curve] == [False, False, True, False, False, True]
    assert all(rows[i]["elapsed_s"] < rows[i + 1]["elapsed_s"] for i in range(5))
    assert rows[-1]["updates"] > 0 and sum(r["episodes"] for r in rows) > 0
    losses = json.loads((golden / "pretrain_loss.json").read_text())
    assert losses[-1] < losses[0]
    for r in rows:  # the critic's health beside every row, and in eval.json
        assert isinstance(r["critic_diverging"], bool) and r["reward_min"] <= r["reward_max"]
        probed = r["critic_probes"] > 0
        assert probed == np.isfinite(r["probe_q_mean"]) == np.isfinite(r["probe_error_sq_mean"])
    assert "critic_diverging_chunks" in ev


def test_sigkill_then_resume_is_bitwise_identical(golden, tmp_path):
    run = tmp_path / "run"
    p = _train("--config", "smoke", "--out", str(run), env={"SALAMANDER_FAULT_AFTER_CHUNK": "3"})
    assert p.returncode != 0  # killed by SIGKILL after chunk 3 (last checkpoint: chunk 2)
    assert (run / "checkpoints" / "LATEST").read_text().strip() == "ckpt_00000002"
    p = _train("--resume", str(run))
    assert p.returncode == 0, p.stderr[-3000:]
    assert "resumed" in p.stdout
    a = _arrays(golden / "checkpoints" / "ckpt_00000006.npz")
    b = _arrays(run / "checkpoints" / "ckpt_00000006.npz")
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    rows = [json.loads(x)["chunk"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert rows == list(range(1, 7))  # no duplicated or missing log rows


@pytest.mark.slow  # 3 two-device runs; default run: 1-device resume, test_sharding
def test_two_devices_sigkill_then_resume_is_bitwise_identical(tmp_path):
    """The same on 2 CPU devices: env batch sharded, minibatch split over the devices (data-parallel
    updates), so training is deterministic and resumable in its normal multi-device setting; the
    same checkpoint also resumes on 1 device."""
    two = {"SALAMANDER_CPU_DEVICES": "2"}
    ref, run = tmp_path / "ref", tmp_path / "run"
    p = _train("--config", "smoke", "--out", str(ref), env=two)
    assert p.returncode == 0, p.stderr[-3000:]
    p = _train("--config", "smoke", "--out", str(run), env={**two, "SALAMANDER_FAULT_AFTER_CHUNK": "3"})
    assert p.returncode != 0
    import shutil

    one = tmp_path / "one"
    shutil.copytree(run, one)
    p = _train("--resume", str(run), env=two)
    assert p.returncode == 0, p.stderr[-3000:]
    a = _arrays(ref / "checkpoints" / "ckpt_00000006.npz")
    b = _arrays(run / "checkpoints" / "ckpt_00000006.npz")
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # The same checkpoint resumed on 1 device: the state is host arrays of the global state, placed
    # on whatever devices the new launch has. It continues with that count's rounding (a
    # data-parallel gradient sums in another order), so it is checked for completeness, not bits.
    p = _train("--resume", str(one), env={"SALAMANDER_CPU_DEVICES": "1"})
    assert p.returncode == 0, p.stderr[-3000:]
    c = _arrays(one / "checkpoints" / "ckpt_00000006.npz")
    assert c.keys() == a.keys()
    for k in a:
        assert c[k].shape == a[k].shape and c[k].dtype == a[k].dtype, k
        if np.issubdtype(c[k].dtype, np.floating):
            assert np.isfinite(c[k]).all(), k
    rows = [json.loads(x) for x in (one / "metrics.jsonl").read_text().splitlines()]
    ref_rows = [json.loads(x) for x in (ref / "metrics.jsonl").read_text().splitlines()]
    assert [r["chunk"] for r in rows] == list(range(1, 7))
    assert [r["env_steps"] for r in rows] == [r["env_steps"] for r in ref_rows]
    assert all(r["updates"] == q["updates"] for r, q in zip(rows, ref_rows))


def test_corrupt_checkpoint_is_refused(golden, tmp_path, cli):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(golden, run)
    npz = run / "checkpoints" / "ckpt_00000006.npz"
    npz.write_bytes(npz.read_bytes()[:-100])
    p = cli("experiments.train", "--resume", run)  # refused before the chunk is traced
    assert p.returncode == 2
    assert "corrupt" in p.stderr and "ckpt_00000006" in p.stderr


def test_checkpoint_of_another_config_is_refused_naming_the_field(golden, tmp_path, cli):
    """A run whose config.yaml was edited after its checkpoints: --resume refuses, naming the field
    and both values; fields the checkpoint predates (absent from its config) take their defaults."""
    import shutil

    import yaml

    run = tmp_path / "run"
    shutil.copytree(golden, run)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    tau = cfg["ddpg"]["tau"]
    cfg["ddpg"]["tau"] = 0.25
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    p = cli("experiments.train", "--resume", run)
    assert p.returncode == 2
    assert f"ddpg.tau: {tau!r} in the checkpoint, 0.25 in config.yaml" in p.stderr, p.stderr[-500:]


@pytest.mark.parametrize("override, expect", [("ddpg.tau=-1", "ddpg.tau=-1.0"), ("ddpg.tua=0.1", "ddpg.tua")])
def test_bad_override_exits_with_one_line(override, expect, tmp_path, cli):
    p = cli("experiments.train", "--config", "smoke", "--out", tmp_path / "r", override)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and expect in lines[0], p.stderr
    assert not (tmp_path / "r").exists()


def test_sigterm_saves_and_exits_cleanly(tmp_path):
    import signal
    import time

    run = tmp_path / "run"
    e = dict(os.environ, SALAMANDER_CPU_DEVICES="1")
    # Files, not pipes: XLA logs hundreds of kB to stderr when it loads cached executables, and a
    # pipe nobody reads fills at 64 kB and blocks the child before its first chunk.
    out_f, err_f = open(tmp_path / "stdout.txt", "w"), open(tmp_path / "stderr.txt", "w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "experiments.train",
            "--config",
            "smoke",
            "--out",
            str(run),
            "train.total_env_steps=100000",
        ],
        cwd=ROOT,
        env=e,
        stdout=out_f,
        stderr=err_f,
    )
    try:
        deadline = time.time() + 300
        while time.time() < deadline:  # wait for the first finished chunk
            m = run / "metrics.jsonl"
            if m.is_file() and m.read_text().strip():
                break
            time.sleep(0.5)
        else:
            pytest.fail("no chunk finished within 300 s")
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        out_f.close()
        err_f.close()
    out = (tmp_path / "stdout.txt").read_text()
    err = (tmp_path / "stderr.txt").read_text()
    assert proc.returncode == 0, err[-2000:]
    assert "stop requested" in out
    assert (run / "checkpoints" / "LATEST").is_file()


def test_chunk_compiles_once_across_calls():
    import jax

    import salamander_mjx as sm
    from salamander_mjx.learners.ddpg import train as T

    cfg = sm.load_config("smoke")
    fns = T.make_train(cfg, sm.make_env(cfg))
    ts = jax.jit(fns.init)(jax.random.PRNGKey(0), None)
    f = jax.jit(fns.chunk, donate_argnums=0)
    for _ in range(3):
        ts, _ = f(T.place(ts))
    assert f._cache_size() == 1


def test_run_directory_is_a_sweep_controller(golden, small_cfg):
    """The trained actor loads from a run directory (sha256 checked) and drives a sweep (test_sweep's
    grid and small physics: the program its actor sweep compiles)."""
    import salamander_mjx as sm
    from tests.test_sweep import DUR

    ctrl = sm.policy.load(golden)
    assert ctrl.kind == "actor" and len(ctrl.params) == 3
    assert ctrl.params[0]["w"].shape == (7, 500) and ctrl.params[-1]["w"].shape == (300, 26)
    df = sm.sweep(small_cfg, golden, DUR, mud_friction=[0.2, 0.9], mud_start=[-1.0, 5.0])
    assert np.isfinite(df["progress"]).all() and np.isfinite(df.loc[df["mud_start"] < 0, "mud_drive"]).all()


def test_library_modules_do_not_shell_out_or_import_the_commands():
    """The package is a library: no subprocess, no import of experiments/ (the commands call it)."""
    pkg = ROOT / "salamander_mjx"
    for f in pkg.rglob("*.py"):
        text = f.read_text()
        assert "subprocess" not in text, f
        assert "import experiments" not in text and "from experiments" not in text, f


def test_train_command_is_argument_parsing_plus_the_library_call():
    lines = (ROOT / "experiments" / "train.py").read_text().splitlines()
    assert len(lines) < 80


def test_progress_bar_clock_redraws_while_a_chunk_runs():
    """The bar's clock is redrawn by its thread every tick while the main thread waits."""
    import io
    import time

    from salamander_mjx import training

    buf = io.StringIO()
    bar = training._Bar(100, 0, tick_s=0.05, file=buf)
    time.sleep(0.5)
    bar.update(10, "reward +0.100")
    bar.close()
    out = buf.getvalue()
    assert out.count("\r") >= 4 and "reward +0.100" in out


def test_seeds_reuses_finished_runs_and_writes_a_summary(golden, tmp_path, cli):
    """--seeds: a finished seed's run is reused (not retrained), summary.json holds the mean and
    spread over seeds and each seed's eval; bad seed lists get one line naming the flag."""
    import shutil

    shutil.copytree(golden, tmp_path / "seed-0")
    before = (tmp_path / "seed-0" / "eval.json").read_text()
    p = cli("experiments.train", "--config", "smoke", "--seeds", "0", "--out", tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "reused" in p.stdout
    assert (tmp_path / "seed-0" / "eval.json").read_text() == before
    summary = json.loads((tmp_path / "summary.json").read_text())
    ev = json.loads(before)
    assert summary["seeds"] == [0]
    assert summary["success_rate"]["mean"] == ev["success_rate"]
    assert summary["per_seed"]["0"]["oracle_success_rate"] == ev["oracle_success_rate"]
    assert (tmp_path / "summary.png").stat().st_size > 1000
    for bad in ("0,x", "1,1"):
        p = cli("experiments.train", "--config", "smoke", "--seeds", bad, "--out", tmp_path / "bad")
        assert p.returncode == 2 and "seeds" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_seeds_summary_statistics():
    from salamander_mjx import training

    evals = {
        s: {
            "success_rate": r,
            "baseline_success_rate": 0.1,
            "oracle_success_rate": 0.9,
            "param_names": ["d"],
            "mean_params_mud": [2.0 + s],
            "eval_episodes": 128,
        }
        for s, r in ((0, 0.8), (1, 0.9), (2, 0.7))
    }
    out = training.seeds_summary(evals)
    assert out["seeds"] == [0, 1, 2]
    np.testing.assert_allclose(
        [out["success_rate"][k] for k in ("mean", "min", "max", "std")],
        [0.8, 0.7, 0.9, np.std([0.8, 0.9, 0.7])],
    )
    assert out["mean_params_mud"] == [3.0]
    evals[0]["mean_params_mud"] = [None]  # a run that never reached the mud
    evals[1]["mean_params_mud"] = [None]
    evals[2]["mean_params_mud"] = [None]
    assert np.isnan(training.seeds_summary(evals)["mean_params_mud"][0])


def test_critic_health_flags_a_mean_q_no_return_of_the_rewards_allows():
    """With rewards in [-0.1, 0.3] m/s so far and gamma 0.9, a discounted return lies in [-1, 3]:
    mean Q 2.5 is healthy, 8.5 (issue 31's collapse) and -1.5 are diverging; the bound covers every
    row so far, not only the current chunk; before any update (NaN Q) nothing is flagged."""
    from salamander_mjx.learners.ddpg import trainer

    rows = [{"reward_max": 0.3, "reward_min": -0.1, "q_mean": float("nan")}]
    assert trainer.critic_health(rows, 0.9)["critic_diverging"] is False
    rows.append({"reward_max": 0.2, "reward_min": 0.0, "q_mean": 2.5})
    h = trainer.critic_health(rows, 0.9)
    assert h["q_high"] == pytest.approx(3.0) and h["q_low"] == pytest.approx(-1.0)
    assert h["critic_diverging"] is False
    for q in (8.5, -1.5):
        rows[-1]["q_mean"] = q
        assert trainer.critic_health(rows, 0.9)["critic_diverging"] is True
    rows[-1]["q_mean"] = 2.9
    assert trainer.critic_health(rows[1:], 0.9)["critic_diverging"] is True  # bound 2.0 without row 0


def test_critic_health_flags_a_critic_its_probes_find_over_estimating():
    """The paper's settings on v3 inflated Q to 16 at gamma 0.99 with rewards ~0: inside the reward
    bound (100 x the largest reward). The probe check compares the critic's Q where its probes
    started with the discounted returns the envs then collected, pooled over the latest rows until
    16 probes: over by 0.4 at Q 1.5 is healthy (tolerance: the rewards' spread 2.57 > half of 1.5),
    over by 2.5 at Q 5 too, over by 16 at Q 16 is diverging (tolerance 8); an under-estimate of any
    size is left to the bound; fewer than 16 probes in the whole run, or a pooled error within 3
    standard errors of 0, flag nothing."""
    from salamander_mjx.learners.ddpg import trainer

    def row(probe_q, probe_return, n=16, sq=None, q_mean=1.0):
        err = probe_q - probe_return
        return {"reward_max": 2.07, "reward_min": -0.5, "q_mean": q_mean, "critic_probes": n,
                "probe_q_mean": probe_q, "probe_return_mean": probe_return,
                "probe_error_sq_mean": err**2 if sq is None else sq}

    h = trainer.critic_health([row(1.5, 1.1)], 0.99)
    assert h["critic_error"] == pytest.approx(0.4) and h["critic_tolerance"] == pytest.approx(2.57)
    assert h["critic_diverging"] is False and h["q_high"] == pytest.approx(207.0)
    assert trainer.critic_health([row(5.0, 2.5)], 0.99)["critic_diverging"] is False  # 2.5 < 2.57
    h = trainer.critic_health([row(1.5, 1.1), row(16.0, -0.14, q_mean=16.0)], 0.99)  # the collapse
    assert h["critic_tolerance"] == pytest.approx(8.0) and h["critic_diverging"] is True
    assert trainer.critic_health([row(6.0, 2.8)], 0.99)["critic_diverging"] is True  # 3.2 > 3.0
    assert trainer.critic_health([row(0.0, 5.0)], 0.99)["critic_diverging"] is False  # under-estimates
    assert trainer.critic_health([row(6.0, 2.8, n=15)], 0.99)["critic_diverging"] is False  # too few
    # pooled: 8 probes over by 10 and 8 over by 0 -> over by 5 at Q (8 + 1) / 2
    pooled = trainer.critic_health([row(1.0, 1.0, n=8), row(14.0, 4.0, n=8), row(5.0, 5.0, n=0)], 0.99)
    assert pooled["critic_error"] == pytest.approx(5.0) and pooled["critic_diverging"] is True
    # the same mean error, but the probes' errors spread by +-40: 3 s.e. = 3 x 40 / 4 = 30 > 5
    noisy = [row(1.0, 1.0, n=8, sq=40.0**2), row(14.0, 4.0, n=8, sq=10.0**2 + 40.0**2)]
    assert trainer.critic_health(noisy, 0.99)["critic_diverging"] is False
    assert trainer.critic_health([row(float("nan"), float("nan"), n=0)], 0.99)["critic_diverging"] is False


def test_reevaluating_a_run_gives_its_eval_figures(golden, tmp_path, cli):
    """experiments.evaluate on a finished run: the same figures as the run's eval.json (in this
    process: the final evaluation's program, as test_evaluate's together-equals-alone test)."""
    out = tmp_path / "reeval.json"
    p = cli("experiments.evaluate", golden, "--out", out)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "eval.json: identical figures" in p.stdout, p.stdout
    fresh, saved = json.loads(out.read_text()), json.loads((golden / "eval.json").read_text())
    assert fresh["policies"] == saved["policies"]
    p = cli("experiments.evaluate", tmp_path / "nope")
    assert p.returncode == 2 and "not a run directory" in p.stderr, p.stderr
