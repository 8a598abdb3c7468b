import dataclasses

import pytest

from pneu_ros.actuate.hardware import load_calibration
from pneu_ros.config import build_params, load_design_config, supply_pressure
from pneu_ros.errors import InputError
from pneu_ros.optimize import OptimizeParams


def test_yaml_section_equals_dataclass_defaults_but_bounds_pressure_by_the_supply() -> None:
    # The library's default is the paper's (no bound); design.yaml's "supply" is the rig's supply.
    from_yaml = build_params(OptimizeParams, load_design_config()["optimize"], "optimize")
    assert from_yaml == dataclasses.replace(OptimizeParams(), max_pressure=supply_pressure())
    assert supply_pressure() == load_calibration().supply_pressure == 200e3


def test_an_override_replaces_the_supply_bound() -> None:
    config = load_design_config(overrides=["optimize.max_pressure=3.5e5"])
    assert config["optimize"]["max_pressure"] == 3.5e5
    assert load_design_config(overrides=["optimize.max_pressure=0"])["optimize"]["max_pressure"] == 0


def test_paper_values_are_the_defaults() -> None:
    params = OptimizeParams()
    assert params.alpha == 0.001
    assert params.initial_beta == 0.5
    assert params.full_space_groups == 1862
    assert params.interpolation == "linear"


@pytest.mark.parametrize("key, value, message", [
    ("youngs_modulus_stiff", 1e5, "E_soft < E_stiff"),
    ("interpolation", "cubic", "interpolation"),
    ("alpha", -1.0, "alpha"),
    ("max_pressure", -1.0, "max_pressure"),
    ("initial_beta", 1.0, "initial_beta"),
    ("max_iterations", 0, "max_iterations"),
    ("poisson_ratio_soft", 0.5, "poisson_ratio_soft"),
    ("poisson_ratio_stiff", -1.0, "poisson_ratio_stiff"),
    ("poisson_ratio", 0.45, "unknown key"),  # one ν for everything is gone: set both instead
])
def test_bad_values_are_refused(key: str, value: object, message: str) -> None:
    with pytest.raises(InputError, match=message):
        build_params(OptimizeParams, {key: value}, "optimize")


def test_unknown_key_is_refused() -> None:
    with pytest.raises(InputError, match="unknown key"):
        build_params(OptimizeParams, {"beta0": 0.5}, "optimize")
