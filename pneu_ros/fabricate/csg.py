"""Exact solids for the air channels (manifold3d), in millimetres.

A channel is the set of points within its radius of its centre line: the union, over the
centre line's segments, of the convex hull of two spheres (a capsule). The print surfaces
are the material tets' boundaries minus that solid, computed by manifold3d's exact mesh
Booleans, so every channel is a clean 2 mm bore whatever the tet size, and a part stays a
closed 2-manifold. The spheres are polyhedra with ``segments`` edges around, inscribed in
the true sphere, so the bore's radius is ``radius`` at the polyhedron's vertices and
``radius * cos(pi / segments)`` (99.1% at 24 segments) between them.

Coordinates: manifold3d works in mm here (``SCALE`` = 1e3 per m), so that its tolerances
(relative to the bounding box) are far below a micrometre for objects of centimetres.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..errors import RefusedError

if TYPE_CHECKING:
    # The functions import it when called; it has no py.typed, so mypy sees its classes as Any.
    import manifold3d

SCALE = 1.0e3  # mm per m


def to_manifold(vertices: NDArray[np.float64], faces: NDArray[np.int64], what: str) -> manifold3d.Manifold:
    """A manifold3d solid (mm) from a closed, outward-oriented surface in m.

    Raises:
        RefusedError: manifold3d does not accept the surface as a closed 2-manifold.
    """
    import manifold3d

    f = np.asarray(faces, dtype=np.int64)
    used, compact = np.unique(f, return_inverse=True)
    v = np.asarray(vertices, dtype=np.float64)[used] * SCALE
    solid = manifold3d.Manifold(manifold3d.Mesh64(np.ascontiguousarray(v),
                                                  np.ascontiguousarray(compact.reshape(-1, 3), dtype=np.uint64)))
    if solid.status() != manifold3d.Error.NoError:
        raise RefusedError(f"{what}: manifold3d refuses the surface ({solid.status()})")
    return solid


def from_manifold(solid: manifold3d.Manifold) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """``(vertices (n, 3) m, faces (f, 3) int64)`` of a manifold3d solid (mm)."""
    mesh = solid.to_mesh64()
    return (np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3] / SCALE,
            np.asarray(mesh.tri_verts, dtype=np.int64).reshape(-1, 3))


def channel_solid(centerlines: Sequence[NDArray[np.float64]], radius: float,
                  segments: int = 24) -> manifold3d.Manifold:
    """The union of the channels' capsule chains (mm): points within ``radius`` m of each centre line."""
    import manifold3d

    pieces = []
    for line in centerlines:
        spheres = [manifold3d.Manifold.sphere(radius * SCALE, segments).translate(tuple(float(c) for c in p * SCALE))
                   for p in np.asarray(line, dtype=np.float64)]
        pieces += [manifold3d.Manifold.batch_hull([a, b]) for a, b in zip(spheres[:-1], spheres[1:], strict=True)]
    if not pieces:
        return manifold3d.Manifold()
    return manifold3d.Manifold.batch_boolean(pieces, manifold3d.OpType.Add)


def object_solid(vertices: NDArray[np.float64], outer_faces: NDArray[np.int64],
                 chamber_faces: Sequence[NDArray[np.int64]]) -> manifold3d.Manifold:
    """The object (mm): inside the outer surface, outside every chamber (input surfaces, not tets)."""
    import manifold3d

    from ..mesh import signed_volume

    def outward(faces: NDArray[np.int64]) -> NDArray[np.int64]:
        f = np.asarray(faces, dtype=np.int64)
        return f if signed_volume(vertices, f) > 0 else f[:, ::-1]

    solid = to_manifold(vertices, outward(outer_faces), "outer surface")
    chambers = [to_manifold(vertices, outward(f), f"chamber {k}") for k, f in enumerate(chamber_faces)]
    if chambers:
        solid = solid - manifold3d.Manifold.batch_boolean(chambers, manifold3d.OpType.Add)
    return solid
