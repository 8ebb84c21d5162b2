"""Throughput benchmark: MJX physics against C MuJoCo on the env's own model, measured side by side.

    python -m experiments.benchmark [--quick] [--json FILE] [--cpu-devices N] [--config NAME]
        [--compare-config NAME] [key=value ...]

Prints a table and writes JSON (default results/benchmark.json). Everything is measured in this
run on this machine: batched MJX `step` (jit(scan(vmap))) at several batch sizes against
`mujoco.rollout` with one and two threads on the same MjModel and the same open-loop controls; the
full env step against bare physics with the same substeps; solver levers; CPU-device sharding;
tracing times (the first and a later function stepping one env); compile times (cold and with the
persistent cache warm, in fresh processes); peak memory at 4096 envs; the env step of a second
config (--compare-config, default mud_v2) beside the first. `--quick` runs small sizes
only (a few minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import textwrap
import time

REPEATS = 3


def _sizes(text: str) -> list:
    """--env-sizes: comma-separated batch sizes >= 1."""
    try:
        sizes = [int(x) for x in text.split(",")]
    except ValueError:
        sizes = []
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated integers >= 1, e.g. 64,1024")
    return sizes


def _parse(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes, a few minutes")
    ap.add_argument("--json", default="results/benchmark.json", help="where to write the figures")
    ap.add_argument(
        "--cpu-devices",
        type=int,
        default=os.cpu_count() or 1,
        help="split the CPU into N XLA devices (default: one per core) and measure the batch "
        "sharded over them beside the single-device figure",
    )
    ap.add_argument(
        "--env-sizes",
        type=_sizes,
        default=None,
        help="comma-separated batch sizes of the backend table (default: 64,256 with --quick, else "
        "64,256,1024,4096)",
    )
    ap.add_argument("--config", default="default")
    ap.add_argument(
        "--compare-config",
        default="mud_v2",
        help="a second config whose env step is timed beside the first at 256 envs with each backend "
        "(default: mud_v2, the unyielding course before v3; '' to skip)",
    )
    ap.add_argument(
        "--training-ratio",
        type=int,
        default=None,
        metavar="ENVS",
        help="only the issue-34 figures at ENVS envs: bare C MuJoCo (2 threads), the env step with "
        "sim.backend=c and the training loop while learning (experiments.train with sim.backend=c), "
        "in env steps/s side by side, bare C measured before and after (~10 min at 1024)",
    )
    ap.add_argument("overrides", nargs="*", help="config overrides for the baseline model")
    return ap.parse_args(argv)


def _median_time(fn, repeats=REPEATS):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return sorted(ts)[len(ts) // 2]


class Workload:
    """The env's model at rest pose, with the open-loop Table 1 gait as controls [n_steps, nu]."""

    def __init__(self, cfg, n_steps):
        import numpy as np

        import salamander_mjx as sm

        self.cfg, self.n_steps = cfg, n_steps
        self._envs = {}
        self.env = sm.make_env(cfg)
        _, sp = sm.cpg.simulate(sm.cpg.PAPER_GROUND, n_steps * cfg.sim.sim_dt, cfg.sim.sim_dt, cfg.cpg)
        self.ctrl = np.asarray(sp[1:], np.float64)  # [n_steps, 10]; cumulative limb targets

    def mjx_sps(self, n_envs, sharding=None):
        """MJX physics steps/s (env-steps x substeps) for n_envs; returns (sps, compile_s)."""
        import jax
        import jax.numpy as jnp
        from mujoco import mjx

        m = self.env.mjx_model
        d0 = jax.tree.map(lambda x: jnp.broadcast_to(x, (n_envs,) + x.shape), self.env._init_data)
        ctrl = jnp.asarray(self.ctrl, jnp.float32)
        if sharding is not None:
            d0 = jax.device_put(d0, sharding)

        def run(d):
            def body(d, c):
                d = d.replace(ctrl=jnp.broadcast_to(c, d.ctrl.shape))
                return jax.vmap(mjx.step, in_axes=(None, 0))(m, d), None

            return jax.lax.scan(body, d, ctrl)[0]

        f = jax.jit(run)
        t0 = time.perf_counter()
        jax.block_until_ready(f(d0))
        compile_s = time.perf_counter() - t0
        dt = _median_time(lambda: jax.block_until_ready(f(d0)))
        return n_envs * self.n_steps / dt, compile_s

    def c_sps(self, n_envs, nthread, start=None):
        """Bare C MuJoCo (`mujoco.rollout`, nthread threads) with the open-loop gait's controls:
        physics substeps/s, from the model's rest pose or, with `start`, from each env's state in
        an env batch state (`step_batch`'s; n_envs of them)."""
        import mujoco
        import numpy as np
        from mujoco import rollout

        m = self.env.mj_model
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state = np.zeros(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state, spec)
        x0 = np.tile(state, (n_envs, 1))
        if start is not None:
            p = start.pipeline_state
            fields = {f: np.asarray(getattr(p, f), np.float64) for f in ("qpos", "qvel", "qacc_warmstart")}
            times = np.asarray(p.time, np.float64)
            for e in range(n_envs):
                d.time = times[e]
                for f, x in fields.items():
                    getattr(d, f)[:] = x[e]
                mujoco.mj_getState(m, d, x0[e], spec)
            # each env's limbs driven on from where they are (the gait's targets are cumulative)
            limb_q = fields["qpos"][:, np.asarray(self.env.idx.limb_qpos)]
            ctrl = np.broadcast_to(self.ctrl, (n_envs,) + self.ctrl.shape).copy()
            ctrl[:, :, 6:] += (limb_q - self.ctrl[0, 6:])[:, None, :]
        else:
            ctrl = np.broadcast_to(self.ctrl, (n_envs,) + self.ctrl.shape).copy()
        datas = [mujoco.MjData(m) for _ in range(nthread)]
        rollout.rollout(m, datas, x0, ctrl[:, :2])  # warm the pool
        dt = _median_time(lambda: rollout.rollout(m, datas, x0, ctrl))
        return n_envs * self.n_steps / dt

    def env_sps(self, n_envs, backend, sharding=None, repeats=2, walked=0):
        """The full env step (`step_batch`: CPG, servo law, terrain, mud, physics, reward, guards)
        with physics backend `backend` ("mjx" or "c"), from the start line with the Table 1 gait
        (or from where `walked` control steps of it led): physics substeps/s (n_envs x n_substeps
        per env step); returns (sps, compile_s, the state timed from)."""
        import jax
        import jax.numpy as jnp

        import salamander_mjx as sm
        from salamander_mjx import config as C

        if backend not in self._envs:  # validated like a command-line override
            cfg = C.from_dict(C.apply_overrides(C.to_dict(self.cfg), [f"sim.backend={backend}"]))
            self._envs[backend] = sm.make_env(cfg)
        env = self._envs[backend]
        keys = jax.random.split(jax.random.PRNGKey(0), n_envs)
        s0 = jax.jit(jax.vmap(env.reset))(keys)
        if sharding is not None:
            s0 = jax.device_put(s0, sharding)
        a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (n_envs, 26))
        f = jax.jit(env.step_batch)
        t0 = time.perf_counter()
        jax.block_until_ready(f(s0, a))
        compile_s = time.perf_counter() - t0
        for _ in range(walked):
            s0 = f(s0, a)
        dt = _median_time(lambda: jax.block_until_ready(f(s0, a)), repeats)
        return n_envs * env.n_substeps / dt, compile_s, s0

    def env_vs_bare(self, n_envs, n_env_steps):
        """Full env step (CPG, terrain, mud, reward, obs) vs bare mjx.step with the same substeps."""
        import jax
        import jax.numpy as jnp
        from mujoco import mjx

        import salamander_mjx as sm

        env = self.env
        keys = jax.random.split(jax.random.PRNGKey(0), n_envs)
        s0 = jax.vmap(env.reset)(keys)
        a = jnp.broadcast_to(sm.cpg.to_action(sm.cpg.PAPER_GROUND), (n_envs, 26))
        f_env = jax.jit(
            lambda s: jax.lax.scan(
                lambda s, _: (jax.vmap(env.step)(s, a), None), s, None, length=n_env_steps
            )[0]
        )
        m = env.mjx_model
        n_phys = n_env_steps * env.n_substeps

        def bare(d):
            def body(d, _):
                return jax.vmap(mjx.step, in_axes=(None, 0))(m, d), None

            return jax.lax.scan(body, d, None, length=n_phys)[0]

        f_bare = jax.jit(bare)
        d0 = s0.pipeline_state.replace(ctrl=jnp.zeros_like(s0.pipeline_state.ctrl))
        jax.block_until_ready(f_env(s0))
        jax.block_until_ready(f_bare(d0))
        t_env = _median_time(lambda: jax.block_until_ready(f_env(s0)))
        t_bare = _median_time(lambda: jax.block_until_ready(f_bare(d0)))
        return t_env, t_bare


_COMPILE_SCRIPT = textwrap.dedent("""
    import json, sys, time
    t_start = time.perf_counter()
    from experiments._setup import setup_jax
    setup_jax(sys.argv[1])
    import jax, jax.numpy as jnp
    import salamander_mjx as sm
    cfg = sm.load_config(sys.argv[2], json.loads(sys.argv[3]))
    env = sm.make_env(cfg)
    n = 64
    s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n))
    a = jnp.zeros((n, 26))
    t0 = time.perf_counter()
    step = jax.jit(jax.vmap(env.step)).lower(s, a).compile()
    t_compile = time.perf_counter() - t0
    jax.block_until_ready(step(s, a))
    first = time.perf_counter() - t_start
    print(json.dumps({"env_step_compile_s": t_compile, "start_to_first_step_s": first}))
""")

_MEMORY_SCRIPT = textwrap.dedent("""
    import json, resource, sys
    from experiments._setup import setup_jax
    setup_jax(sys.argv[1])
    from experiments.benchmark import Workload
    import salamander_mjx as sm
    w = Workload(sm.load_config(sys.argv[2], json.loads(sys.argv[3])), 20)
    sps, _ = w.mjx_sps(4096)
    print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "sps": sps}))
""")


def trace_times(cfg, n_envs: int) -> dict:
    """Seconds to trace (not compile) three functions of one new env, in this order: jit(step_batch),
    a 3-step rollout scan of step_batch, jit(vmap(step)). The env jits its start state and physics
    substep, so only the first traces MJX (`SalamanderEnv.__init__`)."""
    import jax
    import jax.numpy as jnp

    import salamander_mjx as sm

    env = sm.make_env(cfg)
    s = jax.eval_shape(jax.vmap(env.reset), jax.random.split(jax.random.PRNGKey(0), n_envs))
    a = jax.ShapeDtypeStruct((n_envs, sm.cpg.N_PARAMS), jnp.float32)

    def rollout(s, a):
        return jax.lax.scan(lambda c, _: (env.step_batch(c, a), c.reward), s, None, length=3)

    out = {}
    for name, fn in (("first_s", env.step_batch), ("second_s", rollout), ("vmap_s", jax.vmap(env.step))):
        t0 = time.perf_counter()
        jax.jit(fn).trace(s, a)
        out[name] = time.perf_counter() - t0
    return out


def _subprocess_json(script, *args, timeout=900):
    root = pathlib.Path(__file__).resolve().parent.parent
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run(
        [sys.executable, "-c", script, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=root,
    )
    if p.returncode != 0:
        return {"error": p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit {p.returncode}"}
    return json.loads(p.stdout.strip().splitlines()[-1])


def _train_startup(cache_dir: str, config: str, overrides, n_chunks: int = 2, timeout: float = 900):
    """Launch `python -m experiments.train` in a fresh process with cache `cache_dir`; read its run
    directory (startup.json, the first metrics.jsonl rows), then stop it. Returns figures or
    {'error': ...}."""
    import shutil

    from salamander_mjx.rundir import RunDir

    root = pathlib.Path(__file__).resolve().parent.parent
    out = pathlib.Path(tempfile.mkdtemp(prefix="bench_train_"))
    run = RunDir(out / "run")
    env = dict(os.environ, SALAMANDER_JAX_CACHE=cache_dir)
    t0 = time.time()
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "experiments.train",
            "--config",
            config,
            "--out",
            str(run.path),
            "--no-progress",
            *overrides,
        ],
        cwd=root,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    res, rows = {}, []
    try:
        while time.time() - t0 < timeout and p.poll() is None:
            time.sleep(0.5)
            rows = run.metrics()
            if len(rows) >= n_chunks:
                break
        res.update(run.startup() or {})
    finally:
        p.kill()
        p.wait()
        shutil.rmtree(out, ignore_errors=True)
    if "ready_s" not in res or not rows:
        return {"error": "experiments.train wrote no startup.json and metrics row in time"}
    res["chunks"] = [(r["env_steps"], r["updates"], r["env_steps_per_s"]) for r in rows]
    return res


def _train_figures(overrides, config, backend_rows) -> dict:
    """`experiments.train` in fresh processes (cold cache, then warm): start-up, steady env steps/s,
    updates/s and the physics share (the env step's own time at this batch size, from the backend
    rows, over the loop's time per step)."""
    import salamander_mjx as sm

    tc = sm.load_config(config, overrides)
    backend = tc.sim.backend
    # Read chunks until two have learned (the first ddpg.warmup_steps batched steps only collect).
    learning = -(-tc.ddpg.warmup_steps // tc.train.steps_per_chunk) + 2
    with tempfile.TemporaryDirectory() as cache:
        t_cold = _train_startup(cache, config, overrides, n_chunks=1)
        t_warm = _train_startup(cache, config, overrides, n_chunks=learning, timeout=1800)
    train = {"cold": t_cold, "warm": t_warm}
    learned = [c for c in t_warm.get("chunks", []) if c[1] > 0]
    if not learned:
        print(f"\ntraining loop ({backend}): not measured ({t_cold}, {t_warm})")
        return train
    sps = learned[-1][2]  # steady state: the last learning chunk read
    train["collect_env_steps_per_s"] = t_warm["chunks"][0][2]
    batched_per_s = sps / tc.train.num_envs
    below = [r for r in backend_rows if r["envs"] <= tc.train.num_envs]
    near = max(below, key=lambda r: r["envs"]) if below else None
    phys = None
    if near is not None and backend == "c":
        phys = near["env_c_sps"]
    elif near is not None:
        sharded = near["env_mjx_sps_sharded"]
        phys = max(near["env_mjx_sps_1dev"], sharded if sharded == sharded else 0.0)
    train.update(
        env_steps_per_s=sps,
        updates_per_s=batched_per_s * tc.ddpg.updates_per_step,
        physics_share=(sps * tc.n_substeps / phys) if phys else None,
        first_step_s=t_warm["ready_s"] + 1.0 / batched_per_s,
    )
    share = f"{100 * train['physics_share']:.0f} %" if phys else "n/a"
    print(
        f"\ntraining loop, sim.backend={backend} ({tc.train.num_envs} envs, "
        f"{tc.ddpg.updates_per_step} updates of batch {tc.ddpg.batch_size} per step): {sps:.0f} env steps/s, "
        f"{train['updates_per_s']:.1f} updates/s; env-step share {share} (env step alone at "
        f"{near['envs'] if near else '-'} envs: {phys or float('nan'):.0f} substeps/s)"
    )
    print(
        f"train start-up ({backend}): cold {t_cold.get('ready_s')} s to a compiled chunk; warm cache "
        f"{t_warm['ready_s']:.1f} s (compile {t_warm['train_chunk_compile_s']:.1f} s); first training step "
        f"~{train['first_step_s']:.1f} s",
        flush=True,
    )
    return train


def training_ratio(cfg, config: str, overrides, n_envs: int, learning_chunks: int = 4) -> dict:
    """Bare C MuJoCo, the C-backed env step and the training loop with sim.backend=c at `n_envs`,
    in env steps/s (one env step = cfg.n_substeps physics substeps), side by side: bare C before
    and after the other two, the training loop in a fresh `experiments.train` process (its chunks
    after the first; "learning" = those with updates)."""
    import numpy as np

    n_sub = cfg.n_substeps
    w = Workload(cfg, n_sub)
    bare = [w.c_sps(n_envs, 2) / n_sub]
    env_c = w.env_sps(n_envs, "c", repeats=3)[0] / n_sub
    # The same two from walking states (after `walked` control steps of the gait: most of training's
    # steps), the bare C rollout starting from the env's own states.
    walked = 3
    env_walk, _, s_walk = w.env_sps(n_envs, "c", repeats=3, walked=walked)
    bare_walk = w.c_sps(n_envs, 2, start=s_walk) / n_sub
    env_walk /= n_sub
    warm = cfg.ddpg.warmup_steps
    ov = list(overrides) + [
        "sim.backend=c", f"train.num_envs={n_envs}",
        f"train.total_env_steps={n_envs * (warm + learning_chunks + 1)}", "train.steps_per_chunk=1",
        "train.eval_episodes=2", "train.curve_every=1000000", "train.checkpoint_every=1000000",
    ]
    with tempfile.TemporaryDirectory() as cache:
        t = _train_startup(cache, config, ov, n_chunks=warm + learning_chunks, timeout=1800)
    bare.append(w.c_sps(n_envs, 2) / n_sub)
    chunks = t.get("chunks", [])[1:]  # the first chunk's figure carries the first call's overheads
    collect = [c[2] for c in chunks if c[1] == 0]
    learn = [c[2] for c in chunks if c[1] > 0]
    med = lambda x: float(np.median(x)) if x else float("nan")  # noqa: E731
    b = med(bare)
    out = dict(envs=n_envs, substeps_per_env_step=n_sub, bare_c2_env_steps_per_s=bare,
               env_c_env_steps_per_s=env_c, train_collect_env_steps_per_s=collect,
               train_learn_env_steps_per_s=learn,
               env_c_over_bare=env_c / b, train_learn_over_bare=med(learn) / b, train_error=t.get("error"),
               walked_control_steps=walked, bare_c2_walking_env_steps_per_s=bare_walk,
               env_c_walking_env_steps_per_s=env_walk, env_c_walking_over_bare_walking=env_walk / bare_walk)
    print(f"\n{n_envs} envs, env steps/s ({n_sub} substeps each; sim.backend=c; bare C = mujoco.rollout, "
          "2 threads)")
    print(f"  bare C MuJoCo              {' / '.join(f'{x:.0f}' for x in bare)}  (before / after)")
    print(f"  env step, C backend        {env_c:.0f}  -> {env_c / b:.2f} of bare C")
    print(f"  from walking states (after {walked} control steps of the Table 1 gait):")
    print(f"    bare C MuJoCo            {bare_walk:.0f}")
    print(f"    env step, C backend      {env_walk:.0f}  -> {env_walk / bare_walk:.2f} of bare C "
          "from the same states")
    print(f"  training loop, collecting  {' / '.join(f'{x:.0f}' for x in collect)}")
    print(f"  training loop, learning    {' / '.join(f'{x:.0f}' for x in learn)}  -> median "
          f"{med(learn) / b:.2f} of bare C ({cfg.ddpg.updates_per_step} updates of batch "
          f"{cfg.ddpg.batch_size} per batched step)")
    return out


def main(argv=None) -> int:
    args = _parse(argv)
    if args.cpu_devices < 1:
        print(f"error: --cpu-devices={args.cpu_devices}: must be >= 1", file=sys.stderr)
        return 2
    from experiments._setup import cli_config, set_cpu_devices, setup_jax

    set_cpu_devices(args.cpu_devices)  # must happen before JAX initialises
    setup_jax()
    import jax
    import mujoco

    import salamander_mjx as sm

    cfg = cli_config(args.config, args.overrides)
    if cfg is None:
        return 2
    if args.training_ratio is not None:
        if args.training_ratio < 1:
            print(f"error: --training-ratio={args.training_ratio}: must be >= 1 envs", file=sys.stderr)
            return 2
        out = {"training_ratio": training_ratio(cfg, args.config, args.overrides, args.training_ratio)}
        path = pathlib.Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=2))
        print(f"\nwrote {path}")
        return 0
    quick = args.quick
    n_steps = 50 if quick else 100
    sizes = [1, 64, 256] if quick else [1, 64, 256, 1024, 4096]
    lever_envs = 256 if quick else 1024
    out = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "jax": jax.__version__,
            "mujoco": mujoco.__version__,
            "devices": jax.device_count(),
            "device": f"{jax.default_backend()}: {jax.devices()[0].device_kind}",
        },
        "config": args.config,
        "overrides": args.overrides,
        "quick": quick,
    }
    w = Workload(cfg, n_steps)
    print(f"machine: {out['machine']}")

    # 1. Physics throughput, MJX vs C, same model and controls.
    from salamander_mjx import parallel

    n_dev = jax.device_count()
    sh = parallel.env_sharding() if n_dev > 1 else None
    rows = []
    print(
        f"\nphysics steps/s ({n_steps}-step rollouts of the Table 1 gait; solver {cfg.sim.solver}, "
        f"{cfg.sim.iterations} it, {cfg.sim.ls_iterations} ls, {cfg.sim.cone} cone; dt {cfg.sim.sim_dt} s)"
    )
    print(
        f"{'envs':>6}{'MJX 1 dev':>11}{f'MJX {n_dev} dev':>11}{'C 1 thr':>10}{'C 2 thr':>10}"
        f"{'MJX/C2':>8}{'compile s':>10}"
    )
    for n in sizes:
        one, comp = w.mjx_sps(n)
        many = w.mjx_sps(n, sharding=sh)[0] if sh is not None and n % n_dev == 0 else float("nan")
        best = max(one, many) if many == many else one
        c1, c2 = w.c_sps(n, 1), w.c_sps(n, 2)
        rows.append(
            dict(
                envs=n,
                mjx_sps_1dev=one,
                mjx_sps_sharded=many,
                devices=n_dev,
                c1_sps=c1,
                c2_sps=c2,
                ratio=best / c2,
                compile_s=comp,
            )
        )
        print(
            f"{n:>6}{one:>11.0f}{many:>11.0f}{c1:>10.0f}{c2:>10.0f}{best / c2:>8.3f}{comp:>10.1f}", flush=True
        )
    out["physics"] = rows

    # 1b. The env step with each physics backend, against bare C MuJoCo on the same model.
    env_sizes = [64, 256] if quick else [64, 256, 1024, 4096]
    if args.env_sizes:
        env_sizes = args.env_sizes
    print(
        "\nenv step (CPG, servo law, terrain, mud, physics, reward, guards) with each backend, physics "
        f"substeps/s; bare C = mujoco.rollout of the model ({n_steps} steps, open-loop controls)"
    )
    print(
        f"{'envs':>6}{'env C':>10}{'env MJX 1':>11}{f'env MJX {n_dev}':>11}{'bare C 1':>10}{'bare C 2':>10}"
        f"{'C/bareC2':>10}{'C/MJX':>8}"
    )
    backend_rows = []
    for n in env_sizes:
        c_env, c_comp, _ = w.env_sps(n, "c")
        mjx_one, mjx_comp, _ = w.env_sps(n, "mjx", repeats=1 if n >= 1024 else 2)
        mjx_many = (
            w.env_sps(n, "mjx", sharding=sh, repeats=1 if n >= 1024 else 2)[0]
            if sh is not None and n % n_dev == 0
            else float("nan")
        )
        c1, c2 = w.c_sps(n, 1), w.c_sps(n, 2)
        best_mjx = max(mjx_one, mjx_many) if mjx_many == mjx_many else mjx_one
        backend_rows.append(
            dict(envs=n, env_c_sps=c_env, env_mjx_sps_1dev=mjx_one, env_mjx_sps_sharded=mjx_many,
                 devices=n_dev,
                 bare_c1_sps=c1, bare_c2_sps=c2, c_over_bare_c2=c_env / c2, c_over_mjx=c_env / best_mjx,
                 compile_c_s=c_comp, compile_mjx_s=mjx_comp)
        )
        print(
            f"{n:>6}{c_env:>10.0f}{mjx_one:>11.0f}{mjx_many:>11.0f}{c1:>10.0f}{c2:>10.0f}{c_env / c2:>10.3f}"
            f"{c_env / best_mjx:>8.2f}",
            flush=True,
        )
    out["backends"] = backend_rows

    # 1c. The same env step on a second course (default: mud v3), side by side.
    if args.compare_config and args.compare_config != args.config:
        cfg2 = cli_config(args.compare_config, args.overrides)
        if cfg2 is None:
            return 2
        w2, n = Workload(cfg2, n_steps), 256
        print(f"\nenv step, {n} envs, substeps/s: --config {args.config} beside {args.compare_config}")
        print(f"{'backend':>8}{args.config:>14}{args.compare_config:>14}{'ratio':>8}")
        compare = []
        for backend in ("c", "mjx"):
            a, b = w.env_sps(n, backend)[0], w2.env_sps(n, backend)[0]
            compare.append(dict(backend=backend, envs=n, sps=a, compare_sps=b, ratio=b / a))
            print(f"{backend:>8}{a:>14.0f}{b:>14.0f}{b / a:>8.2f}", flush=True)
        out["compare_config"] = {"config": args.compare_config, "rows": compare}

    # 2. Full env step against bare physics.
    n_ov = 64 if quick else 256
    t_env, t_bare = w.env_vs_bare(n_ov, 10 if quick else 25)
    out["env_overhead"] = {
        "envs": n_ov,
        "t_env_s": t_env,
        "t_bare_s": t_bare,
        "overhead_pct": 100 * (t_env / t_bare - 1),
    }
    print(
        f"\nfull env step vs bare mjx.step, {n_ov} envs, same substeps: {t_env:.3f} s vs {t_bare:.3f} s "
        f"-> overhead {100 * (t_env / t_bare - 1):+.1f} %"
    )

    # 3. Levers, each against the baseline in this run.
    levers = [("baseline", [])] + [
        (o, [o])
        for o in (
            ["sim.ls_iterations=2", "sim.ls_iterations=8", "sim.iterations=1", "sim.cone=pyramidal"]
            if not quick
            else ["sim.ls_iterations=2"]
        )
    ]
    print(f"\nlevers at {lever_envs} envs (each measured now; physics only)")
    print(f"{'lever':<24}{'MJX sps':>10}{'C2 sps':>10}{'MJX/C2':>8}{'vs baseline':>13}")
    lever_rows, base = [], None
    for name, ov in levers:
        wl = w if not ov else Workload(sm.load_config(args.config, list(args.overrides) + ov), n_steps)
        sps, _ = wl.mjx_sps(lever_envs)
        c2 = wl.c_sps(lever_envs, 2)
        base = sps if base is None else base
        lever_rows.append(dict(lever=name, mjx_sps=sps, c2_sps=c2, ratio=sps / c2, speedup=sps / base))
        print(f"{name:<24}{sps:>10.0f}{c2:>10.0f}{sps / c2:>8.3f}{sps / base:>12.2f}x", flush=True)
    out["levers"] = lever_rows

    # 4. Tracing: the first function that steps a new env traces MJX; later ones reuse that trace.
    out["trace"] = trace_times(cfg, 64)
    t = out["trace"]
    print(
        f"\ntracing (64 envs, a new env): jit(step_batch) {t['first_s']:.2f} s, then a 3-step "
        f"rollout scan of the same env {t['second_s']:.2f} s, a vmap of its per-env step {t['vmap_s']:.2f} s"
    )

    # 5. Compile time, cold and warm persistent cache, in fresh processes.
    with tempfile.TemporaryDirectory() as cache:
        ov = json.dumps(list(args.overrides))
        cold = _subprocess_json(_COMPILE_SCRIPT, cache, args.config, ov)
        warm = _subprocess_json(_COMPILE_SCRIPT, cache, args.config, ov)
    out["compile"] = {"cold": cold, "warm": warm}
    print(f"\nenv step compile (64 envs, fresh process): cold {cold}, warm cache {warm}")

    # 6. The training loop with each backend: start-up cold and warm, then its throughput.
    if not quick:
        out["train"] = {}
        for backend in ("mjx", "c"):
            ov = list(args.overrides) + [f"sim.backend={backend}"]
            out["train"][backend] = _train_figures(ov, args.config, backend_rows)
        m, c = (out["train"][b].get("env_steps_per_s") for b in ("mjx", "c"))
        if m and c:
            out["train"]["c_over_mjx"] = c / m
            print(f"training loop env steps/s, C backend / MJX: {c / m:.2f}x")

    # 7. Peak memory at 4096 envs.
    if not quick:
        with tempfile.TemporaryDirectory() as cache:
            mem = _subprocess_json(_MEMORY_SCRIPT, cache, args.config, json.dumps(list(args.overrides)))
        out["memory_4096"] = mem
        print(f"\npeak RSS, MJX physics at 4096 envs (fresh process): {mem}")

    path = pathlib.Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
