"""The optimizer leaves the rest shape even where no first step beats it.

At rest the shape does not depend on the materials, and where inflating the still-uniform frame
first moves the shape away from its target, every pressure gradient points below 0 as well: rest
is a stationary point. The corpus's twisted, expanding bar with stiff end caps stopped there
after 0 iterations (Hausdorff 4.8e-2); the optimizer now takes the probe's best step off it.
"""

from __future__ import annotations

import json

from user_corpus import SHAPES

from pneu_ros.config import load_design_config
from pneu_ros.design.pipeline import read_design_inputs, run_design_pipeline


def test_a_twisted_bar_with_rigid_end_caps_leaves_the_rest_shape(tmp_path) -> None:  # type: ignore[no-untyped-def]
    shape = SHAPES["quad-bar"]()
    rest_path, target_paths = shape.write(tmp_path / "input")
    rest, faces, targets, names = read_design_inputs(rest_path, target_paths, units=shape.units)
    # The paper's objective (no strength term; with it the twisted bar's 12 % expansion is held back).
    config = load_design_config(overrides=["optimize.max_pressure=0", "optimize.strength_limit=false",
                                           "optimize.max_iterations=6",
                                           "optimize.palette_aware=false", "optimize.hausdorff_samples=2000"])
    content = run_design_pipeline(rest, faces, targets, names, tmp_path / "design", config, quiet=True)
    log = json.loads((tmp_path / "design" / "optimization_log.json").read_text())
    layout = json.loads((tmp_path / "design" / "chambers" / "chambers.json").read_text())
    assert layout["always_rigid_tets"] > 0  # the end caps, which the target only rotates
    assert content["table1"]["n_iteration"] == 6
    # Measured: objective 1.33e-3 at rest, 3.8e-4 after 6 iterations; Hausdorff 4.8e-2 -> 3.4e-2.
    assert log[-1]["objective"] < 0.5 * log[0]["objective"]
    assert max(log[-1]["hausdorff"]) < 0.8 * max(log[0]["hausdorff"])
    assert max(max(row) for row in content["pressures"]) > 0
