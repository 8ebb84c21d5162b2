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


@pytest.mark.parametrize(
    "override, field",
    [
        ("terrain.mud_friction=-1", "terrain.mud_friction=-1.0"),
        ("sim.sim_dt=0", "sim.sim_dt=0.0"),
        ("terrain.transition_width=0", "terrain.transition_width=0.0"),
        ("cpg.saturation=soft", "cpg.saturation='soft'"),
        ("sim.iterations=2.5", "sim.iterations='2.5'"),
        ("terrain.mud_friction=abc", "terrain.mud_friction='abc'"),
        ("terrain.mud_friction=.nan", "terrain.mud_friction='.nan'"),
        ("terrain.mud_friction=nan", "terrain.mud_friction=nan"),
        ("ddpg.critics=3", "ddpg.critics=3"),
        ("ddpg.updates_per_step=-1", "ddpg.updates_per_step=-1"),
    ],
)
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
    with pytest.raises(ConfigError, match="ddpg.batch_size=4096: must not exceed ddpg.replay_capacity=2000"):
        sm.load_config("smoke", ["ddpg.batch_size=4096"])


def test_unknown_preset_lists_presets():
    with pytest.raises(ConfigError, match="no such preset.*default"):
        sm.load_config("nonexistent")


def test_every_field_documented():
    for name, _, doc, allowed in describe():
        assert doc and allowed, name


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--random-gaits", "-1"], "--random-gaits is -1"),
        (["--random-gaits", "4", "--starts", "4"], "without --starts"),
        (["--random-gaits", "4", "--duration", "0"], "--duration is 0.0"),
    ],
)
def test_open_loop_bad_arguments_are_refused(cli, args, needle):
    p = cli("experiments.open_loop", *args)
    assert p.returncode == 2 and needle in p.stderr, p.stderr


def test_cli_bad_override_exits_nonzero_with_one_line(cli):
    p = cli("experiments.open_loop", "terrain.mud_friction=-3")
    assert p.returncode == 2
    err = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and "terrain.mud_friction=-3.0" in err[0], p.stderr


@pytest.mark.parametrize(
    "override, field, want",
    [
        ("ddpg.actor_lr=1e-4", "actor_lr", 1e-4),
        ("ddpg.actor_lr=3E-2", "actor_lr", 3e-2),
        ("terrain.mud_friction=.5", "mud_friction", 0.5),
        ("terrain.mud_start=-2", "mud_start", -2.0),
        ("terrain.mud_start=-2.5e0", "mud_start", -2.5),
        ("ddpg.updates_per_step=3E2", "updates_per_step", 300),
        ("ddpg.updates_per_step=300", "updates_per_step", 300),
        ("train.total_env_steps=1_000", "total_env_steps", 1000),
    ],
)
def test_override_numbers_as_a_user_types_them(override, field, want):
    cfg = sm.load_config("default", [override])
    section = getattr(cfg, override.split(".")[0])
    got = getattr(section, field)
    assert got == want and type(got) is type(want)


def test_yaml_1_1_number_strings_in_a_file_are_numbers(tmp_path):
    """YAML 1.1 reads 1e-4 (no dot) as a string; a preset file may still write it so."""
    p = tmp_path / "mine.yaml"
    p.write_text("ddpg:\n  actor_lr: 1e-4\n  updates_per_step: 1e2\n")
    cfg = sm.load_config(str(p))
    assert cfg.ddpg.actor_lr == 1e-4 and cfg.ddpg.updates_per_step == 100


def test_bool_and_string_overrides():
    from salamander_mjx.config import parse_value

    assert parse_value("x", "true", bool) is True and parse_value("x", "False", bool) is False
    with pytest.raises(ConfigError, match="x='maybe'.*true or false"):
        parse_value("x", "maybe", bool)
    assert sm.load_config("default", ["task.reward=eq11"]).task.reward == "eq11"


def test_default_is_the_dataclass_defaults():
    """One source of defaults: load_config("default") is Config() itself."""
    assert sm.load_config("default") == sm.Config()


@pytest.mark.parametrize(
    "key",
    [
        "ddpg.n_step",
        "ddpg.policy_delay",
        "ddpg.smooth_weight",
        "ddpg.critic_state",
        "ddpg.anchor_ground_factor",
        "train.reset_y_max",
        "robot.limb_motor_damping",
        "terrain.mud_limb_damping",
        "terrain.mud_stiffness",
        "terrain.mud_damping",
        "terrain.ground_stiffness",
        "terrain.ground_damping",
    ],
)
def test_removed_options_are_refused_by_name(key):
    """Options measured not to help, or replaced by the mud course v2 (docs/terrain.md), were removed
    (docs/learning.md keeps their measurements)."""
    with pytest.raises(ConfigError, match=f"unknown config key {key.split('.')[0]}.'{key.split('.')[1]}'"):
        sm.load_config("default", [f"{key}=1"])


def test_launch_prints_no_absent_warp_notice_but_keeps_other_lines():
    """A process that imports the package (and so MJX and Brax) prints nothing about the optional
    Warp backend when it is simply not installed; any other line printed then still comes through."""
    from salamander_mjx import _mjx_import

    p = subprocess.run(
        [sys.executable, "-c", "import salamander_mjx, brax, mujoco.mjx; print('ready')"],
        capture_output=True, text=True, timeout=300,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout == "ready\n" and "warp" not in p.stderr.lower(), (p.stdout, p.stderr[-2000:])
    text = (
        "Failed to import warp: No module named 'warp'\n"
        "Failed to import mujoco_warp: No module named 'warp'\n"
        "Failed to import warp: CUDA driver version is insufficient\n"
        "something else\n"
    )
    assert _mjx_import.without_absent_warp_notice(text) == (
        "Failed to import warp: CUDA driver version is insufficient\nsomething else\n"
    )


_CACHED_PROGRAM = """
import sys, jax, jax.numpy as jnp
from salamander_mjx.runtime import CompileCensus, enable_compilation_cache
enable_compilation_cache(sys.argv[1])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)  # this tiny program too
census = CompileCensus().install()
jax.block_until_ready(jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.ones((8, 8))))
print(int(census.row()["cache_hits"]), int(census.row()["cache_writes"]))
"""


def test_compilation_cache_still_hits_after_it_is_moved(tmp_path):
    """A compilation cache copied to another folder (a CI cache, another user's copy) still serves
    the programs it holds: the cache key does not contain the folder (runtime.enable_compilation_cache
    switches off JAX's GPU autotuning cache, whose path inside the folder was part of every key)."""
    import shutil

    def run(folder):
        p = subprocess.run([sys.executable, "-c", _CACHED_PROGRAM, str(folder)], capture_output=True,
                           text=True, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        return p.stdout.split()

    hits, writes = run(tmp_path / "first")
    assert hits == "0" and int(writes) >= 1  # compiled and written
    shutil.copytree(tmp_path / "first", tmp_path / "moved")
    assert run(tmp_path / "moved") == [writes, "0"]  # every one loaded from the copy, none compiled


def test_learner_sections_are_config_sections_outside_the_core():
    """The gradient adaptation's and Brax's settings are validated sections (`adapt`, `brax`);
    `core_dict` (what a DDPG run, an evaluation or a report depends on) leaves them out, and a saved
    config without them (runs made before they existed) loads with their defaults."""
    from salamander_mjx import config as C

    cfg = sm.load_config("default", ["adapt.iterations=3", "brax.ppo_unroll_length=8"])
    assert (cfg.adapt.iterations, cfg.brax.ppo_unroll_length) == (3, 8)
    assert set(C.to_dict(cfg)) - set(C.core_dict(cfg)) == set(C.LEARNER_SECTIONS) == {"adapt", "brax"}
    assert C.core_dict(cfg) == C.core_dict(sm.load_config("default"))
    old = {k: v for k, v in C.to_dict(sm.load_config("default")).items() if k not in C.LEARNER_SECTIONS}
    assert C.from_dict(old) == sm.load_config("default")
    with pytest.raises(ConfigError, match="brax.normalize_observations='maybe': not a number of type bool"):
        sm.load_config("default", ["brax.normalize_observations=maybe"])


def test_a_ddpg_run_is_reused_whatever_the_other_learners_settings(smoke_run):
    from salamander_mjx.learners.ddpg import trainer

    trainer.check_run(sm.load_config("smoke", ["adapt.iterations=3", "brax.learning_rate=1e-3"]), smoke_run)
    with pytest.raises(ValueError, match="ddpg.tau"):
        trainer.check_run(sm.load_config("smoke", ["ddpg.tau=0.5"]), smoke_run)
