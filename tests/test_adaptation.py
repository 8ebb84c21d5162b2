"""Gradient-based mud-gait adaptation: its settings are validated and it starts from PAPER_GROUND.
(The rollout gradient itself is checked against finite differences in tests/test_grad.py.)"""

import numpy as np
import pytest

import salamander_mjx as sm
from salamander_mjx import adaptation


def test_starts_from_paper_ground():
    a = np.tanh(adaptation.initial_z())
    p = np.asarray(sm.cpg.from_action(a))
    span = np.asarray(sm.cpg.PARAM_HIGH) - np.asarray(sm.cpg.PARAM_LOW)
    # exact except where PAPER_GROUND sits at a bound (kept just inside tanh's range)
    assert np.all(np.abs(p - np.asarray(sm.cpg.PAPER_GROUND)) <= 0.005 * span + 1e-5)


@pytest.mark.parametrize(
    "field, value", [("iterations", 0), ("lr", 0.0), ("horizon_s", -1.0), ("starts", 0), ("clip", 0.0)]
)
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(sm.config.ConfigError, match=rf"adapt\.{field}={value!r}: out of range"):
        sm.load_config("default", [f"adapt.{field}={value}"])


def test_refuses_a_non_differentiable_config():
    with pytest.raises(ValueError, match="sim.backend='c'.*sim.backend=mjx"):
        adaptation.objective(sm.load_config("default"))  # the C backend, the default
    with pytest.raises(ValueError, match="sim.iterations=1"):
        adaptation.objective(sm.load_config("default", ["sim.backend=mjx"]))
