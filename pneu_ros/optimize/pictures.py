"""Pictures of predicted shapes, for people who would rather look than read."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_path


@dataclasses.dataclass(frozen=True)
class PosePicture:
    """One pose to draw: ``vertices (n, 3)`` m of the predicted surface, the target's (or None)."""

    title: str
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    target_vertices: NDArray[np.float64] | None = None


def draw_pose(pose: PosePicture, path: str | os.PathLike[str],
              rest_vertices: NDArray[np.float64] | None = None) -> Path:
    """Two views of the predicted surface, coloured by the distance (mm) of each vertex to the
    target's vertex, with the target (or, without one, the rest shape) as a faint wireframe, so
    that where the object falls short shows at a glance. Written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v = pose.vertices * 1e3
    faces = np.asarray(pose.faces)
    error = (np.linalg.norm(pose.vertices - pose.target_vertices, axis=1) * 1e3
             if pose.target_vertices is not None else np.zeros(len(v)))
    face_error = error[faces].mean(axis=1)
    vmax = max(float(error.max()), 1e-3)
    cmap = matplotlib.colormaps["viridis"]
    fig = plt.figure(figsize=(10.5, 4.6))
    ghost = pose.target_vertices if pose.target_vertices is not None else rest_vertices
    extent = v if ghost is None else np.vstack([v, ghost * 1e3])
    lo, hi = extent.min(axis=0), extent.max(axis=0)
    center, radius = (lo + hi) / 2, (hi - lo).max() / 2 * 1.1
    for k, (elev, azim) in enumerate(((15, -60), (15, 30))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        if ghost is not None:
            r = ghost * 1e3
            ax.add_collection3d(Poly3DCollection(r[faces], facecolor=(0, 0, 0, 0), edgecolor=(0.3, 0.3, 0.3, 0.15),
                                                 linewidths=0.2))
        ax.add_collection3d(Poly3DCollection(v[faces], facecolors=cmap(face_error / vmax), edgecolor="none"))
        for axis, c in zip("xyz", center, strict=True):
            getattr(ax, f"set_{axis}lim")(c - radius, c + radius)
            getattr(ax, f"set_{axis}label")(f"{axis} (mm)")
        ax.view_init(elev=elev, azim=azim)
        ax.set_box_aspect((1, 1, 1))
    # Room between the views, or the left one's z label runs into the right one's axes.
    fig.subplots_adjust(left=0.02, right=0.84, wspace=0.25)
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=matplotlib.colors.Normalize(0, vmax))
    fig.colorbar(mappable, ax=fig.axes, shrink=0.6, label="distance to target (mm)")
    fig.suptitle(pose.title)
    final = Path(path)
    with atomic_path(final) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return final


def draw_poses(poses: Sequence[PosePicture], directory: str | os.PathLike[str],
               rest_vertices: NDArray[np.float64] | None = None) -> list[Path]:
    """``pose_<k>.png`` for each pose, in ``directory``."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    return [draw_pose(pose, out / f"pose_{k:02d}.png", rest_vertices) for k, pose in enumerate(poses)]
