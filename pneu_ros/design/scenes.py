"""Test scenes of the paper (Table 1), made by code: a rest surface and its target surfaces.

Every scene is a closed, outward-oriented triangle surface in metres with K target surfaces of
the same connectivity. Targets are smooth closed-form maps of the rest shape, chosen so that
they are pneumatically realizable (some region gains volume) and so that the chamber analysis
of Sec. 4.2 finds the paper's chamber counts:

- bends keep the concave side's length (times a small stretch) and lengthen the convex side,
  so a bend inflates one side of the cross-section only; four bends of a cylinder then give
  four quadrant chambers (paper Fig. 2), one bend gives one;
- each of the heart's two targets expands one half while the other keeps its size (two
  chambers: no gauge pressure can shrink a half);
- the pure twist is volume preserving (refused), the twisted-expanded cube gains volume.

Surfaces are built from structured grids at resolutions that give the rest tet mesh Table 1's
``#vert`` and ``#tet`` (see :data:`SCENE_BOUNDARY_VERTICES`); ``coarse=True`` gives roughly 1/5
of Table 1's ``#bvert`` for fast tests.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

MM = 1e-3

SCENE_NAMES: tuple[str, ...] = (
    "cylinder-stretch",
    "cylinder-bend",
    "cylinder-expand",
    "twist-cube",
    "twist-expand-cube",
    "bending-cylinder",
    "gripper",
    "heart",
    "breathing",
)

# Table 1 boundary vertex counts (#bvert) and tet counts (#tet) of the paper.
PAPER_BOUNDARY_VERTICES: dict[str, int] = {
    "cylinder-stretch": 4400, "cylinder-bend": 4400, "cylinder-expand": 4400,
    "twist-cube": 5074, "twist-expand-cube": 5074, "bending-cylinder": 6104,
    "gripper": 4400, "heart": 9950, "breathing": 7222,
}
PAPER_TETS: dict[str, int] = {
    "cylinder-stretch": 12602, "cylinder-bend": 12602, "cylinder-expand": 12602,
    "twist-cube": 67783, "twist-expand-cube": 67783, "bending-cylinder": 62847,
    "gripper": 41449, "heart": 57859, "breathing": 20270,
}
PAPER_VERTICES: dict[str, int] = {
    "cylinder-stretch": 4173, "cylinder-bend": 4173, "cylinder-expand": 4173,
    "twist-cube": 13369, "twist-expand-cube": 13369, "bending-cylinder": 14130,
    "gripper": 8426, "heart": 13477, "breathing": 5602,
}
# Boundary vertex counts of the full-resolution scene surfaces, chosen so that the rest tet mesh
# has Table 1's #vert and #tet (within 25 %). For the cube, the bending cylinder and the gripper
# that is Table 1's #bvert too. For the cylinders and the frog Table 1's #bvert exceeds its #vert,
# so it cannot count the boundary of that mesh; matching #vert and #tet there takes about half
# of it (and seven eighths for the heart).
SCENE_BOUNDARY_VERTICES: dict[str, int] = {
    "cylinder-stretch": 2400, "cylinder-bend": 2400, "cylinder-expand": 2400,
    "twist-cube": 5074, "twist-expand-cube": 5074, "bending-cylinder": 6104,
    "gripper": 4400, "heart": 8600, "breathing": 3300,
}
PAPER_CHAMBERS: dict[str, int] = {
    "cylinder-stretch": 1, "cylinder-bend": 1, "cylinder-expand": 1, "twist-cube": 0,
    "twist-expand-cube": 1, "bending-cylinder": 4, "gripper": 1, "heart": 2, "breathing": 1,
}
COARSE_FACTOR = 0.2


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """A rest surface and its targets.

    Attributes:
        name: one of :data:`SCENE_NAMES`.
        rest_vertices: ``(n, 3) float64``, m.
        faces: ``(f, 3) int64``, outward oriented, shared by rest and targets.
        targets: K arrays ``(n, 3) float64``, m.
        target_names: K names, used for the output files ``target_<name>.obj``.
        max_tet_volume: suggested TetGen volume bound (m^3) giving about Table 1's tet count.
    """

    name: str
    rest_vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    targets: tuple[NDArray[np.float64], ...]
    target_names: tuple[str, ...]
    max_tet_volume: float | None = None


# --------------------------------------------------------------------------------------------
# Smooth 1D profiles


def smoothstep(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """C2 quintic step: 0 for t <= 0, 1 for t >= 1."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


def _window(z: NDArray[np.float64], start: float, end: float, ramp: float) -> NDArray[np.float64]:
    """1 on [start + ramp, end - ramp], 0 outside [start, end], C2 ramps in between."""
    return smoothstep((z - start) / ramp) * smoothstep((end - z) / ramp)


def _window_integral(z: NDArray[np.float64], start: float, end: float, ramp: float,
                     samples: int = 4001) -> NDArray[np.float64]:
    """The integral of :func:`_window` from -inf to z (numerically, on a fine 1D grid)."""
    lo, hi = start - ramp, end + ramp
    grid = np.linspace(lo, hi, samples)
    w = _window(grid, start, end, ramp)
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(grid))])
    return np.interp(z, grid, cumulative)


# --------------------------------------------------------------------------------------------
# Structured surfaces


@dataclasses.dataclass(frozen=True)
class _Tube:
    """A closed tube: side grid plus two flat disk caps, in parameter coordinates.

    ``s`` in [0, 1] along the tube, ``rho`` in [0, 1] radial fraction, ``theta`` angle.
    """

    s: NDArray[np.float64]
    rho: NDArray[np.float64]
    theta: NDArray[np.float64]
    faces: NDArray[np.int64]


def _disk_triangulation(n_ring: int, spacing: float) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Points ``(p, 2)`` in the unit disk (the ``n_ring`` ring points first) and CCW triangles.

    ``spacing`` is the target edge length relative to the radius; interior points lie on a
    hexagonal lattice so that the cap triangles are close to equilateral.
    """
    from scipy.spatial import Delaunay

    angles = 2.0 * np.pi * np.arange(n_ring) / n_ring
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    h = spacing
    rows = np.arange(-1.0, 1.0 + h, h * math.sqrt(3) / 2)
    points = []
    for k, y in enumerate(rows):
        xs = np.arange(-1.0, 1.0 + h, h) + (0.5 * h if k % 2 else 0.0)
        points.append(np.column_stack([xs, np.full_like(xs, y)]))
    lattice = np.vstack(points)
    lattice = lattice[np.linalg.norm(lattice, axis=1) < 1.0 - 0.6 * h]
    all_points = np.vstack([ring, lattice])
    triangles = Delaunay(all_points).simplices.astype(np.int64)
    a, b, c = (all_points[triangles[:, i]] for i in range(3))
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    triangles[cross < 0] = triangles[cross < 0][:, [0, 2, 1]]
    # Delaunay of a convex point set can add near-flat slivers on the hull: drop zero-area ones.
    keep = np.abs(cross) > 1e-12
    return all_points, triangles[keep]


def _tube(n_theta: int, n_s: int, s_nodes: NDArray[np.float64] | None = None) -> _Tube:
    """A closed tube with ``n_theta`` vertices per ring and ``n_s`` segments along it.

    Faces are oriented outward for the standard embedding (theta counter-clockwise about +s).
    """
    s_values = np.linspace(0.0, 1.0, n_s + 1) if s_nodes is None else s_nodes
    n_rings = len(s_values)
    theta_ring = 2.0 * np.pi * np.arange(n_theta) / n_theta
    s = np.repeat(s_values, n_theta)
    theta = np.tile(theta_ring, n_rings)
    rho = np.ones_like(s)
    i = np.arange(n_rings - 1)[:, None]
    j = np.arange(n_theta)[None, :]
    a = i * n_theta + j
    b = i * n_theta + (j + 1) % n_theta
    c = (i + 1) * n_theta + (j + 1) % n_theta
    d = (i + 1) * n_theta + j
    side = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    disk, disk_tri = _disk_triangulation(n_theta, 2.0 * np.pi / n_theta)
    interior = disk[n_theta:]
    n_side = len(s)
    caps = []
    extra_s, extra_rho, extra_theta = [], [], []
    for cap, (s_cap, ring_start) in enumerate([(0.0, 0), (1.0, (n_rings - 1) * n_theta)]):
        base = n_side + cap * len(interior)
        index = np.where(np.arange(len(disk)) < n_theta, ring_start + np.arange(len(disk)),
                         base + np.arange(len(disk)) - n_theta)
        tri = index[disk_tri]
        # The disk is CCW seen from +s: the top cap (s=1) keeps it, the bottom cap flips.
        caps.append(tri if cap == 1 else tri[:, [0, 2, 1]])
        extra_s.append(np.full(len(interior), s_cap))
        extra_rho.append(np.linalg.norm(interior, axis=1))
        extra_theta.append(np.arctan2(interior[:, 1], interior[:, 0]))
    return _Tube(
        s=np.concatenate([s, *extra_s]),
        rho=np.concatenate([rho, *extra_rho]),
        theta=np.concatenate([theta, *extra_theta]),
        faces=np.concatenate([side, *caps]).astype(np.int64),
    )


def _tube_for_count(radius: float, length: float, n_boundary: int) -> _Tube:
    """A tube whose vertex count is about ``n_boundary`` with near-uniform edge lengths."""
    area = 2 * math.pi * radius * length + 2 * math.pi * radius**2 / (math.sqrt(3) / 2)
    h = math.sqrt(area / n_boundary)
    n_theta = max(12, int(round(2 * math.pi * radius / h)))
    n_s = max(4, int(round(length / h)))
    n_s += n_s % 2  # an even count puts a ring at mid-length (the gripper's anchored palm)
    return _tube(n_theta, n_s)


def _cube_grid(n: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The surface of [-1, 1]^3 as a grid of ``n`` x ``n`` squares per face, outward triangles.

    ``6 n^2 + 2`` vertices.
    """
    keys: list[NDArray[np.int64]] = []
    quads: list[NDArray[np.int64]] = []
    offset = 0
    grid_u, grid_v = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    u, v = grid_u.ravel(), grid_v.ravel()
    for axis in range(3):
        for side in (0, n):
            lattice = np.zeros((len(u), 3), dtype=np.int64)
            lattice[:, axis] = side
            lattice[:, (axis + 1) % 3] = u
            lattice[:, (axis + 2) % 3] = v
            keys.append(lattice)
            i = np.arange(n)[:, None]
            j = np.arange(n)[None, :]
            a = i * (n + 1) + j
            b = (i + 1) * (n + 1) + j
            c = (i + 1) * (n + 1) + j + 1
            d = i * (n + 1) + j + 1
            quad = np.stack([a, b, c, d], -1).reshape(-1, 4) + offset
            quads.append(quad if side == n else quad[:, ::-1])
            offset += len(u)
    lattice = np.vstack(keys)
    unique, inverse = np.unique(lattice, axis=0, return_inverse=True)
    quad = inverse.ravel()[np.vstack(quads)]
    # Split each quad along alternating diagonals so that the grid has no preferred direction.
    faces = np.concatenate([quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]])
    points = unique.astype(np.float64) * (2.0 / n) - 1.0
    return points, faces.astype(np.int64)


def _sphere_grid(n: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Unit sphere from the equi-angular cube grid (``6 n^2 + 2`` vertices), outward."""
    cube, faces = _cube_grid(n)
    warped = np.tan(cube * (np.pi / 4))
    return warped / np.linalg.norm(warped, axis=1, keepdims=True), faces


def _n_for_count(n_boundary: int) -> int:
    return max(3, int(round(math.sqrt((n_boundary - 2) / 6))))


# --------------------------------------------------------------------------------------------
# Scenes


def _target_count(name: str, coarse: bool) -> int:
    # The coarse test meshes stay at a fifth of Table 1's #bvert, as they always were.
    return int(PAPER_BOUNDARY_VERTICES[name] * COARSE_FACTOR) if coarse else SCENE_BOUNDARY_VERTICES[name]


def _max_volume(rest: NDArray[np.float64], faces: NDArray[np.int64], name: str, coarse: bool) -> float | None:
    """A TetGen volume bound giving about Table 1's #tet, or None where quality alone does.

    Quality meshing of the Table 1 boundary already gives 5-8 tets per boundary vertex; only
    the scenes with more tets per boundary vertex in the paper need a bound.
    """
    from ..mesh.validate import signed_volume

    if coarse:
        # The frog's interior would otherwise get tets so large that a handful of them make a
        # separate "chamber" at the edge of the rigid body.
        return 2e-8 if name == "breathing" else None
    if PAPER_TETS[name] < 7 * SCENE_BOUNDARY_VERTICES[name]:
        return None
    # TetGen's quality refinement adds tets near the boundary; the bound governs the interior.
    return 2.0 * signed_volume(rest, faces) / PAPER_TETS[name]


def _bend(u: NDArray[np.float64], v: NDArray[np.float64], z: NDArray[np.float64], *,
          start: float, end: float, ramp: float, angle: float, stretch: float
          ) -> NDArray[np.float64]:
    """Bend a straight bar about the line u = 0 (its concave side) over z in [start, end].

    ``u >= 0`` is the distance from the concave side, ``v`` the coordinate along the bending
    axis, ``z`` along the bar. The concave side lengthens by ``stretch`` and every fibre at
    distance u by ``stretch + u * curvature``, so the bend gains volume everywhere it acts and
    most on the convex side; outside the window the bar moves rigidly. Returns ``(n, 3)``
    positions in the (u, v, z) frame.
    """
    length = _window_integral(np.array([end + ramp]), start, end, ramp)[0]
    curvature = angle / length
    grid = np.linspace(min(z.min(), start - ramp), max(z.max(), end + ramp), 4001)
    w = _window(grid, start, end, ramp)
    speed = 1.0 + stretch * w
    phi_rate = curvature * w

    def cumulative(f: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(grid))])

    phi = cumulative(phi_rate)
    # The concave side curve: arc length grows with `speed`, direction turns with phi.
    cu = cumulative(-speed * np.sin(phi))
    cz = cumulative(speed * np.cos(phi)) + grid[0]
    phi_z = np.interp(z, grid, phi)
    base_u = np.interp(z, grid, cu)
    base_z = np.interp(z, grid, cz)
    # Normal (rotated u axis) is (cos phi, sin phi) in the (u, z) plane.
    new_u = base_u + u * np.cos(phi_z)
    new_z = base_z + u * np.sin(phi_z)
    return np.column_stack([new_u, v, new_z])


def _cylinder(name: str, coarse: bool, radius: float, height: float
              ) -> tuple[NDArray[np.float64], NDArray[np.int64], _Tube]:
    tube = _tube_for_count(radius, height, _target_count(name, coarse))
    rest = np.column_stack([radius * tube.rho * np.cos(tube.theta), radius * tube.rho * np.sin(tube.theta),
                            height * tube.s])
    return rest, tube.faces, tube


def _bent_cylinder(rest: NDArray[np.float64], radius: float, height: float, direction: float,
                   angle: float) -> NDArray[np.float64]:
    """Bend the z-axis cylinder so that its side at polar angle ``direction`` is convex."""
    c, s = math.cos(direction), math.sin(direction)
    along = rest[:, 0] * c + rest[:, 1] * s  # towards the convex side
    across = -rest[:, 0] * s + rest[:, 1] * c
    bent = _bend(along + radius, across, rest[:, 2], start=0.2 * height, end=0.8 * height,
                 ramp=0.12 * height, angle=angle, stretch=0.03)
    along_new = bent[:, 0] - radius
    return np.column_stack([along_new * c - bent[:, 1] * s, along_new * s + bent[:, 1] * c, bent[:, 2]])


def _scene_cylinder(name: str, coarse: bool) -> Scene:
    radius, height = 15 * MM, 70 * MM
    rest, faces, _ = _cylinder(name, coarse, radius, height)
    x, y, z = rest.T
    start, end, ramp = 0.2 * height, 0.8 * height, 0.12 * height
    if name == "cylinder-stretch":
        # The middle lengthens by 30 %, the bottom is anchored, the top translates rigidly.
        target = np.column_stack([x, y, z + 0.3 * _window_integral(z, start, end, ramp)])
        target_name = "stretch"
    elif name == "cylinder-bend":
        target = _bent_cylinder(rest, radius, height, 0.0, math.radians(45))
        target_name = "bend"
    else:
        # The middle bulges radially by 25 %.
        scale = 1.0 + 0.25 * _window(z, start, end, ramp)
        target = np.column_stack([x * scale, y * scale, z])
        target_name = "expand"
    return Scene(name, rest, faces, (target,), (target_name,),
                 _max_volume(rest, faces, name, coarse))


def _scene_bending_cylinder(name: str, coarse: bool) -> Scene:
    radius, height = 20 * MM, 80 * MM
    rest, faces, _ = _cylinder(name, coarse, radius, height)
    # Name = the side the cylinder bends towards; its opposite side is convex (inflated).
    directions = {"bend-left": 0.0, "bend-right": math.pi, "bend-backward": 0.5 * math.pi,
                  "bend-forward": 1.5 * math.pi}
    targets = tuple(_bent_cylinder(rest, radius, height, d, math.radians(35)) for d in directions.values())
    return Scene(name, rest, faces, targets, tuple(directions),
                 _max_volume(rest, faces, name, coarse))


def _scene_cube(name: str, coarse: bool) -> Scene:
    side = 40 * MM
    n = _n_for_count(_target_count(name, coarse))
    unit, faces = _cube_grid(n)
    rest = np.column_stack([0.5 * side * unit[:, 0], 0.5 * side * unit[:, 1], 0.5 * side * (unit[:, 2] + 1)])
    x, y, z = rest.T
    # Linear twist: 0 at the anchored bottom face, 10 degrees at the top.
    angle = math.radians(10) * z / side
    if name == "twist-expand-cube":
        # Lateral expansion peaking at 5 % mid-height and vanishing at the bottom and top.
        scale = 1.0 + 0.05 * 4.0 * (z / side) * (1.0 - z / side)
        target_name = "twist-expand"
    else:
        scale = np.ones_like(z)
        target_name = "twist"
    target = np.column_stack([scale * (x * np.cos(angle) - y * np.sin(angle)),
                              scale * (x * np.sin(angle) + y * np.cos(angle)), z])
    return Scene(name, rest, faces, (target,), (target_name,),
                 _max_volume(rest, faces, name, coarse))


def _scene_gripper(name: str, coarse: bool) -> Scene:
    """A C-shaped two-finger gripper in the x-z plane; the target closes the fingertips."""
    centre_radius, tube_radius = 28 * MM, 11 * MM
    rest_angle, closed_angle = math.radians(240), math.radians(285)
    length = rest_angle * centre_radius
    tube = _tube_for_count(tube_radius, length, _target_count(name, coarse))
    u = tube_radius * tube.rho * np.cos(tube.theta)  # radially outward from the arc centre
    v = tube_radius * tube.rho * np.sin(tube.theta)
    # Inner side lengthens by 3 %, the rest by more: the tube curls and gains volume.
    closed_radius = tube_radius + 1.03 * rest_angle * (centre_radius - tube_radius) / closed_angle

    def embed(arc: float, radius: float) -> NDArray[np.float64]:
        phi = arc * (tube.s - 0.5)
        r = radius + u
        return np.column_stack([r * np.sin(phi), v, r * np.cos(phi)])

    # theta runs clockwise about +s in this embedding, so the faces are flipped to point outward.
    faces = tube.faces[:, [0, 2, 1]]
    rest = embed(rest_angle, centre_radius)
    target = embed(closed_angle, closed_radius)
    target[:, 2] += centre_radius - closed_radius  # the palm (middle section) stays put
    return Scene(name, rest, faces, (target,), ("grip",),
                 _max_volume(rest, faces, name, coarse))


def _scene_heart(name: str, coarse: bool) -> Scene:
    """An egg-like heart with two top lobes; the halves x < 0 and x > 0 beat in turn."""
    n = _n_for_count(_target_count(name, coarse))
    n += n % 2  # even n puts a ring of grid vertices on x = 0, which both targets keep fixed
    unit, faces = _sphere_grid(n)
    x, y, z = unit.T
    taper = 0.75 + 0.25 * z  # narrower towards the apex
    notch = 1.0 - 0.22 * np.exp(-(x / 0.3) ** 2) * np.clip(z, 0.0, None) ** 2
    rest = np.column_stack([30 * MM * x * taper, 24 * MM * y * taper, 35 * MM * z * notch])
    centre = rest.mean(axis=0)
    width = 10 * MM
    targets = []
    for sign in (-1.0, 1.0):
        # Half sign*x > 0 expands by up to 10 % while the other keeps its size; tanh^2 makes the
        # seam smooth (C1) and keeps the ring x = 0 where it is. (Until 2026-12-24 the other half
        # contracted by as much: no chamber, whose pressure is never below the atmosphere, can
        # shrink a half, and every design missed by those 3 mm, 3.4e-2 of the diagonal.)
        factor = 1.0 + 0.10 * np.tanh(np.maximum(sign * rest[:, 0], 0.0) / width) ** 2
        targets.append(centre + (rest - centre) * factor[:, None])
    return Scene(name, rest, faces, tuple(targets), ("beat-left", "beat-right"),
                 _max_volume(rest, faces, name, coarse))


def _scene_breathing(name: str, coarse: bool) -> Scene:
    """A frog-like ellipsoid whose throat (front, underneath) bulges outward."""
    n = _n_for_count(_target_count(name, coarse))
    unit, faces = _sphere_grid(n)
    axes = np.array([48.0, 30.0, 26.0]) * MM
    rest = unit * axes
    normal = rest / axes**2
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    throat_direction = np.array([0.7, 0.0, -0.7])
    throat_direction /= np.linalg.norm(throat_direction)
    # The surface point of the ellipsoid in that direction.
    throat = throat_direction / math.sqrt(float(np.sum((throat_direction / axes) ** 2)))
    support, amplitude = 16 * MM, 7 * MM
    d = np.linalg.norm(rest - throat, axis=1) / support
    # Compactly supported C2 bump: the body beyond `support` is exactly fixed (anchored).
    bump = np.where(d < 1.0, (1.0 - np.minimum(d, 1.0) ** 2) ** 3, 0.0)
    target = rest + amplitude * bump[:, None] * normal
    return Scene(name, rest, faces, (target,), ("breathe",),
                 _max_volume(rest, faces, name, coarse))


_BUILDERS: dict[str, Callable[[str, bool], Scene]] = {
    "cylinder-stretch": _scene_cylinder,
    "cylinder-bend": _scene_cylinder,
    "cylinder-expand": _scene_cylinder,
    "twist-cube": _scene_cube,
    "twist-expand-cube": _scene_cube,
    "bending-cylinder": _scene_bending_cylinder,
    "gripper": _scene_gripper,
    "heart": _scene_heart,
    "breathing": _scene_breathing,
}


def write_scene_surfaces(scene: Scene, directory: str | os.PathLike[str]) -> tuple[Path, list[Path]]:
    """Write ``rest.obj`` and one ``target_<name>.obj`` per target into ``directory`` (mm), as a
    user gives them to ``pneu design``; returns ``(rest path, target paths)``. Make the
    directory atomic with :func:`pneu_ros.atomic.atomic_directory` where that matters."""
    from ..mesh import write_surface

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    rest = d / "rest.obj"
    write_surface(rest, scene.rest_vertices, scene.faces, units="mm")
    targets = []
    for name, target in zip(scene.target_names, scene.targets, strict=True):
        targets.append(d / f"target_{name}.obj")
        write_surface(targets[-1], target, scene.faces, units="mm")
    return rest, targets


def make_scene(name: str, coarse: bool = False) -> Scene:
    """Build the scene ``name`` (one of :data:`SCENE_NAMES`) in metres.

    ``coarse`` gives about a fifth of the paper's boundary vertex count, for fast tests.
    """
    if name not in _BUILDERS:
        raise InputError(f"scene {name!r}: unknown; choose one of {', '.join(SCENE_NAMES)}")
    return _BUILDERS[name](name, coarse)
