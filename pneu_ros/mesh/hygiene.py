"""Input hygiene for a user's rest and target surfaces: welding seams, unused vertices, units.

Modellers and scanners write surfaces that are closed as shapes but not as meshes: a UV or
normal seam stores one position as several vertices, so the triangle mesh is open along the
seam. :func:`clean_design_surfaces` welds such duplicates, in the rest surface and in every
target alike, drops vertices no face uses and faces that welding collapsed, and reports what
it did, so that :func:`~pneu_ros.mesh.validate.validate_surface` afterwards judges the shape,
not its file. Quads and n-gons are triangulated on read (trimesh's loader).

:func:`check_design_scale` refuses a target whose size says it is in other units than the
rest surface, and a rest surface whose size says ``--units`` is wrong, before any solver
sees them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

# Two vertices are one when their positions differ by less than this share of the bounding-box
# diagonal in the rest surface and in every target (seams store the same position twice, up to
# the file's decimal rounding).
WELD_TOLERANCE = 1e-7

# A target whose bounding-box diagonal differs from the rest surface's by more than this factor
# is taken to be in other units (a soft pneumatic object does not grow or shrink 5-fold).
MAX_TARGET_SIZE_RATIO = 5.0

# Rest-surface sizes (bounding-box diagonal, m) outside which --units is probably wrong: below
# 1 mm no chamber with its walls fits, above 5 m no printer prints it.
MIN_OBJECT_SIZE = 1e-3
MAX_OBJECT_SIZE = 5.0


@dataclasses.dataclass(frozen=True)
class SurfaceCleaning:
    """What :func:`clean_design_surfaces` changed.

    Attributes:
        welded_vertices: vertices merged into another at the same position (seam duplicates).
        unused_vertices: vertices no face referenced, dropped.
        dropped_faces: faces dropped because welding collapsed them or made them repeat another.
        n_vertices, n_faces: sizes after cleaning.
    """

    welded_vertices: int
    unused_vertices: int
    dropped_faces: int
    n_vertices: int
    n_faces: int

    @property
    def changed(self) -> bool:
        return bool(self.welded_vertices or self.unused_vertices or self.dropped_faces)

    def summary(self, name: str) -> str:
        """One console line: what was done to ``name`` (and its targets)."""
        parts = []
        if self.welded_vertices:
            parts.append(f"welded {self.welded_vertices} seam-duplicate vertices")
        if self.unused_vertices:
            parts.append(f"dropped {self.unused_vertices} unused vertices")
        if self.dropped_faces:
            parts.append(f"dropped {self.dropped_faces} collapsed or repeated faces")
        done = "; ".join(parts) if parts else "nothing to clean"
        return f"{name}: {done} ({self.n_vertices} vertices, {self.n_faces} triangles)"


def _weld_groups(rest: NDArray[np.float64], targets: Sequence[NDArray[np.float64]], tolerance: float
                 ) -> NDArray[np.int64]:
    """``(n,)`` representative (lowest index) of each vertex's group of coinciding vertices."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(rest)
    pairs = cKDTree(rest).query_pairs(tolerance, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(n, dtype=np.int64)
    # A pair is one vertex only if every target keeps it together too (else the target tears
    # the surface there, and the pair is two vertices that happen to touch at rest).
    keep = np.ones(len(pairs), dtype=bool)
    for target in targets:
        keep &= np.linalg.norm(target[pairs[:, 0]] - target[pairs[:, 1]], axis=1) <= tolerance
    pairs = pairs[keep]
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    representative = np.full(label.max() + 1, n, dtype=np.int64)
    np.minimum.at(representative, label, np.arange(n, dtype=np.int64))
    return representative[label]


def clean_design_surfaces(rest: NDArray[np.float64], faces: NDArray[np.int64],
                          targets: Sequence[NDArray[np.float64]],
                          tolerance: float = WELD_TOLERANCE
                          ) -> tuple[NDArray[np.float64], NDArray[np.int64], list[NDArray[np.float64]],
                                     SurfaceCleaning]:
    """Weld seam duplicates, drop unused vertices and collapsed faces, in rest and targets alike.

    Args:
        rest: ``(n, 3)`` m, the rest surface.
        faces: ``(f, 3)`` triangles, shared by the rest surface and every target.
        targets: K arrays ``(n, 3)`` m.
        tolerance: weld distance as a share of the rest bounding-box diagonal.

    Returns:
        ``(rest (n', 3), faces (f', 3), targets (K arrays (n', 3)), SurfaceCleaning)``; vertex
        order is kept (each group keeps its first vertex).
    """
    rest = np.asarray(rest, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    targets = [np.asarray(t, dtype=np.float64) for t in targets]
    n = len(rest)
    if n == 0 or len(faces) == 0:
        return rest, faces, targets, SurfaceCleaning(0, 0, 0, n, len(faces))
    diagonal = float(np.linalg.norm(np.ptp(rest, axis=0)))
    representative = _weld_groups(rest, targets, tolerance * diagonal)
    welded = int(np.sum(representative != np.arange(n)))
    merged = representative[faces]
    collapsed = (merged[:, 0] == merged[:, 1]) | (merged[:, 1] == merged[:, 2]) | (merged[:, 0] == merged[:, 2])
    merged = merged[~collapsed]
    # A face repeated with the same orientation (duplicated on export) is one face; the first
    # copy stays. Opposite orientations are left for validation (an inner double wall).
    rotation = np.argmin(merged, axis=1)
    canonical = np.stack([merged[np.arange(len(merged)), (rotation + k) % 3] for k in range(3)], axis=1)
    _, first = np.unique(canonical, axis=0, return_index=True)
    unique_faces = merged[np.sort(first)]
    dropped = len(faces) - len(unique_faces)
    used = np.zeros(n, dtype=bool)
    used[unique_faces.ravel()] = True
    keep = np.flatnonzero(used)
    unused = n - welded - len(keep)  # dropped, and not by merging into another vertex
    remap = np.full(n, -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    cleaning = SurfaceCleaning(welded, unused, dropped, len(keep), len(unique_faces))
    if not cleaning.changed:
        return rest, faces, targets, cleaning
    return rest[keep], remap[unique_faces], [t[keep] for t in targets], cleaning


def check_design_scale(rest: NDArray[np.float64], targets: Sequence[NDArray[np.float64]], rest_name: str,
                       target_names: Sequence[str], units: str = "mm") -> None:
    """Refuse surfaces whose size says they are in other units.

    Raises:
        InputError: the rest surface is under 1 mm or over 5 m across (naming ``--units``), or a
            target's bounding-box diagonal is more than 5x or under 1/5 of the rest surface's.
    """
    from ..units import length_scale

    diagonal = float(np.linalg.norm(np.ptp(rest, axis=0)))
    across = diagonal / length_scale(units)
    if diagonal < MIN_OBJECT_SIZE:
        hint = " (is the file in metres? pass --units m)" if units == "mm" else ""
        raise InputError(f"{rest_name}: the surface is only {across:.3g} {units} across{hint}")
    if diagonal > MAX_OBJECT_SIZE:
        hint = " (is the file in millimetres? pass --units mm)" if units == "m" else ""
        raise InputError(f"{rest_name}: the surface is {across:.3g} {units} across, too large to print{hint}")
    for target, name in zip(targets, target_names, strict=True):
        ratio = float(np.linalg.norm(np.ptp(target, axis=0))) / diagonal
        if not (1.0 / MAX_TARGET_SIZE_RATIO <= ratio <= MAX_TARGET_SIZE_RATIO):
            raise InputError(f"{name}: the target is {ratio:.3g}x the size of {rest_name}; is it in other "
                             f"units? (rest and targets must share one unit)")
