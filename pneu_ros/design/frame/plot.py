"""A picture like the paper's Fig. 2(c)(d): the quad layout on the chambers and the frame."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _shade(vertices: np.ndarray, faces: np.ndarray, color: np.ndarray, light: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    intensity = 0.35 + 0.65 * np.abs(normal @ light)
    rgb = np.clip(color[:, :3] * intensity[:, None], 0.0, 1.0)
    return np.column_stack([rgb, color[:, 3]])


def plot_frame(path: str | Path, frame: Any, outer_vertices: np.ndarray, outer_faces: np.ndarray,
               title: str = "") -> None:
    """Write a two-panel PNG: (c) quad layout on the chamber surfaces with the principal
    direction field, (d) the frame solids (struts blue, nodes orange, inactive edges grey) in
    the outline of the object. Coordinates are shown in mm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    from ...atomic import atomic_path

    mm = 1e3
    light = np.array([0.4, -0.5, 0.75])
    light /= np.linalg.norm(light)
    # Zoom on the chambers (a small chamber in a big object would be a dot otherwise).
    chamber_points = np.vstack([ch.vertices for ch in frame.chambers]) * mm
    extent_lo = chamber_points.min(axis=0)
    extent_hi = chamber_points.max(axis=0)
    center = 0.5 * (extent_lo + extent_hi)
    half = 0.5 * float((extent_hi - extent_lo).max()) * 1.25 + 3.0

    fig = plt.figure(figsize=(12, 6.5))
    panels = [fig.add_subplot(1, 2, k + 1, projection="3d") for k in range(2)]
    # (c) quad layout
    ax = panels[0]
    for ch in frame.chambers:
        colors = np.tile(np.array([[0.80, 0.85, 0.95, 0.35]]), (len(ch.faces), 1))
        shaded = _shade(ch.vertices, ch.faces, colors, light)
        ax.add_collection3d(Poly3DCollection(ch.vertices[ch.faces] * mm, facecolors=shaded, edgecolors="none"))
    segments = np.array([[frame.node_surface[a], frame.node_surface[b]] for a, b in frame.edges]) * mm
    family_color = np.where(frame.edge_family[:, None] == 0, [[0.75, 0.1, 0.1, 1.0]], [[0.1, 0.2, 0.7, 1.0]])
    ax.add_collection3d(Line3DCollection(segments, colors=family_color, linewidths=2.0))
    ax.scatter(*(frame.node_surface * mm).T, s=4, c="k", depthshade=False)
    ax.set_title(f"{title + chr(10) if title else ''}(c) quad layout: {len(frame.edges)} edges, "
                 f"red = major strain direction, blue = minor\n"
                 f"frame edges: mean angle {frame.metrics['mean_angle_deg']:.1f}°, "
                 f"{100 * frame.metrics['length_share_within_tolerance']:.0f} % within "
                 f"±{100 * frame.params.length_tolerance:.0f} % of {frame.params.edge_length * mm:g} mm", fontsize=9)
    # (d) frame solids
    ax = panels[1]
    outline = outer_vertices[outer_faces] * mm
    # Only the part of the object's outline inside the zoomed box (matplotlib does not clip 3D).
    outline = outline[np.all(np.abs(outline.mean(axis=1) - center) <= half, axis=1)]
    ax.add_collection3d(Poly3DCollection(outline, facecolors=(0.6, 0.6, 0.6, 0.04), edgecolors="none"))
    if len(frame.union_faces):
        n_edge_groups = int(np.sum(frame.edge_group >= 0))
        is_node = frame.union_face_group >= n_edge_groups
        colors = np.where(is_node[:, None], [[0.95, 0.55, 0.1, 1.0]], [[0.15, 0.4, 0.85, 1.0]])
        ax.add_collection3d(Poly3DCollection(frame.union_vertices[frame.union_faces] * mm,
                                             facecolors=_shade(frame.union_vertices, frame.union_faces, colors, light),
                                             edgecolors="none"))
    inactive = frame.edge_group < 0
    if np.any(inactive):
        ax.add_collection3d(Line3DCollection(segments[inactive], colors=[(0.5, 0.5, 0.5, 0.6)], linewidths=0.8,
                                             linestyles="dotted"))
    ax.set_title(f"(d) frame: {frame.n_groups} groups ({int(np.sum(frame.edge_group >= 0))} struts, "
                 f"{int(np.sum(frame.node_group >= 0))} nodes); dotted = no frame\n"
                 f"(wall shared with another chamber or a rigid region)", fontsize=9)
    for ax in panels:
        ax.set_xlim(center[0] - half, center[0] + half)
        ax.set_ylim(center[1] - half, center[1] + half)
        ax.set_zlim(center[2] - half, center[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=18, azim=-60)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
