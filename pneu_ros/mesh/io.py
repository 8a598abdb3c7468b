"""Reading and writing surface and tet meshes (trimesh for surfaces, meshio for volumes).

Files are in ``units`` (millimetres by default); arrays in memory are in metres. Vertex
order is preserved on read (no merging or reordering), except for STL, which stores
separate float32 corners per triangle: it is welded by exact position, vertices numbered in
order of first appearance. Use OBJ, PLY, MSH or VTU when vertex order matters (targets).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_path
from ..errors import InputError
from ..units import length_scale
from .tetmesh import TetMesh, signed_tet_volumes

if TYPE_CHECKING:
    import meshio  # imported by the functions that use it; no py.typed, so Any to mypy

SURFACE_SUFFIXES = (".obj", ".stl", ".ply", ".msh", ".vtu")
TET_SUFFIXES = (".msh", ".vtu")


def _suffix(path: Path, allowed: tuple[str, ...]) -> str:
    suffix = path.suffix.lower()
    if suffix not in allowed:
        raise InputError(f"{path}: unsupported file type {suffix or '(none)'!r}; expected one of {', '.join(allowed)}")
    return suffix


def _check_readable(path: Path) -> None:
    """Refuse a path that is not a file, or a file over :data:`~pneu_ros.config.MAX_MESH_BYTES`,
    before any reader sees it."""
    from ..config import MAX_MESH_BYTES

    if not path.is_file():
        raise InputError(f"{path}: {'is a directory, not a mesh file' if path.is_dir() else 'no such file'}")
    if path.stat().st_size > MAX_MESH_BYTES:
        raise InputError(f"{path}: larger than {MAX_MESH_BYTES // 2**20} MiB, the limit on a mesh file")


def read_surface(path: str | os.PathLike[str], units: str = "mm") -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Read a triangle surface: ``(V (n, 3) float64 m, F (f, 3) int64)``.

    OBJ, STL and PLY through trimesh (``process=False`` keeps the file's vertex order);
    MSH and VTU through meshio (their triangle cells).
    """
    p = Path(path)
    scale = length_scale(units)
    suffix = _suffix(p, SURFACE_SUFFIXES)
    _check_readable(p)
    if suffix in (".msh", ".vtu"):
        mesh = _meshio_read(p)
        triangles = [c.data for c in mesh.cells if c.type == "triangle"]
        if not triangles:
            raise InputError(f"{p}: contains no triangle cells")
        vertices = np.asarray(mesh.points, dtype=np.float64)[:, :3]
        faces = np.vstack(triangles).astype(np.int64)
        used = np.unique(faces)
        if len(used) != len(vertices):
            remap = np.full(len(vertices), -1, dtype=np.int64)
            remap[used] = np.arange(len(used))
            vertices, faces = vertices[used], remap[faces]
    else:
        import trimesh

        try:
            # load_mesh is what load(force="mesh") calls, typed as returning a Trimesh.
            loaded = trimesh.load_mesh(str(p), process=False)
        except Exception as exc:  # trimesh raises many types on malformed files
            raise InputError(f"{p}: cannot read ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
        vertices = np.asarray(loaded.vertices, dtype=np.float64)
        faces = np.asarray(loaded.faces, dtype=np.int64)
        if suffix == ".stl" and len(vertices):
            unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
            order = np.argsort(np.unique(inverse.ravel(), return_index=True)[1])
            rank = np.empty_like(order)
            rank[order] = np.arange(len(order))
            vertices, faces = unique[order], rank[inverse.ravel()][faces]
    if len(faces) == 0:
        raise InputError(f"{p}: contains no triangles")
    return vertices * scale, faces


def write_surface(path: str | os.PathLike[str], vertices: NDArray[np.float64], faces: NDArray[np.int64],
                  units: str = "mm") -> None:
    """Write a triangle surface (``vertices (n, 3)`` m) atomically in ``units``."""
    p = Path(path)
    suffix = _suffix(p, SURFACE_SUFFIXES)
    scaled = np.asarray(vertices, dtype=np.float64) / length_scale(units)
    faces = np.asarray(faces, dtype=np.int64)
    with atomic_path(p) as tmp:
        if suffix in (".msh", ".vtu"):
            import meshio

            meshio.write(str(tmp), meshio.Mesh(scaled, [("triangle", faces)]),
                         **({"file_format": "gmsh22", "binary": False} if suffix == ".msh" else {}))
        elif suffix == ".obj":
            # Written by hand so that float precision round-trips exactly (repr).
            lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in scaled.tolist()]
            lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces.tolist()]
            tmp.write_text("\n".join(lines) + "\n")
        else:
            import trimesh

            trimesh.Trimesh(scaled, faces, process=False).export(str(tmp))


def read_tet_mesh(path: str | os.PathLike[str], units: str = "mm") -> TetMesh:
    """Read a tet mesh from MSH or VTU (meshio); region from cell data ``region`` if present."""
    p = Path(path)
    scale = length_scale(units)
    _suffix(p, TET_SUFFIXES)
    _check_readable(p)
    mesh = _meshio_read(p)
    blocks = [k for k, c in enumerate(mesh.cells) if c.type == "tetra"]
    if not blocks:
        raise InputError(f"{p}: contains no tetra cells")
    tets = np.vstack([mesh.cells[k].data for k in blocks]).astype(np.int64)
    region = np.zeros(len(tets), dtype=np.int64)
    for key in ("region", "gmsh:physical"):
        if key in mesh.cell_data:
            region = np.concatenate([np.asarray(mesh.cell_data[key][k]).reshape(-1) for k in blocks]).astype(np.int64)
            break
    vertices = np.asarray(mesh.points, dtype=np.float64)[:, :3] * scale
    det = signed_tet_volumes(vertices, tets)
    if np.any(det == 0):
        raise InputError(f"{p}: {int(np.sum(det == 0))} degenerate (zero-volume) tets")
    tets[det < 0] = tets[det < 0][:, [0, 2, 1, 3]]
    return TetMesh(vertices, tets, region)


def write_tet_mesh(path: str | os.PathLike[str], mesh: TetMesh,
                   cell_data: Mapping[str, NDArray] | None = None,
                   point_data: Mapping[str, NDArray] | None = None,
                   units: str = "mm") -> None:
    """Write a tet mesh (VTU or MSH) atomically, with ``region`` and any extra per-tet data."""
    import meshio

    p = Path(path)
    suffix = _suffix(p, TET_SUFFIXES)
    cells_data: dict[str, list[NDArray]] = {"region": [np.asarray(mesh.region)]}
    for name, values in (cell_data or {}).items():
        values = np.asarray(values)
        if len(values) != mesh.n_tets:
            raise InputError(f"cell_data[{name!r}]: len = {len(values)}, but the mesh has {mesh.n_tets} tets")
        cells_data[name] = [values]
    points_data = {}
    for name, values in (point_data or {}).items():
        values = np.asarray(values)
        if len(values) != mesh.n_vertices:
            raise InputError(f"point_data[{name!r}]: len = {len(values)}, but the mesh has {mesh.n_vertices} vertices")
        points_data[name] = values
    if suffix == ".msh":
        # Gmsh keeps the region as the physical tag; meshio only reads extra cell data back
        # from binary gmsh22 files.
        region = cells_data.pop("region")
        cells_data["gmsh:physical"] = [region[0].astype(np.int32)]
        cells_data["gmsh:geometrical"] = [region[0].astype(np.int32)]
    out = meshio.Mesh(np.asarray(mesh.vertices) / length_scale(units), [("tetra", np.asarray(mesh.tets))],
                      cell_data=cells_data, point_data=points_data)
    with atomic_path(p) as tmp:
        if suffix == ".msh":
            meshio.write(str(tmp), out, file_format="gmsh22", binary=True)
        else:
            meshio.write(str(tmp), out)


def _meshio_read(p: Path) -> meshio.Mesh:
    import contextlib
    import io

    import meshio

    _check_readable(p)
    # meshio prints its own message and calls sys.exit(1) on some malformed files.
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured), contextlib.redirect_stdout(captured):
            return meshio.read(str(p))
    except SystemExit:
        detail = " ".join(captured.getvalue().split()) or "malformed file"
        raise InputError(f"{p}: cannot read ({detail})") from None
    except Exception as exc:  # meshio raises ReadError and assorted parser errors
        raise InputError(f"{p}: cannot read ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
