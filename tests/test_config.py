"""Config loading, overrides and the one validator (messages name field, value and allowed)."""

import subprocess
import sys

import pytest

import salamander_mjx as sm
from salamander_mjx.config import ConfigError, describe


def test_default_loads_with_override():
    cfg = sm.load_config("default", overrides=["terrain.mud_friction=0.2"])
    assert cfg.terrain.mud_friction == 0.2
    assert cfg.n_substeps == round(cfg.sim.ctrl_dt / cfg.sim.sim_dt)


def test_unknown_key_suggests_name():
    with pytest.raises(ConfigError, match=r"terrain\.mud_fricton.*did you mean \"terrain\.mud_friction\""):
        sm.load_config("default", ["terrain.mud_fricton=0.3"])


def test_unknown_section():
    with pytest.raises(ConfigError, match="unknown config key 'terrian'"):
        sm.load_config("default", ["terrian.mud_friction=0.3"])


@pytest.mark.parametrize("override, field", [
    ("terrain.mud_friction=-1", "terrain.mud_friction=-1.0"),
    ("sim.sim_dt=0", "sim.sim_dt=0.0"),
    ("terrain.transition_width=0", "terrain.transition_width=0.0"),
    ("cpg.saturation=soft", "cpg.saturation='soft'"),
    ("sim.iterations=2.5", "sim.iterations=2.5"),
    ("terrain.mud_friction=abc", "terrain.mud_friction='abc'"),
    ("terrain.mud_friction=.nan", "terrain.mud_friction=nan"),
    ("ddpg.critics=3", "ddpg.critics=3"),
    ("ddpg.n_step=0", "ddpg.n_step=0"),
    ("ddpg.policy_delay=0", "ddpg.policy_delay=0"),
])
def test_bad_value_names_field_value_and_allowed(override, field):
    with pytest.raises(ConfigError) as e:
        sm.load_config("default", [override])
    msg = str(e.value)
    assert msg.startswith(field), msg
    assert "allowed" in msg


def test_cross_field_checks():
    with pytest.raises(ConfigError, match="sim.ctrl_dt=0.013.*whole multiple"):
        sm.load_config("default", ["sim.ctrl_dt=0.013"])
    with pytest.raises(ConfigError, match="terrain.mud_end=1.0: must be greater"):
        sm.load_config("default", ["terrain.mud_end=1.0"])
    with pytest.raises(ConfigError, match="train.reset_y_max=4.0: must be less than task.target_distance=4.0"):
        sm.load_config("default", ["train.reset_y_max=4"])


def test_unknown_preset_lists_presets():
    with pytest.raises(ConfigError, match="no such preset.*default"):
        sm.load_config("nonexistent")


def test_every_field_documented():
    for name, _, doc, allowed in describe():
        assert doc and allowed, name


def test_cli_bad_override_exits_nonzero_with_one_line():
    p = subprocess.run([sys.executable, "-m", "experiments.open_loop", "terrain.mud_friction=-3"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    err = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and "terrain.mud_friction=-3.0" in err[0], p.stderr
