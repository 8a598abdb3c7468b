"""Geometry setup I (paper Sec. 4.1–4.2): the target deformations, the always-rigid regions and
the pneumatic chambers of a rest surface and its targets.

Main entry: :func:`build_chamber_layout` returns a :class:`ChamberLayout` (``save`` / ``load``
a chamber directory). Modules, in the order the stage runs them:

- :mod:`.layout`: the stage itself, its parameters (:class:`ChamberParams`) and its result;
- :mod:`.rigid`: greedy clustering of deformation gradients and the rigid tests;
- :mod:`.clusters`: volume descriptors and chamber candidates;
- :mod:`.surfaces`: chamber surfaces with safe walls, and their thickness refinement;
- :mod:`.strain`: principal strain directions, for the violated-facet check and the frame;
- :mod:`.plot`: the stage's picture.
"""

from .layout import (ChamberLayout, ChamberParams, always_rigid_tets, anchored_vertices, boundary_facet_owners,
                     build_chamber_layout, chamber_clusters, check_strain_directions, validate_inputs)
from .strain import chamber_strain_field, deformation_gradients_at, violated_facets
from .surfaces import SurfaceParams

__all__ = [
    "ChamberLayout", "ChamberParams", "SurfaceParams", "always_rigid_tets", "anchored_vertices",
    "boundary_facet_owners", "build_chamber_layout", "chamber_clusters", "chamber_strain_field",
    "check_strain_directions", "deformation_gradients_at", "validate_inputs", "violated_facets",
]
