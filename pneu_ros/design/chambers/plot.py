"""A picture of a chamber layout in the spirit of the paper's Fig. 2(a)(b)."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from ...mesh.labels import ChamberLabel

if TYPE_CHECKING:
    from mpl_toolkits.mplot3d import Axes3D

    from .layout import ChamberLayout

CHAMBER_COLOURS = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")


def _equal_axes(ax: Axes3D, points: np.ndarray) -> None:
    centre = 0.5 * (points.max(axis=0) + points.min(axis=0))
    half = 0.5 * float(np.max(np.ptp(points, axis=0)))
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.tick_params(labelsize=6)


def plot_layout(layout: ChamberLayout, path: str | os.PathLike[str], max_points: int = 6000, seed: int = 0) -> None:
    """Write a PNG: (a) tets by label (grey always-rigid, colours chambers, pale soft), (b) the
    chamber surfaces inside the object with their principal strain directions, then the tet
    mesh deformed to each target (at most four) coloured the same way as (a)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ...atomic import atomic_path

    mm = 1e3
    mesh = layout.tet_mesh
    rng = np.random.default_rng(seed)
    label = layout.tet_label
    shown = np.arange(mesh.n_tets)
    # Show every chamber tet up to the budget and fewer soft/rigid ones, so chambers read well.
    chamber = shown[label >= 0]
    other = shown[label < 0]
    if len(chamber) > max_points // 2:
        chamber = rng.choice(chamber, max_points // 2, replace=False)
    if len(other) > max_points // 2:
        other = rng.choice(other, max_points // 2, replace=False)
    shown = np.concatenate([other, chamber])

    def colours(labels: np.ndarray) -> list[str]:
        return [("#7f7f7f" if v == ChamberLabel.ALWAYS_RIGID else "#e8e0c8" if v == ChamberLabel.SOFT
                 else CHAMBER_COLOURS[v % len(CHAMBER_COLOURS)])
                for v in labels]

    n_targets = min(4, len(layout.deformed))
    columns = max(2, n_targets)
    fig = plt.figure(figsize=(max(9.0, 3.6 * columns), 7.6))
    grid = fig.add_gridspec(2, 2 * columns)
    rest_points = mesh.vertices * mm

    ax = fig.add_subplot(grid[0, :columns], projection="3d")
    centroids = mesh.vertices[mesh.tets[shown]].mean(axis=1) * mm
    sizes = np.where(label[shown] >= 0, 4.0, 1.5)
    alpha = 0.9
    ax.scatter(*centroids.T, c=colours(label[shown]), s=sizes, alpha=alpha, linewidths=0)
    _equal_axes(ax, rest_points)
    ax.set_title(f"(a) {layout.n_chambers} chamber region(s) in colour\n"
                 f"grey: always rigid ({layout.n_always_rigid} tets), pale: soft", fontsize=8)

    ax = fig.add_subplot(grid[0, columns:], projection="3d")
    outer = Poly3DCollection(layout.rest_vertices[layout.faces] * mm, facecolor=(0.75, 0.75, 0.75, 0.08),
                             edgecolor=(0.4, 0.4, 0.4, 0.05), linewidths=0.2)
    ax.add_collection3d(outer)
    surfaces_and_directions = zip(layout.chamber_surfaces, layout.chamber_strain_directions, strict=True)
    for i, ((v, f), directions) in enumerate(surfaces_and_directions):
        colour = CHAMBER_COLOURS[i % len(CHAMBER_COLOURS)]
        ax.add_collection3d(Poly3DCollection(v[f] * mm, facecolor=colour, edgecolor="none", alpha=0.35))
        pick = rng.choice(len(f), min(len(f), 250), replace=False)
        centres = v[f[pick]].mean(axis=1) * mm
        length = 2.0
        for k, tone in ((0, "k"), (1, "0.45")):
            d = directions[pick, k] * length
            ax.quiver(*(centres - 0.5 * d).T, *d.T, color=tone, linewidth=0.5, arrow_length_ratio=0.0)
    _equal_axes(ax, rest_points)
    ax.set_title(f"(b) chambers, walls >= {layout.min_wall_thickness * mm:.1f} mm\n"
                 f"principal Green strain directions (black: major)", fontsize=8)

    for k in range(n_targets):
        span = 2 * columns // n_targets
        ax = fig.add_subplot(grid[1, k * span:(k + 1) * span], projection="3d")
        x = layout.deformed[k] * mm
        ax.scatter(*x[mesh.tets[shown]].mean(axis=1).T, c=colours(label[shown]), s=sizes, alpha=alpha, linewidths=0)
        _equal_axes(ax, np.vstack([rest_points, x]))
        ax.set_title(f"target {layout.target_names[k]}\n(soft-material deformation)", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
