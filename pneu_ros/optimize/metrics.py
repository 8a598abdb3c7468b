"""Shape errors: vertex areas for W_match and the symmetric, surface-sampled Hausdorff distance."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..mesh.validate import point_surface_distance, triangle_areas


def vertex_areas(vertices: NDArray[np.float64], faces: NDArray[np.int64], n_vertices: int | None = None
                 ) -> NDArray[np.float64]:
    """s_b: one third of each vertex's one-ring area, ``(n,)`` m^2 (paper Sec. 5.2).

    They sum to the surface area; vertices on no face get 0.
    """
    f = np.asarray(faces, dtype=np.int64)
    n = len(vertices) if n_vertices is None else n_vertices
    areas = triangle_areas(vertices, f)
    # numpy's stub types bincount as intp, even with float weights.
    return np.bincount(f.ravel(), weights=np.repeat(areas / 3.0, 3), minlength=n)  # type: ignore[return-value]


def bbox_diagonal(vertices: NDArray[np.float64]) -> float:
    """Length of the axis-aligned bounding box diagonal, m."""
    v = np.asarray(vertices, dtype=np.float64)
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def sample_surface(vertices: NDArray[np.float64], faces: NDArray[np.int64], n_samples: int, seed: int = 0
                   ) -> NDArray[np.float64]:
    """The vertices plus ``n_samples`` area-uniform random points on the triangles, ``(k, 3)`` m."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    rng = np.random.default_rng(seed)
    areas = triangle_areas(v, f)
    total = areas.sum()
    if not total > 0:
        raise InputError("surface: has zero area")
    chosen = rng.choice(len(f), size=n_samples, p=areas / total)
    u = rng.random((n_samples, 2))
    flip = u.sum(axis=1) > 1
    u[flip] = 1.0 - u[flip]
    tri = v[f[chosen]]
    points = tri[:, 0] + u[:, :1] * (tri[:, 1] - tri[:, 0]) + u[:, 1:] * (tri[:, 2] - tri[:, 0])
    used = np.unique(f)
    return np.concatenate([v[used], points])


def hausdorff_distance(vertices_a: NDArray[np.float64], faces_a: NDArray[np.int64],
                       vertices_b: NDArray[np.float64], faces_b: NDArray[np.int64],
                       n_samples: int = 20000, seed: int = 0, relative_to: float | None = None) -> float:
    """Symmetric Hausdorff distance between two triangle surfaces, sampled on both surfaces.

    Each surface is sampled at its vertices and ``n_samples`` random points (fixed ``seed``);
    the distance of every sample to the *other* surface is exact (point-to-triangle, AABB
    tree), so the result is a lower bound of the true Hausdorff distance that converges with
    the sample count. Divided by ``relative_to`` (for example the target's bounding-box
    diagonal, as in Table 1) when given; otherwise m.
    """
    a = sample_surface(vertices_a, faces_a, n_samples, seed)
    b = sample_surface(vertices_b, faces_b, n_samples, seed + 1)
    d = max(float(point_surface_distance(a, vertices_b, faces_b).max()),
            float(point_surface_distance(b, vertices_a, faces_a).max()))
    if relative_to is not None:
        if not relative_to > 0:
            raise InputError(f"relative_to: must be > 0, got {relative_to}")
        d /= relative_to
    return d


def vertex_errors(vertices: NDArray[np.float64], target_vertices: NDArray[np.float64],
                  target_faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """``(n,)`` distance (m) of each simulated vertex to the target surface (for heat maps)."""
    return point_surface_distance(vertices, target_vertices, target_faces)
