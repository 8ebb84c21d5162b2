"""salamander_mjx: a salamander robot crossing ground into mud, CPG + MJX + pure-JAX learning.

Public API (used by notebooks, experiments and tests):
  load_config, make_env, open_loop, sweep, as_controller, cpg (PARAM_NAMES, PAPER_GROUND, PAPER_MUD, to_action,
  from_action, simulate), terrain, Config.
"""

from salamander_mjx import config, cpg, terrain
from salamander_mjx.config import Config, ConfigError, load_config
from salamander_mjx.env import SalamanderEnv
from salamander_mjx.controller import Controller, as_controller
from salamander_mjx.rollout import open_loop
from salamander_mjx.sweeps import sweep

__all__ = ["Config", "ConfigError", "Controller", "SalamanderEnv", "as_controller", "config", "cpg", "load_config",
           "make_env", "open_loop", "sweep", "terrain"]


def make_env(cfg: Config | None = None) -> SalamanderEnv:
    """The salamander Brax env for `cfg` (default config if None)."""
    return SalamanderEnv(cfg)


def _register() -> None:
    from brax import envs

    if "salamander" not in envs._envs:  # noqa: SLF001 (brax keeps its registry private)
        envs.register_environment("salamander", SalamanderEnv)


_register()
