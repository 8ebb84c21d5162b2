"""salamander_mjx: a salamander robot crossing ground into mud, CPG + MJX + pure-JAX learning.

Public API (used by notebooks, experiments and tests):
  load_config, Config, make_env, SalamanderEnv   configuration and the Brax env
  policy (Policy, load, fixed, by_terrain, actor) what drives the CPG in a rollout
  open_loop, sweep, evaluate                      batched rollouts of one rollout engine (`rollout`)
  trainer.train (DDPG), training                  a whole training run into a run directory; what runs share
  learners (make, names, train_and_evaluate)      every learner behind one interface, by name
  cpg (PARAM_NAMES, PAPER_GROUND, PAPER_MUD, to_action, from_action, simulate), terrain
"""

from salamander_mjx._mjx_import import import_mjx

import_mjx()  # before anything imports MJX (or Brax, which does): drops only its absent-Warp notice

from salamander_mjx import config, cpg, policy, terrain  # noqa: E402
from salamander_mjx.config import Config, ConfigError, load_config  # noqa: E402
from salamander_mjx.env import SalamanderEnv  # noqa: E402
from salamander_mjx.evaluation import evaluate  # noqa: E402
from salamander_mjx.policy import Policy  # noqa: E402
from salamander_mjx.rollout import open_loop  # noqa: E402
from salamander_mjx.sweeps import sweep  # noqa: E402
from salamander_mjx import training  # noqa: E402  (after the modules it imports lazily)
from salamander_mjx import learners  # noqa: E402
from salamander_mjx.learners.ddpg import trainer  # noqa: E402

__all__ = [
    "Config",
    "ConfigError",
    "Policy",
    "SalamanderEnv",
    "config",
    "cpg",
    "evaluate",
    "learners",
    "load_config",
    "make_env",
    "open_loop",
    "policy",
    "sweep",
    "terrain",
    "trainer",
    "training",
]


def make_env(cfg: Config | None = None) -> SalamanderEnv:
    """The salamander Brax env for `cfg` (default config if None)."""
    return SalamanderEnv(cfg)


def _register() -> None:
    from brax import envs

    if "salamander" not in envs._envs:  # noqa: SLF001 (brax keeps its registry private)
        envs.register_environment("salamander", SalamanderEnv)


_register()
