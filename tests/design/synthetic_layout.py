"""A synthetic chamber layout for tests of the frame stage.

A cylinder (the paper's cylinder is tens of mm across) with one capsule chamber, always-rigid
end slabs and an analytic deformation applied to the first tet mesh: a vertical stretch, a
bend or a radial expansion concentrated in the middle. It has the attributes of a
``ChamberLayout`` that the frame stage reads, so the stage can be exercised before (and
independently of) the chamber stage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pneu_ros.design.chambers import chamber_strain_field
from pneu_ros.mesh import cylinder_surface, tetrahedralize
from pneu_ros.mesh.labels import ChamberLabel

MM = 1e-3


@dataclass(frozen=True, eq=False)
class SyntheticLayout:
    """Duck-typed subset of ChamberLayout (all lengths m)."""

    rest_vertices: np.ndarray
    faces: np.ndarray
    targets: tuple[np.ndarray, ...]
    target_names: tuple[str, ...]
    tet_mesh: object
    deformed: tuple[np.ndarray, ...]
    tet_label: np.ndarray
    chamber_surfaces: tuple[tuple[np.ndarray, np.ndarray], ...]
    chamber_names: tuple[str, ...]
    chamber_strain_directions: tuple[np.ndarray, ...]
    chamber_strain_eigenvalues: tuple[np.ndarray, ...]
    chamber_strain_targets: tuple[int, ...]


def capsule_surface(radius: float, length: float, edge: float, center: tuple[float, float, float] = (0, 0, 0)
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Closed outward capsule along z (cylinder part ``length``), triangles about ``edge`` m.

    Rings along the profile (half circle, straight side, half circle) at arc spacing ``edge``,
    each with the same number of points, closed by a fan at each pole.
    """
    n_theta = max(8, int(round(2 * np.pi * radius / edge)))
    quarter = 0.5 * np.pi * radius
    n_cap = max(2, int(round(quarter / edge)))
    n_side = max(1, int(round(length / edge)))
    polar = np.linspace(0.0, 0.5 * np.pi, n_cap + 1)[1:]  # from the bottom pole up to the equator
    rings = [(radius * np.sin(a), -length / 2 - radius * np.cos(a)) for a in polar]
    rings += [(radius, z) for z in np.linspace(-length / 2, length / 2, n_side + 1)[1:]]
    rings += [(radius * np.sin(a), length / 2 + radius * np.cos(a)) for a in polar[::-1][1:]]
    theta = 2 * np.pi * np.arange(n_theta) / n_theta
    points = [np.array([[0.0, 0.0, -length / 2 - radius]])]
    for k, (rho, z) in enumerate(rings):
        shift = 0.5 * (k % 2) * (2 * np.pi / n_theta)
        points.append(np.column_stack([rho * np.cos(theta + shift), rho * np.sin(theta + shift), np.full(n_theta, z)]))
    points.append(np.array([[0.0, 0.0, length / 2 + radius]]))
    vertices = np.vstack(points)
    ring = np.arange(n_theta)
    faces = [np.column_stack([np.zeros(n_theta, dtype=np.int64), 1 + (ring + 1) % n_theta, 1 + ring])]
    for k in range(len(rings) - 1):
        a = 1 + k * n_theta + ring
        b = 1 + k * n_theta + (ring + 1) % n_theta
        c = a + n_theta
        d = b + n_theta
        if k % 2 == 0:
            faces += [np.column_stack([a, b, c]), np.column_stack([b, d, c])]
        else:
            faces += [np.column_stack([a, d, c]), np.column_stack([a, b, d])]
    top = len(vertices) - 1
    last = 1 + (len(rings) - 1) * n_theta + ring
    faces.append(np.column_stack([np.full(n_theta, top), last, 1 + (len(rings) - 1) * n_theta + (ring + 1) % n_theta]))
    f = np.vstack(faces).astype(np.int64)
    tri = vertices[f]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("fi,fi->f", normal, tri.mean(axis=1) - np.array([0, 0, 1.0]) * np.clip(
        tri.mean(axis=1)[:, 2:3], -length / 2, length / 2)) < 0
    f[flip] = f[flip][:, [0, 2, 1]]
    return vertices + np.asarray(center), f


def _inside_capsule(points: np.ndarray, radius: float, length: float, center: tuple[float, float, float]) -> np.ndarray:
    p = points - np.asarray(center)
    axis_z = np.clip(p[:, 2], -length / 2, length / 2)
    return np.linalg.norm(p - np.column_stack([np.zeros((len(p), 2)), axis_z]), axis=1) < radius


def _deform(points: np.ndarray, kind: str, height: float, radius: float) -> np.ndarray:
    z = points[:, 2]
    # Smooth bump, 1 in the middle third of the height, 0 at the rigid ends.
    t = np.clip((z + height / 2) / height, 0.0, 1.0)
    bump = np.clip(np.sin(np.pi * (t - 0.15) / 0.7), 0.0, None) ** 2 * ((t > 0.15) & (t < 0.85))
    out = points.copy()
    if kind == "stretch":
        # dz/dz = 1 + 0.3 bump: integrate numerically along z.
        zs = np.linspace(-height / 2, height / 2, 2001)
        ts = (zs + height / 2) / height
        b = np.clip(np.sin(np.pi * (ts - 0.15) / 0.7), 0.0, None) ** 2 * ((ts > 0.15) & (ts < 0.85))
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (b[1:] + b[:-1]) * np.diff(zs))])
        out[:, 2] = z + 0.3 * np.interp(z, zs, integral)
        out[:, :2] *= (1.0 - 0.05 * bump)[:, None]
    elif kind == "expand":
        out[:, :2] *= (1.0 + 0.25 * bump)[:, None]
    elif kind == "bend":
        # Stretch the +x side more than the -x side.
        out[:, 2] = z + 0.15 * bump * z * (1.0 + points[:, 0] / radius) * 0.2
        out[:, :2] *= (1.0 + 0.05 * bump)[:, None]
    else:
        raise ValueError(kind)
    return out


def make_synthetic_layout(kind: str = "stretch", coarse: bool = True, two_chambers: bool = False) -> SyntheticLayout:
    """Cylinder of radius 15 mm and height 70 mm with one (or two stacked) capsule chambers."""
    radius, height = 15 * MM, 70 * MM
    edge = 3 * MM if coarse else 2 * MM
    outer_v, outer_f = cylinder_surface(radius, height, edge)
    tet = tetrahedralize(outer_v, outer_f, max_volume=(edge ** 3) / 3.0)
    chamber_edge = 1.5 * MM if coarse else 1.0 * MM
    specs: tuple[tuple[float, float, tuple[float, float, float]], ...]  # (radius, length, centre) per chamber
    if two_chambers:
        # Two stacked capsules with a 6 mm wall between their caps (z = -3 mm .. 3 mm).
        specs = ((8 * MM, 6 * MM, (0.0, 0.0, -14 * MM)), (8 * MM, 6 * MM, (0.0, 0.0, 14 * MM)))
    else:
        specs = ((8.5 * MM, 30 * MM, (0.0, 0.0, 0.0)),)
    chambers = tuple(capsule_surface(r, length, chamber_edge, c) for r, length, c in specs)
    centroid = tet.vertices[tet.tets].mean(axis=1)
    label = np.full(len(tet.tets), -1, dtype=np.int64)
    label[np.abs(centroid[:, 2]) > height / 2 - 8 * MM] = ChamberLabel.ALWAYS_RIGID
    for c, (r, length, center) in enumerate(specs):
        label[_inside_capsule(centroid, r, length, center)] = c
    deformed = (_deform(tet.vertices, kind, height, radius),)
    target = deformed[0][: len(outer_v)]
    fields = [chamber_strain_field(v, f, tet.vertices, tet.tets, deformed) for v, f in chambers]
    return SyntheticLayout(rest_vertices=outer_v, faces=outer_f, targets=(target,), target_names=(kind,),
                           tet_mesh=tet, deformed=deformed, tet_label=label, chamber_surfaces=chambers,
                           chamber_names=tuple(f"chamber_{c}" for c in range(len(chambers))),
                           chamber_strain_directions=tuple(d for d, _, _ in fields),
                           chamber_strain_eigenvalues=tuple(e for _, e, _ in fields),
                           chamber_strain_targets=tuple(t for _, _, t in fields))
