"""The tetrahedral mesh type and its boundary.

A :class:`TetMesh` is immutable: vertices ``(n, 3) float64`` in metres, tets ``(m, 4) int64``
positively oriented (``det[x1-x0, x2-x0, x3-x0] > 0``) and a region attribute per tet.
"""

from __future__ import annotations

import dataclasses
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

# Local faces of a tet, each ordered so that its normal (right-hand rule) points away from
# the opposite vertex when the tet is positively oriented.
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int64)


def signed_tet_volumes(vertices: NDArray[np.float64], tets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Signed volumes ``(m,) float64`` (m^3) of tets ``(m, 4)`` over ``vertices (n, 3)``."""
    x = vertices[tets]
    e1 = x[:, 1] - x[:, 0]
    e2 = x[:, 2] - x[:, 0]
    e3 = x[:, 3] - x[:, 0]
    return np.einsum("ti,ti->t", np.cross(e1, e2), e3) / 6.0


def edge_matrices(points: NDArray[np.float64], tets: NDArray[np.int64]) -> NDArray[np.float64]:
    """``(m, 3, 3)`` per tet, the columns ``x1 - x0, x2 - x0, x3 - x0`` (m) of its corners in ``points (n, 3)``."""
    corners = points[tets]
    return (corners[:, 1:] - corners[:, :1]).transpose(0, 2, 1)


def tet_deformation_gradients(rest: NDArray[np.float64], deformed: NDArray[np.float64], tets: NDArray[np.int64],
                              rest_inverse: NDArray[np.floating] | None = None) -> NDArray[np.float64]:
    """Deformation gradients ``F (m, 3, 3)`` of tets ``(m, 4)`` from ``rest`` to ``deformed`` ``(n, 3)``:
    ``F = D_s D_m^{-1}`` with D the edge matrices (:func:`edge_matrices`). The one implementation of
    F for linear tets; ``rest_inverse`` (``D_m^{-1}``, ``(m, 3, 3)``) may be passed when it is cached.

    The unit tet stretched by 2 along x:

    >>> import numpy as np
    >>> rest = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> tets = np.array([[0, 1, 2, 3]])
    >>> tet_deformation_gradients(rest, rest * [2.0, 1, 1], tets)[0].diagonal().tolist()
    [2.0, 1.0, 1.0]
    """
    inverse = np.linalg.inv(edge_matrices(rest, tets)) if rest_inverse is None else rest_inverse
    return np.matmul(edge_matrices(deformed, tets), inverse)


def boundary_faces_of(tets: NDArray[np.int64]) -> NDArray[np.int64]:
    """Triangles ``(f, 3) int64`` that belong to exactly one tet, oriented outward.

    Requires positively oriented tets. Vectorized: faces are matched by their sorted index
    triple, so a face shared by two tets cancels.
    """
    faces = tets[:, TET_FACES].reshape(-1, 3)
    key = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return faces[counts[inverse.ravel()] == 1]


@dataclasses.dataclass(frozen=True, eq=False)
class TetMesh:
    """A tetrahedral mesh in SI units.

    Attributes:
        vertices: ``(n, 3) float64``, m.
        tets: ``(m, 4) int64``, positively oriented.
        region: ``(m,) int64`` TetGen region attribute per tet, 0 outside every given region.
    """

    vertices: NDArray[np.float64]
    tets: NDArray[np.int64]
    # None (all zeros) is accepted here and replaced by an array in __post_init__, so readers always get one.
    region: NDArray[np.int64] = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        tets = np.ascontiguousarray(self.tets, dtype=np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise InputError(f"tet mesh: vertices must be (n, 3), got shape {vertices.shape}")
        if tets.ndim != 2 or tets.shape[1] != 4:
            raise InputError(f"tet mesh: tets must be (m, 4), got shape {tets.shape}")
        if len(tets) and (tets.min() < 0 or tets.max() >= len(vertices)):
            raise InputError(f"tet mesh: tet indices must lie in [0, {len(vertices)}), "
                             f"got [{tets.min()}, {tets.max()}]")
        region = (np.zeros(len(tets), dtype=np.int64) if self.region is None
                  else np.ascontiguousarray(self.region, dtype=np.int64).reshape(-1))
        if len(region) != len(tets):
            raise InputError(f"tet mesh: len(region) = {len(region)}, but len(tets) = {len(tets)}")
        for array in (vertices, tets, region):
            array.setflags(write=False)
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "tets", tets)
        object.__setattr__(self, "region", region)

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices))

    @property
    def n_tets(self) -> int:
        return int(len(self.tets))

    @cached_property
    def volumes(self) -> NDArray[np.float64]:
        """Signed rest volumes ``(m,) float64``, m^3 (positive for a valid mesh)."""
        return signed_tet_volumes(self.vertices, self.tets)

    @cached_property
    def boundary_faces(self) -> NDArray[np.int64]:
        """All boundary triangles ``(f, 3) int64``, oriented out of the material.

        Chamber walls point into the chamber cavity (out of the material).
        """
        return boundary_faces_of(self.tets)

    @cached_property
    def boundary_vertex_mask(self) -> NDArray[np.bool_]:
        """``(n,) bool``: True for vertices on any boundary triangle."""
        mask = np.zeros(self.n_vertices, dtype=bool)
        mask[self.boundary_faces.ravel()] = True
        return mask

    def boundary_components(self) -> list[NDArray[np.int64]]:
        """Boundary triangles split into connected surfaces, largest enclosed volume first.

        The outer surface comes first; the others are chamber (hole) walls.
        """
        return _face_components(self.boundary_faces, self.vertices)

    def with_vertices(self, vertices: NDArray[np.float64]) -> TetMesh:
        """The same connectivity over new vertex positions ``(n, 3)`` m."""
        return TetMesh(vertices, self.tets, self.region)


def _face_components(faces: NDArray[np.int64], vertices: NDArray[np.float64]) -> list[NDArray[np.int64]]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(faces) == 0:
        return []
    n = int(faces.max()) + 1
    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    face_label = labels[faces[:, 0]]
    groups = [faces[face_label == k] for k in np.unique(face_label)]
    v = vertices
    # |signed volume| orders the outer surface before the cavities it encloses.
    sizes = [abs(np.einsum("fi,fi->", v[g[:, 0]], np.cross(v[g[:, 1]], v[g[:, 2]]))) for g in groups]
    order = np.argsort(sizes)[::-1]
    return [groups[k] for k in order]
