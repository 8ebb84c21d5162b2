"""Entry-point helpers of the commands: JAX settings (salamander_mjx.runtime), the flags of a run
over several processes, and CLI config loading."""

from salamander_mjx.runtime import is_writer, set_cpu_devices, setup_distributed, setup_jax

__all__ = [
    "add_distributed_args",
    "check_processes",
    "cli_config",
    "command_error",
    "distributed",
    "is_writer",
    "parse_seeds",
    "peer_failed",
    "peer_failure",
    "set_cpu_devices",
    "setup_jax",
    "start",
]


def add_distributed_args(parser) -> None:
    """--coordinator / --num-processes / --process-id: one run over several processes or hosts
    (JAX's distributed runtime, `runtime.setup_distributed`; docs/scale-out.md)."""
    g = parser.add_argument_group("several processes (docs/scale-out.md)")
    g.add_argument(
        "--coordinator",
        default=None,
        help="host:port of process 0, or auto (SLURM, Open MPI); default $SALAMANDER_COORDINATOR, "
        "unset: one process",
    )
    g.add_argument("--num-processes", type=int, default=None, help="default $SALAMANDER_NUM_PROCESSES")
    g.add_argument("--process-id", type=int, default=None, help="default $SALAMANDER_PROCESS_ID")


def distributed(args) -> bool:
    """Join the processes named by the command's flags (`add_distributed_args`) or the
    environment; on a bad setting print one `error:` line and return False."""
    import sys

    try:
        setup_distributed(args.coordinator, args.num_processes, args.process_id)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return False
    return True


def start(args) -> bool:
    """A computing command's JAX setup: the CPU device count, joining the processes named by
    `add_distributed_args`' flags (False after one `error:` line on a bad setting), the
    persistent compilation cache."""
    set_cpu_devices()
    if not distributed(args):
        return False
    setup_jax()
    return True


def parse_seeds(text: str) -> list[int]:
    """'0,1,2' -> [0, 1, 2]; ConfigError naming --seeds otherwise."""
    from salamander_mjx.config import ConfigError

    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--seeds: {text!r}: expected comma-separated integers, e.g. 0,1,2") from None


def check_processes(out, supported: bool = True) -> None:
    """Over several processes: raise ConfigError unless the command names its output (`out`: every
    process must write into the same run, and a default name carries each process's launch time)
    and `supported` (only DDPG's training loop is one global program)."""
    import jax

    from salamander_mjx.config import ConfigError

    if jax.process_count() == 1:
        return
    if out is None:
        raise ConfigError("--out: needed over several processes (each names the same run directory)")
    if not supported:
        raise ConfigError("--learner: one process only (over several processes: ddpg)")


def command_error(error: Exception, run=None) -> int:
    """A command's answer to an error: another process of the run died (`peer_failure`): one line
    naming `run`'s intact checkpoint and exit 1 (`peer_failed`); a ValueError (a bad config,
    checkpoint or size): one `error:` line, returns 2; anything else is raised again."""
    import sys

    if peer_failure(error):
        from salamander_mjx.rundir import RunDir

        latest = RunDir(run).latest_checkpoint() if run else None
        peer_failed(error, f"checkpoint {latest} intact; resume with --resume {run}" if latest else "")
    if not isinstance(error, ValueError):
        raise error
    print(f"error: {error}", file=sys.stderr)
    return 2


def peer_failure(error: Exception) -> bool:
    """Whether `error` is a collective that failed because another process of this run died: over
    several processes, a `JaxRuntimeError` or gloo's failure (which jaxlib raises as a ValueError
    for gloo's UNKNOWN status: "Gloo AllGather failed: ... Connection closed by peer")."""
    import jax

    if jax.process_count() == 1:
        return False
    return isinstance(error, jax.errors.JaxRuntimeError) or "Gloo" in str(error)


def peer_failed(error: Exception, saved: str = "") -> None:
    """End this process of a run over several processes after a collective failed because another
    process died (`peer_failure`, e.g. "Gloo all-reduce failed: Connection closed by peer"): one
    `error:` line naming this process, the cause and what is saved, then exit 1 at once. Exiting
    normally would wait in the runtime's shutdown barrier for the dead process until the heartbeat
    timeout and then abort with a page of C++ log. Files are already complete: every run file is
    written atomically or appended and flushed. Does nothing (returns) in one process, where the
    error is the caller's to raise."""
    import os
    import sys

    import jax

    if jax.process_count() == 1:
        return
    cause = " ".join(str(error).split())
    cause = cause if len(cause) <= 200 else cause[:197] + "..."
    print(
        f"error: process {jax.process_index()} of {jax.process_count()}: another process of this run "
        f"stopped ({cause}){'; ' + saved if saved else ''}",
        file=sys.stderr,
        flush=True,
    )
    sys.stdout.flush()
    os._exit(1)


def cli_config(name: str, overrides):
    """Load a config for a command line; on a bad key or value print one `error:` line, return None."""
    import sys

    import salamander_mjx as sm

    try:
        return sm.load_config(name, overrides)
    except sm.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return None
