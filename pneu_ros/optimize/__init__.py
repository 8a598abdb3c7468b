"""Material and pressure optimization (paper Sec. 5.2, Appendix A) and the design bundle."""

from .bundle import DesignBundle, load_design_bundle, solve_bundle_shapes, volume_pressure_curve, write_design_bundle
from .materials import MaterialMap, interpolate_modulus, kmeans_groups, sigmoid
from .metrics import hausdorff_distance, vertex_areas
from .optimizer import DesignResult, design_problem, optimize_design, optimize_problem
from .params import OptimizeParams
from .problem import DesignProblem, PneumaticObjective

__all__ = [
    "DesignBundle", "DesignProblem", "DesignResult", "MaterialMap", "OptimizeParams", "PneumaticObjective",
    "design_problem", "hausdorff_distance", "interpolate_modulus", "kmeans_groups", "load_design_bundle",
    "optimize_design", "optimize_problem", "sigmoid", "solve_bundle_shapes", "vertex_areas", "volume_pressure_curve",
    "write_design_bundle",
]
