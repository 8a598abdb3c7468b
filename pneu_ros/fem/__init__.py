"""Pneumatic FEM core: Neo-Hookean tets, chamber pressure, Newton equilibrium (SI units).

Main names: :class:`ElasticModel` (linear and nodal-pressure tets), :class:`QuadraticModel`
(P2 tets for forward solves), :func:`elastic_model`, :func:`solve_equilibrium` / :class:`EquilibriumSolver`,
:func:`solve_boundary_driven`, :func:`chamber_volume` (+ gradient, Hessian),
:class:`SparseSPDSolver`, :func:`backend_name`, :class:`FemParams`.
"""

from .boundary_driven import BoundaryDrivenSolver, graph_laplacian, laplacian_guess, solve_boundary_driven, untangle
from .elastic import ElasticModel, lame_parameters
from .equilibrium import EquilibriumResult, EquilibriumSolver, rigid_align, rigid_support_dofs, solve_equilibrium
from .linear_solvers import NotPositiveDefiniteError, SparseSPDSolver, backend_name
from .params import FemParams
from .pneumatic import (chamber_volume, chamber_volume_gradient, chamber_volume_hessian, check_chamber_faces,
                        signed_chamber_volume)
from .quadratic import QuadraticModel, QuadraticTetMesh, elastic_model

__all__ = [
    "BoundaryDrivenSolver", "ElasticModel", "EquilibriumResult", "EquilibriumSolver", "FemParams",
    "NotPositiveDefiniteError", "QuadraticModel", "QuadraticTetMesh", "SparseSPDSolver", "backend_name",
    "chamber_volume", "chamber_volume_gradient", "chamber_volume_hessian", "check_chamber_faces", "elastic_model",
    "graph_laplacian", "lame_parameters", "laplacian_guess", "rigid_align", "rigid_support_dofs",
    "signed_chamber_volume", "solve_boundary_driven", "solve_equilibrium", "untangle",
]
