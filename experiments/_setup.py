"""Entry-point helpers of the commands: JAX settings (salamander_mjx.runtime) and CLI config loading."""

from salamander_mjx.runtime import set_cpu_devices, setup_jax

__all__ = ["cli_config", "set_cpu_devices", "setup_jax"]


def cli_config(name: str, overrides):
    """Load a config for a command line; on a bad key or value print one `error:` line, return None."""
    import sys

    import salamander_mjx as sm

    try:
        return sm.load_config(name, overrides)
    except sm.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return None
