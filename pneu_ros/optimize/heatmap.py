"""The error heat map of a design (like the paper's Fig. 5, right): simulated surfaces coloured by
their distance to the target surface, in mm and as a share of the target's bounding-box diagonal."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_path
from .metrics import bbox_diagonal, vertex_errors


def write_error_heatmap(path: str | os.PathLike[str], simulated: Sequence[NDArray[np.float64]],
                        targets: Sequence[NDArray[np.float64]], faces: NDArray[np.int64],
                        names: Sequence[str]) -> None:
    """PNG with one panel per target: the simulated surface (m) coloured by its error (mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    errors = [vertex_errors(s, t, faces) for s, t in zip(simulated, targets, strict=True)]
    top = max(float(max(e.max() for e in errors)), 1e-9) * 1e3
    k = len(simulated)
    fig = plt.figure(figsize=(4.2 * k + 1.2, 4.6), dpi=110)
    cmap = plt.get_cmap("jet")
    for j, (shape, target, error, name) in enumerate(zip(simulated, targets, errors, names, strict=True)):
        ax = fig.add_subplot(1, k, j + 1, projection="3d")
        face_error = error[faces].mean(axis=1) * 1e3
        tri = shape[faces] * 1e3
        collection = Poly3DCollection(tri, facecolors=cmap(face_error / top), edgecolors="none")
        ax.add_collection3d(collection)
        lo, hi = tri.reshape(-1, 3).min(axis=0), tri.reshape(-1, 3).max(axis=0)
        centre, half = (lo + hi) / 2, (hi - lo).max() / 2
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setter(c - half, c + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=18, azim=-60)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        relative = error.max() / bbox_diagonal(target)
        ax.set_title(f"{name}\nmax {error.max() * 1e3:.3f} mm = {relative:.2e} of diagonal", fontsize=9)
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=matplotlib.colors.Normalize(0.0, top))
    bar = fig.colorbar(mappable, ax=fig.axes, shrink=0.7, pad=0.08)
    bar.set_label("distance to target surface (mm)")
    fig.suptitle("simulated shape vs target: vertex distance to the target surface", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
