"""Entry-point helpers of the commands: JAX settings (salamander_mjx.runtime), the flags of a run
over several processes, and CLI config loading."""

from salamander_mjx.runtime import is_writer, set_cpu_devices, setup_distributed, setup_jax

__all__ = [
    "add_distributed_args",
    "cli_config",
    "distributed",
    "is_writer",
    "peer_failed",
    "peer_failure",
    "set_cpu_devices",
    "setup_jax",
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
