"""A predicted surface as a coloured triangle list, for RViz or Foxglove (no ROS in it).

simulation_node publishes the predicted surface as a ``visualization_msgs/Marker`` of type
TRIANGLE_LIST: three points per triangle and one RGBA colour per point. This module makes those
arrays. Each vertex is coloured by its distance to the target surface that was commanded:

- blue ``(0, 0, 1)`` on the target (distance 0),
- a linear blend through purple ``(0.5, 0, 0.5)`` at half of ``full_scale``,
- red ``(1, 0, 0)`` at ``full_scale`` metres and beyond (clipped).

Without a target (the rest pose, or no target index) every vertex is :data:`NO_TARGET_COLOUR`,
a neutral grey. Colours are opaque (alpha 1).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..mesh import point_surface_distance

#: RGBA at distance 0.
NEAR_COLOUR = (0.0, 0.0, 1.0, 1.0)
#: RGBA at ``full_scale`` and beyond.
FAR_COLOUR = (1.0, 0.0, 0.0, 1.0)
#: RGBA of every vertex when there is no target to measure against.
NO_TARGET_COLOUR = (0.7, 0.7, 0.7, 1.0)
#: Default full scale of the colour map, m (5 mm: a few percent of a hand-sized object).
DEFAULT_FULL_SCALE = 0.005


def _check_full_scale(full_scale: float) -> None:
    if not (np.isfinite(full_scale) and full_scale > 0):
        raise InputError(f"marker_full_scale: must be a distance > 0 m, got {full_scale!r}")


def distance_colours(distances: ArrayLike, full_scale: float) -> NDArray[np.float64]:
    """``(n, 4)`` RGBA in [0, 1] for ``distances (n,)`` m: blue at 0, red at ``full_scale`` m and beyond."""
    _check_full_scale(full_scale)
    d = np.asarray(distances, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise InputError("distances: must be finite and >= 0 m")
    t = np.clip(d / full_scale, 0.0, 1.0)[:, None]
    return (1.0 - t) * np.asarray(NEAR_COLOUR) + t * np.asarray(FAR_COLOUR)


def triangle_list(vertices: ArrayLike, faces: ArrayLike, vertex_colours: ArrayLike
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Expand an indexed surface into a triangle list: ``points (3f, 3)`` m and ``colours (3f, 4)``,
    points ``3k, 3k+1, 3k+2`` being triangle ``k``'s corners in its own order (which keeps the
    outward normal), each with its vertex's colour ``vertex_colours (n, 4)``."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    c = np.asarray(vertex_colours, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"vertices: expected shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"faces: expected shape (f, 3), got {f.shape}")
    if c.shape != (len(v), 4):
        raise InputError(f"vertex_colours: expected shape ({len(v)}, 4), got {c.shape}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise InputError(f"faces: indices must lie in 0..{len(v) - 1}")
    corners = f.reshape(-1)
    return v[corners], c[corners]


def surface_marker_arrays(vertices: ArrayLike, faces: ArrayLike, target_vertices: ArrayLike | None,
                          full_scale: float = DEFAULT_FULL_SCALE
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The triangle list of a predicted surface, coloured by distance to the target surface.

    Args:
        vertices: ``(n, 3)`` m, the predicted surface, in the placement it is published in.
        faces: ``(f, 3)`` its triangles (the target shares them).
        target_vertices: ``(n, 3)`` m, the commanded target's surface, or None for no target
            (every vertex :data:`NO_TARGET_COLOUR`).
        full_scale: m, the distance drawn red.

    Returns:
        ``points (3f, 3)`` m and ``colours (3f, 4)`` RGBA, as :func:`triangle_list`. The
        distance is exact point-to-surface (not to the target's corresponding vertex), measured
        where the surfaces are placed, so it is the gap a viewer sees between the two.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    _check_full_scale(full_scale)  # with or without a target, so a bad parameter shows at once
    if target_vertices is None:
        colours = np.tile(np.asarray(NO_TARGET_COLOUR), (len(v), 1))
    else:
        target = np.asarray(target_vertices, dtype=np.float64)
        if target.ndim != 2 or target.shape[1] != 3:
            raise InputError(f"target_vertices: expected shape (n, 3), got {target.shape}")
        if len(f) == 0:
            raise InputError("faces: a target surface needs at least one triangle")
        colours = distance_colours(point_surface_distance(v, target, f), full_scale)
    return triangle_list(v, f, colours)
