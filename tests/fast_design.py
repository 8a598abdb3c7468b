"""Configuration overrides that make a design pipeline run take seconds (tests only).

A thick, sparse frame (few groups and tets) and one optimizer iteration: the runs exercise the
pipeline, bundle, nodes and demo, not the optimizer's accuracy (tests/optimize does that).
"""

FAST_DESIGN_OVERRIDES = ["frame.thickness=2.5e-3", "frame.offset=2e-3", "frame.edge_length=10e-3",
                         "optimize.max_iterations=1", "optimize.hausdorff_samples=2000"]
