"""Triangle surfaces and tetrahedral meshes: TetGen meshing, IO, validation (SI units inside)."""

from .io import read_surface, read_tet_mesh, write_surface, write_tet_mesh
from .primitives import cylinder_surface, sphere_surface
from .tetmesh import TET_FACES, TetMesh, boundary_faces_of, signed_tet_volumes, tet_deformation_gradients
from .tetrahedralize import split_all_boundary_tets, tetrahedralize
from .validate import (check_no_self_intersection, point_surface_distance, signed_volume, triangle_areas,
                       validate_domain, validate_surface, winding_number)

__all__ = [
    "TET_FACES", "TetMesh", "boundary_faces_of", "check_no_self_intersection", "cylinder_surface",
    "point_surface_distance", "read_surface", "read_tet_mesh", "signed_tet_volumes", "signed_volume", "sphere_surface",
    "split_all_boundary_tets", "tet_deformation_gradients", "tetrahedralize", "triangle_areas", "validate_domain",
    "validate_surface", "winding_number", "write_surface", "write_tet_mesh",
]
