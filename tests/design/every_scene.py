"""Every built-in scene through every stage of `pneu design` at --coarse (issue 18.5): the
working surface, chambers, frame, design mesh, the optimizer and the palette stage (one
iteration each: this tests that no stage stops a scene, not its accuracy, which `make bench`
measures). The pure twist is refused by the chamber stage's feasibility check, as in the paper.

The scenes are split over two test files so that the test workers share them."""

from __future__ import annotations

import math

import pytest
from fast_design import FAST_DESIGN_OVERRIDES, FAST_PALETTE_OVERRIDES

from pneu_ros.config import load_design_config
from pneu_ros.design.pipeline import run_design_pipeline
from pneu_ros.design.scenes import PAPER_CHAMBERS, make_scene
from pneu_ros.errors import RefusedError

# About 2 min of one core each (the four-way bending cylinder 80 s, the heart 60 s).
CYLINDERS_AND_CUBES = ["cylinder-stretch", "cylinder-bend", "cylinder-expand", "twist-cube", "twist-expand-cube",
                       "heart"]
OBJECTS = ["bending-cylinder", "gripper", "breathing"]


def design_scene_coarse(name: str, directory) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(name, coarse=True)
    config = load_design_config(overrides=[*FAST_DESIGN_OVERRIDES, *FAST_PALETTE_OVERRIDES])
    if PAPER_CHAMBERS[name] == 0:
        with pytest.raises(RefusedError, match="pure twist cannot be realized"):
            run_design_pipeline(scene.rest_vertices, scene.faces, scene.targets, scene.target_names, directory,
                                config, quiet=True)
        return
    content = run_design_pipeline(scene.rest_vertices, scene.faces, scene.targets, scene.target_names, directory,
                                  config, quiet=True)
    table = content["table1"]
    assert table["n_chamber"] == PAPER_CHAMBERS[name] and table["n_target"] == len(scene.targets)
    assert table["n_iteration"] >= 1 and all(math.isfinite(h) and 0 < h < 0.3 for h in table["hausdorff"])
    assert (directory / "design.json").is_file()
