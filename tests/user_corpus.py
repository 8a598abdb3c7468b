"""A corpus of user-like input surfaces, made by code (issue 15): what modellers and scanners give.

None of these shapes is a built-in scene, and the pipeline was not tuned on them. Each
:class:`CorpusShape` is written to OBJ files the way a user would hand them to ``pneu design``
(millimetres unless ``units`` says otherwise; seam duplicates and quads left in), with one or
more targets: smooth bulges along the surface normal, one-sided bends, twist plus expansion.

Organic bodies are iso-surfaces of smooth signed-distance fields, contoured by marching cubes
(PyMCubes), so they carry its uneven, sliver-prone triangles, as scans do. A bulge moves the
surface along the field's gradient (a smooth normal), by ``amplitude * exp(-|x - c|^2 / 2σ^2)``.

``tests/design/test_user_corpus.py`` runs a fast subset; ``benchmarks/bench_user_meshes.py`` designs
every shape and prints the table of benchmarks/README.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

Field = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclasses.dataclass(frozen=True)
class CorpusShape:
    """One input: ``rest (n, 3)`` and K ``targets``, in the file's ``units``; ``faces (f, k)``.

    ``faces`` may hold quads (k = 4) for a file that stores them. ``kind`` names what makes the
    shape hard, for the table.
    """

    name: str
    kind: str
    rest: NDArray[np.float64]
    faces: NDArray[np.int64]
    targets: tuple[NDArray[np.float64], ...]
    target_names: tuple[str, ...]
    units: str = "mm"

    def write(self, directory: str | Path) -> tuple[Path, list[Path]]:
        """Write ``rest.obj`` and ``target_<name>.obj`` into ``directory`` (as given: no welding)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)

        def obj(path: Path, vertices: NDArray[np.float64]) -> Path:
            lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
            lines += ["f " + " ".join(str(i + 1) for i in face) for face in self.faces.tolist()]
            path.write_text("\n".join(lines) + "\n")
            return path

        rest = obj(directory / "rest.obj", self.rest)
        targets = [obj(directory / f"target_{name}.obj", t)
                   for name, t in zip(self.target_names, self.targets, strict=True)]
        return rest, targets


# --- signed-distance building blocks (millimetres) --------------------------------------------

def _capsule(a: tuple[float, ...], b: tuple[float, ...], radius: float) -> Field:
    start, end = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    axis = end - start

    def distance(p: NDArray[np.float64]) -> NDArray[np.float64]:
        t = np.clip(((p - start) @ axis) / (axis @ axis), 0.0, 1.0)
        return np.linalg.norm(p - (start + t[:, None] * axis), axis=1) - radius
    return distance


def _ellipsoid(centre: tuple[float, ...], radii: tuple[float, ...]) -> Field:
    c, r = np.asarray(centre, dtype=float), np.asarray(radii, dtype=float)

    def distance(p: NDArray[np.float64]) -> NDArray[np.float64]:
        # A first-order distance (exact on the surface's zero set, smooth everywhere).
        q = (p - c) / r
        norm = np.linalg.norm(q, axis=1)
        return (norm - 1.0) * norm / np.maximum(np.linalg.norm(q / r, axis=1), 1e-12)
    return distance


def _torus(major: float, minor: float) -> Field:
    def distance(p: NDArray[np.float64]) -> NDArray[np.float64]:
        ring = np.hypot(p[:, 0], p[:, 1]) - major
        return np.hypot(ring, p[:, 2]) - minor
    return distance


def _smooth_union(parts: list[Field], blend: float) -> Field:
    def distance(p: NDArray[np.float64]) -> NDArray[np.float64]:
        d = parts[0](p)
        for part in parts[1:]:
            other = part(p)
            h = np.clip(0.5 + 0.5 * (other - d) / blend, 0.0, 1.0)
            d = other * (1 - h) + d * h - blend * h * (1 - h)
        return d
    return distance


def _contour(field: Field, spacing: float, raw: bool = False) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Marching-cubes surface of ``field < 0`` on a grid of ``spacing`` mm, outward oriented.

    ``raw`` keeps marching cubes' own output: where the iso-surface passes through a grid
    point it writes triangles with a repeated vertex, as some scanners' exports have them."""
    import mcubes

    # Sample a box that surely holds the shape: grow it until the field is positive on its faces.
    half = 20.0
    while True:
        axis = np.arange(-half, half + spacing, spacing)
        grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
        values = field(grid).reshape(len(axis), len(axis), len(axis))
        border = np.concatenate([values[[0, -1]].ravel(), values[:, [0, -1]].ravel(), values[:, :, [0, -1]].ravel()])
        if border.min() > spacing:
            break
        half *= 1.5
    vertices, faces = mcubes.marching_cubes(-values, 0.0)
    vertices = vertices * spacing + axis[0]
    faces = np.asarray(faces, dtype=np.int64)
    if raw:
        return vertices, faces if _signed_volume(vertices, faces) > 0 else faces[:, ::-1]
    unique, inverse = np.unique(vertices.round(9), axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    faces = faces[keep]
    if _signed_volume(unique, faces) < 0:
        faces = faces[:, ::-1]
    return unique, faces


def _signed_volume(v: NDArray[np.float64], f: NDArray[np.int64]) -> float:
    return float(np.einsum("fi,fi->", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])) / 6.0)


def _gradient(field: Field, p: NDArray[np.float64], step: float = 1e-4) -> NDArray[np.float64]:
    g = np.stack([(field(p + step * e) - field(p - step * e)) / (2 * step) for e in np.eye(3)], axis=1)
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def _bulge(vertices: NDArray[np.float64], normals: NDArray[np.float64], centre: tuple[float, ...],
           sigma: float, amplitude: float) -> NDArray[np.float64]:
    weight = np.exp(-np.sum((vertices - np.asarray(centre)) ** 2, axis=1) / (2 * sigma ** 2))
    return vertices + amplitude * weight[:, None] * normals


def _one_sided_bend(vertices: NDArray[np.float64], half_width: float, angle_deg: float) -> NDArray[np.float64]:
    """Bend a bar standing on z = 0 towards +x by ``angle_deg`` over its height, keeping the face
    x = +half_width at its length (so the bend gains volume, as inflation does)."""
    height = float(np.ptp(vertices[:, 2]))
    radius = height / np.radians(angle_deg)
    centre_x = half_width + radius
    distance = centre_x - vertices[:, 0]
    theta = (vertices[:, 2] - vertices[:, 2].min()) / radius
    out = vertices.copy()
    out[:, 0] = centre_x - distance * np.cos(theta)
    out[:, 2] = vertices[:, 2].min() + distance * np.sin(theta)
    return out


# --- the shapes ------------------------------------------------------------------------------

def _figure_field() -> Field:
    """A cartoon figure: body, head, two legs, two arms, a nose (about 92 x 36 x 113 mm)."""
    parts = [_capsule((0, 0, -15), (0, 0, 15), 18), _ellipsoid((0, 0, 40), (13, 13, 13))]
    parts += [_capsule(a, b, r) for a, b, r in [((12, 0, -20), (30, 0, -45), 7), ((-12, 0, -20), (-30, 0, -45), 7),
                                                ((15, 0, 15), (40, 5, 25), 6), ((-15, 0, 15), (-40, 5, 25), 6),
                                                ((0, -10, 42), (0, -16, 43), 3)]]
    return _smooth_union(parts, 5.0)


def _belly_bulge(field: Field, vertices: NDArray[np.float64], amplitude: float = 4.0) -> NDArray[np.float64]:
    return _bulge(vertices, _gradient(field, vertices), (0.0, -18.0, 0.0), 12.0, amplitude)


def figure(spacing: float = 1.5) -> CorpusShape:
    field = _figure_field()
    v, f = _contour(field, spacing, raw=True)
    return CorpusShape("figure", "organic body with limbs; collapsed triangles", v, f, (_belly_bulge(field, v),),
                       ("belly",))


def dense_figure() -> CorpusShape:
    field = _figure_field()
    v, f = _contour(field, 0.62)
    return CorpusShape("dense-figure", "50k-vertex surface", v, f, (_belly_bulge(field, v),), ("belly",))


def figure_in_metres() -> CorpusShape:
    shape = figure(2.0)
    return CorpusShape("figure-in-metres", "a model in metres", shape.rest * 1e-3, shape.faces,
                       tuple(t * 1e-3 for t in shape.targets), shape.target_names, units="m")


def _bulges(name: str, kind: str, field: Field, spacing: float, centres: list[tuple[float, ...]], sigma: float,
            amplitude: float, target_names: tuple[str, ...]) -> CorpusShape:
    """The field's contour with one target per bulge centre (mm)."""
    v, f = _contour(field, spacing)
    normals = _gradient(field, v)
    return CorpusShape(name, kind, v, f, tuple(_bulge(v, normals, c, sigma, amplitude) for c in centres),
                       target_names)


def figure_two_poses() -> CorpusShape:
    return _bulges("figure-two-poses", "two bulges, one each side", _figure_field(), 2.0,
                   [(0, -18, 0), (0, 18, 0)], 10.0, 3.5, ("front", "back"))


def eared_head() -> CorpusShape:
    field = _smooth_union([_ellipsoid((0, 0, 0), (24, 22, 26)),
                           _ellipsoid((-16, 0, 30), (7, 3, 14)), _ellipsoid((16, 0, 30), (7, 3, 14))], 3.0)
    v, f = _contour(field, 1.2)
    return CorpusShape("eared-head", "thin parts (ears 6 mm thick)", v, f,
                       (_bulge(v, _gradient(field, v), (0, -22, -5), 10.0, 3.5),), ("cheek",))


def _fish_field() -> Field:
    """A fish: a 90 x 24 x 36 mm body with a dorsal and a tail fin 4-5 mm thick."""
    return _smooth_union([_ellipsoid((0, 0, 0), (45, 12, 18)), _ellipsoid((-5, 0, 20), (16, 2.2, 9)),
                          _ellipsoid((-48, 0, 0), (8, 2.0, 14))], 3.0)


def fish() -> CorpusShape:
    field = _fish_field()
    v, f = _contour(field, 1.2)
    return CorpusShape("fish", "thin fins (4-5 mm thick)", v, f,
                       (_bulge(v, _gradient(field, v), (10, -12, 0), 12.0, 3.0),), ("flank",))


def ring() -> CorpusShape:
    field = _torus(32.0, 13.0)
    v, f = _contour(field, 1.4)
    return CorpusShape("ring", "genus 1", v, f, (_bulge(v, _gradient(field, v), (32, 0, 13), 12.0, 4.0),), ("top",))


def starfish() -> CorpusShape:
    """An icosphere pulled into five arms: long, stretched triangles along the arms."""
    import trimesh

    sphere = trimesh.creation.icosphere(4, 1.0)
    u = np.asarray(sphere.vertices)
    azimuth = np.arctan2(u[:, 1], u[:, 0])
    arms = np.cos(5 * azimuth / 2) ** 8 * (1 - u[:, 2] ** 2)
    radial = 20.0 + 35.0 * arms
    v = u * np.column_stack([radial, radial, np.full(len(u), 14.0)])
    faces = np.asarray(sphere.faces, dtype=np.int64)
    normals = np.asarray(trimesh.Trimesh(v, faces, process=False).vertex_normals)
    return CorpusShape("starfish", "long, stretched triangles", v, faces,
                       (_bulge(v, normals, (0, 0, 14), 14.0, 4.0),), ("hump",))


def _box_grid(size: tuple[float, float, float], cells: tuple[int, int, int], quads: bool = False
              ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A closed box standing on z = 0, its faces gridded ``cells`` along x, y, z (shared corners)."""
    nx, ny, nz = cells
    xs, ys, zs = (np.linspace(-size[0] / 2, size[0] / 2, nx + 1), np.linspace(-size[1] / 2, size[1] / 2, ny + 1),
                  np.linspace(0.0, size[2], nz + 1))
    grid = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    on_surface = ((np.isin(grid[:, 0], xs[[0, -1]])) | (np.isin(grid[:, 1], ys[[0, -1]]))
                  | (np.isin(grid[:, 2], zs[[0, -1]])))
    points = grid[on_surface]
    index = -np.ones(len(grid), dtype=np.int64)
    index[on_surface] = np.arange(int(on_surface.sum()))
    index = index.reshape(nx + 1, ny + 1, nz + 1)
    faces: list[list[int]] = []

    def panel(ids: NDArray[np.int64], flip: bool) -> None:
        for i in range(ids.shape[0] - 1):
            for j in range(ids.shape[1] - 1):
                a, b, c, d = ids[i, j], ids[i + 1, j], ids[i + 1, j + 1], ids[i, j + 1]
                quad = [a, d, c, b] if flip else [a, b, c, d]
                faces.append(quad)

    for ids, flip in ((index[0], False), (index[-1], True), (index[:, 0], True), (index[:, -1], False),
                      (index[:, :, 0], False), (index[:, :, -1], True)):
        panel(ids, flip)
    quad_faces = np.asarray(faces, dtype=np.int64)
    if _signed_volume(points, quad_faces[:, :3]) < 0:
        quad_faces = quad_faces[:, ::-1]
    if quads:
        return points, quad_faces
    return points, np.vstack([quad_faces[:, [0, 1, 2]], quad_faces[:, [0, 2, 3]]])


def bent_box() -> CorpusShape:
    v, f = _box_grid((30.0, 30.0, 60.0), (10, 10, 20))
    return CorpusShape("bent-box", "a plain box, bent 20 degrees", v, f, (_one_sided_bend(v, 15.0, 20.0),), ("bend",))


def skinny_bar() -> CorpusShape:
    v, f = _box_grid((24.0, 24.0, 80.0), (2, 2, 60))
    return CorpusShape("skinny-bar", "long skinny triangles (aspect 15)", v, f, (_one_sided_bend(v, 12.0, 25.0),),
                       ("bend",))


def quad_bar() -> CorpusShape:
    """A bar saved as quads, twisted by 15 degrees while it expands by 12 % across."""
    v, f = _box_grid((26.0, 26.0, 60.0), (8, 8, 18), quads=True)
    s = v[:, 2] / 60.0
    angle = np.radians(15.0) * s
    grow = 1.0 + 0.12 * np.sin(np.pi * s)
    x, y = v[:, 0] * grow, v[:, 1] * grow
    twisted = np.column_stack([x * np.cos(angle) - y * np.sin(angle), x * np.sin(angle) + y * np.cos(angle), v[:, 2]])
    return CorpusShape("quad-bar", "quads; twist plus expansion", v, f, (twisted,), ("twist-expand",))


def seamed_ball() -> CorpusShape:
    """A UV sphere as a modeller exports it: the seam meridian and both poles stored twice or more."""
    n_lat, n_lon, radius = 24, 48, 30.0
    lat = np.linspace(0, np.pi, n_lat + 1)
    lon = np.linspace(0, 2 * np.pi, n_lon + 1)  # lon = 2 pi repeats lon = 0: the seam
    theta, phi = np.meshgrid(lat, lon, indexing="ij")
    unit = np.column_stack([(np.sin(theta) * np.cos(phi)).ravel(), (np.sin(theta) * np.sin(phi)).ravel(),
                            np.cos(theta).ravel()])
    unit[np.abs(unit) < 1e-15] = 0.0
    v = radius * unit
    ids = np.arange(len(v)).reshape(n_lat + 1, n_lon + 1)
    faces = []
    for i in range(n_lat):
        for j in range(n_lon):
            a, b, c, d = ids[i, j], ids[i + 1, j], ids[i + 1, j + 1], ids[i, j + 1]
            if i > 0:
                faces.append([a, b, d])
            if i < n_lat - 1:
                faces.append([b, c, d])
    f = np.asarray(faces, dtype=np.int64)
    if _signed_volume(v, f) < 0:
        f = f[:, ::-1]
    return CorpusShape("seamed-ball", "seam and pole duplicates", v, f,
                       (_bulge(v, unit, (0, -30, 0), 12.0, 4.0),), ("bulge",))


# --- several poses per shape: what a user who drives a sequence hands over ---------------------

def _mirror_x(vertices: NDArray[np.float64]) -> NDArray[np.float64]:
    return vertices * np.array([-1.0, 1.0, 1.0])


def bar_two_bends() -> CorpusShape:
    """A bar that bends either way: two one-sided bends of 20 degrees, mirror images."""
    v, f = _box_grid((26.0, 26.0, 70.0), (8, 8, 20))
    return CorpusShape("bar-two-bends", "two poses: bends to either side", v, f,
                       (_one_sided_bend(v, 13.0, 20.0), _mirror_x(_one_sided_bend(_mirror_x(v), 13.0, 20.0))),
                       ("bend-right", "bend-left"))


def fish_two_flanks() -> CorpusShape:
    """The fish with a bulge on either flank: two chambers in a 24 mm thin body."""
    return _bulges("fish-two-flanks", "two poses, one each flank of a thin body", _fish_field(), 1.3,
                   [(10, -12, 0), (10, 12, 0)], 12.0, 5.0, ("flank-left", "flank-right"))


def ring_three_bulges() -> CorpusShape:
    """The ring with three poses, a bulge on its top at 0, 120 and 240 degrees."""
    centres = [(32 * np.cos(a), 32 * np.sin(a), 13.0) for a in np.radians([0.0, 120.0, 240.0])]
    return _bulges("ring-three-bulges", "three poses on a genus-1 shape", _torus(32.0, 13.0), 2.0, centres, 11.0, 5.0,
                   ("at-0", "at-120", "at-240"))


def starfish_two_arms() -> CorpusShape:
    """The starfish with two poses: the top of one arm or of another bulges up."""
    shape = starfish()
    v = shape.rest
    import trimesh

    normals = np.asarray(trimesh.Trimesh(v, shape.faces, process=False).vertex_normals)
    arms = np.radians([0.0, 144.0])
    targets = tuple(_bulge(v, normals, (30 * np.cos(a), 30 * np.sin(a), 8), 9.0, 5.0) for a in arms)
    return CorpusShape("starfish-two-arms", "two poses on long, stretched triangles", v, shape.faces, targets,
                       ("arm-0", "arm-2"))


SHAPES: dict[str, Callable[[], CorpusShape]] = {
    "figure": figure, "figure-two-poses": figure_two_poses, "dense-figure": dense_figure,
    "figure-in-metres": figure_in_metres, "eared-head": eared_head, "fish": fish, "ring": ring,
    "starfish": starfish, "bent-box": bent_box, "skinny-bar": skinny_bar, "quad-bar": quad_bar,
    "seamed-ball": seamed_ball, "bar-two-bends": bar_two_bends, "fish-two-flanks": fish_two_flanks,
    "ring-three-bulges": ring_three_bulges, "starfish-two-arms": starfish_two_arms,
}
