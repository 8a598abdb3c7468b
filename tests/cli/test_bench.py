"""`pneu bench` runs Table 1 as the paper did: pressures unbounded and strength not limited unless the
user says otherwise."""

from __future__ import annotations

from pneu_ros.cli.bench import PAPER_SETTINGS, PAPER_SIZE, mesh_size
from pneu_ros.config import load_design_config


def test_every_size_leaves_pressures_unbounded_before_the_users_overrides() -> None:
    for scene in ("cylinder-bend", "gripper", "heart"):
        for size in ("paper", "coarse", "full"):
            _, _, overrides = mesh_size(scene, size)
            assert overrides[: len(PAPER_SETTINGS)] == PAPER_SETTINGS
            optimize = load_design_config(overrides=overrides)["optimize"]
            assert optimize["max_pressure"] == 0 and optimize["strength_limit"] is False
    assert set(mesh_size("cylinder-bend", "paper")[2][len(PAPER_SETTINGS):]) == set(PAPER_SIZE["cylinder-bend"][2])
    # The user's --set comes last and wins: "supply" is the rig's supply again.
    overrides = [*mesh_size("heart", "coarse")[2], "optimize.max_pressure=supply"]
    assert load_design_config(overrides=overrides)["optimize"]["max_pressure"] == 200e3
    overrides.append("optimize.strength_limit=true")
    assert load_design_config(overrides=overrides)["optimize"]["strength_limit"] is True
