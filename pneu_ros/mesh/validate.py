"""Checks on closed triangle surfaces before they reach TetGen.

Every check raises :class:`~pneu_ros.errors.InputError` with a one-line message naming the
surface (``name``, usually its file) and what is wrong.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
import threading
from collections.abc import Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

# Relative to the bounding-box diagonal: a face whose area is below (tol * diag)^2 is degenerate.
DEGENERATE_AREA_TOL = 1e-12


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level writes to fd 1 (TetGen prints progress there even with ``Q``)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


# TetGen writes ``tetgen-tmpfile_skipped.{node,face}`` (and, on some errors, other
# ``tetgen-tmpfile*`` files) into the current working directory; it has no switch to send
# them elsewhere. Every TetGen call therefore runs with the cwd switched to a private
# temporary directory. The cwd is process-wide, so the switch is serialized by this lock
# (re-entrant, so nested helpers may take it too).
_TETGEN_CWD_LOCK = threading.RLock()


@contextlib.contextmanager
def tetgen_workdir() -> Iterator[str]:
    """Run the body with the cwd in a fresh temporary directory, removed afterwards.

    Nothing TetGen writes reaches the caller's cwd. The previous cwd is restored through a
    directory file descriptor, so this works even when it is not reachable by path. Code
    inside must not rely on relative paths (other threads' relative paths are also affected
    while the lock is held, which is why only TetGen calls go inside).
    """
    with _TETGEN_CWD_LOCK:
        try:
            previous = os.open(".", os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        except OSError:
            # No usable cwd (deleted, or not readable): TetGen's writes there fail harmlessly,
            # and without a way back the cwd must not be changed.
            yield os.getcwd() if os.path.isdir(".") else ""
            return
        scratch = tempfile.mkdtemp(prefix="pneu-tetgen-")
        try:
            os.chdir(scratch)
            yield scratch
        finally:
            os.fchdir(previous)
            os.close(previous)
            shutil.rmtree(scratch, ignore_errors=True)


def validate_surface(vertices: NDArray[np.float64], faces: NDArray[np.int64], name: str) -> None:
    """Check that a triangle surface is finite, closed, manifold and consistently oriented.

    Args:
        vertices: ``(n, 3) float64``.
        faces: ``(f, 3) int``.
        name: what to call the surface in the error message (a file name or role).

    Raises:
        InputError: naming ``name`` and the first problem found.
    """
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
        raise InputError(f"{name}: expected at least 4 vertices of shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 4:
        raise InputError(f"{name}: expected at least 4 triangles of shape (f, 3), got {f.shape}")
    if not np.all(np.isfinite(v)):
        raise InputError(f"{name}: {int(np.sum(~np.isfinite(v).all(axis=1)))} vertices are not finite")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(f"{name}: face indices must lie in [0, {len(v)}), got [{f.min()}, {f.max()}]")
    if np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])):
        raise InputError(f"{name}: has faces with a repeated vertex")
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    area2 = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    n_degenerate = int(np.sum(area2 <= 2 * (DEGENERATE_AREA_TOL * diag) ** 2))
    if n_degenerate:
        raise InputError(f"{name}: {n_degenerate} degenerate (zero-area) faces")
    n = len(v)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]).astype(np.int64)
    key = directed[:, 0] * n + directed[:, 1]
    directed_keys, directed_counts = np.unique(key, return_counts=True)
    undirected = np.sort(directed, axis=1)
    edge_keys, undirected_counts = np.unique(undirected[:, 0] * n + undirected[:, 1], return_counts=True)

    def near(edge_key: np.integer) -> str:
        # Where the first offending edge is: its midpoint in mm (surfaces are in m here).
        a, b = divmod(int(edge_key), n)
        x, y, z = (0.5e3 * (v[a] + v[b])).tolist()
        return f"one at ({x:.2f}, {y:.2f}, {z:.2f}) mm"

    is_open = undirected_counts == 1
    if is_open.any():
        raise InputError(f"{name}: not watertight ({int(is_open.sum())} boundary edges; "
                         f"{near(edge_keys[is_open][0])})")
    is_nonmanifold = undirected_counts > 2
    if is_nonmanifold.any():
        raise InputError(f"{name}: not manifold ({int(is_nonmanifold.sum())} edges shared by more than two faces; "
                         f"{near(edge_keys[is_nonmanifold][0])})")
    repeated = directed_counts > 1
    if repeated.any():
        raise InputError(f"{name}: inconsistently oriented faces "
                         f"({int(repeated.sum())} edges traversed twice in the same direction; "
                         f"{near(directed_keys[repeated][0])})")
    used = np.zeros(n, dtype=bool)
    used[f.ravel()] = True
    if not used.all():
        raise InputError(f"{name}: {int(np.sum(~used))} vertices are not used by any face")
    if signed_volume(v, f) <= 0:
        raise InputError(f"{name}: faces are oriented inward (negative enclosed volume)")


def triangle_areas(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """``(f,)`` triangle areas, m²."""
    tri = np.asarray(vertices, dtype=np.float64)[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def signed_volume(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> float:
    """Signed enclosed volume (units^3); positive when the faces point outward."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    return float(np.einsum("fi,fi->", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])) / 6.0)


def winding_number(points: NDArray[np.float64], vertices: NDArray[np.float64],
                   faces: NDArray[np.int64], chunk: int = 2_000_000) -> NDArray[np.float64]:
    """Generalized winding number ``(k,)`` of ``points (k, 3)`` w.r.t. a closed surface.

    About 1 inside and 0 outside for an outward-oriented surface (van Oosterom-Strackee
    solid angles, summed over faces in chunks to bound memory).
    """
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    out = np.zeros(len(p))
    step = max(1, chunk // max(1, len(tri)))
    for start in range(0, len(p), step):
        a = tri[None, :, 0, :] - p[start:start + step, None, :]
        b = tri[None, :, 1, :] - p[start:start + step, None, :]
        c = tri[None, :, 2, :] - p[start:start + step, None, :]
        la, lb, lc = (np.linalg.norm(a, axis=2), np.linalg.norm(b, axis=2), np.linalg.norm(c, axis=2))
        numerator = np.einsum("kfi,kfi->kf", a, np.cross(b, c))
        denominator = (la * lb * lc + np.einsum("kfi,kfi->kf", a, b) * lc
                       + np.einsum("kfi,kfi->kf", b, c) * la + np.einsum("kfi,kfi->kf", c, a) * lb)
        out[start:start + step] = np.sum(np.arctan2(numerator, denominator), axis=1) / (2 * np.pi)
    return out


def point_surface_distance(points: NDArray[np.float64], vertices: NDArray[np.float64],
                           faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """Exact distance ``(k,)`` m from each point to the nearest point of the triangle surface."""
    import igl

    sq, _, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(points, dtype=np.float64),
                                               np.ascontiguousarray(vertices, dtype=np.float64),
                                               np.ascontiguousarray(faces, dtype=np.int64))
    return np.sqrt(np.maximum(sq, 0.0))


def check_no_self_intersection(vertices: NDArray[np.float64], faces: NDArray[np.int64], name: str) -> None:
    """Raise InputError if the triangles intersect each other (TetGen's exact ``-d`` check).

    TetGen can abort the whole process on degenerate contacts, so the check runs in a
    forked child and its exit status is read back.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int32)
    sys.stdout.flush()
    sys.stderr.flush()
    scratch = tempfile.mkdtemp(prefix="pneu-tetgen-")
    try:
        pid = os.fork()
        if pid == 0:  # child: never returns
            code = 4
            try:
                code = _tetgen_intersection_code(v, f, scratch)
            finally:
                os._exit(code)
        _, status = os.waitpid(pid, 0)
        where = _skipped_facet_location(scratch)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    if os.WIFSIGNALED(status):
        raise InputError(f"{name}: TetGen aborted while checking for self-intersections "
                         "(touching or degenerate triangles)")
    code = os.WEXITSTATUS(status)
    if code == 3:
        raise InputError(f"{name}: the surface intersects itself{where}")
    if code != 0:
        raise InputError(f"{name}: TetGen cannot check the surface for self-intersections")


def _skipped_facet_location(scratch: str) -> str:
    """``" (N triangles, one at (x, y, z) mm)"`` from the facets TetGen skipped as intersecting.

    TetGen writes them to ``tetgen-tmpfile_skipped.{node,face}`` in its cwd (coordinates in
    the units it was given, m here); empty when it wrote none or they cannot be read.
    """
    try:
        with open(os.path.join(scratch, "tetgen-tmpfile_skipped.node")) as node_file:
            node_lines = [line.split() for line in node_file if line.strip() and not line.startswith("#")]
        with open(os.path.join(scratch, "tetgen-tmpfile_skipped.face")) as face_file:
            face_lines = [line.split() for line in face_file if line.strip() and not line.startswith("#")]
        nodes = {int(row[0]): np.array([float(c) for c in row[1:4]]) for row in node_lines[1:]}
        faces = [[int(c) for c in row[1:4]] for row in face_lines[1:]]
        x, y, z = (1e3 * np.mean([nodes[k] for k in faces[0]], axis=0)).tolist()
    except (OSError, ValueError, IndexError, KeyError):
        return ""
    return f" ({len(faces)} triangles involved; one at ({x:.2f}, {y:.2f}, {z:.2f}) mm)"


def _tetgen_intersection_code(vertices: NDArray[np.float64], faces: NDArray[np.int32], scratch: str) -> int:
    """0: no intersection; 3: intersection; 4: other failure. Runs in the forked child."""
    import faulthandler

    import tetgen

    faulthandler.disable()  # an abort here is an expected outcome, not a crash to report
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    # TetGen writes the skipped (intersecting) facets to tetgen-tmpfile_skipped.* in the cwd;
    # the child is alone in its process, so it can simply move to a scratch directory, which
    # the parent removes.
    os.chdir(scratch)
    generator = tetgen.TetGen(vertices, faces)
    # With -d TetGen only detects intersections and outputs no mesh, which the wrapper reports
    # as "Failed to tetrahedralize": that is the clean outcome.
    try:
        generator.tetrahedralize(switches="dQ")
    except RuntimeError as exc:
        message = " ".join(str(exc).split())
        if "intersect" in message.lower():
            return 3
        if message.startswith("Failed to tetrahedralize"):
            return 0
        return 4
    return 0


def validate_domain(outer: tuple[NDArray[np.float64], NDArray[np.int64]],
                    chambers: Sequence[tuple[NDArray[np.float64], NDArray[np.int64]]] = (),
                    outer_name: str = "surface",
                    chamber_names: Sequence[str] | None = None) -> None:
    """Full check of an outer surface with chamber surfaces inside it.

    Each surface must pass :func:`validate_surface`; the union must not intersect itself
    (so no chamber crosses the outer surface or another chamber); every chamber must lie
    inside the outer surface and outside every other chamber.
    """
    names = list(chamber_names) if chamber_names is not None else [f"chamber {k}" for k in range(len(chambers))]
    validate_surface(outer[0], outer[1], outer_name)
    for (v, f), name in zip(chambers, names, strict=True):
        validate_surface(v, f, name)
    check_no_self_intersection(outer[0], outer[1], outer_name)
    if not chambers:
        return
    for (v, f), name in zip(chambers, names, strict=True):
        check_no_self_intersection(v, f, name)
    all_v, all_f = _concatenate([outer, *chambers])
    try:
        check_no_self_intersection(all_v, all_f, "union")
    except InputError:
        raise InputError(f"{names[0] if len(names) == 1 else 'chambers'}: a chamber crosses the outer "
                         f"surface {outer_name} or another chamber") from None
    for k, ((v, _f), name) in enumerate(zip(chambers, names, strict=True)):
        if winding_number(v[:1], outer[0], outer[1])[0] < 0.5:
            raise InputError(f"{name}: the chamber lies outside the object {outer_name}")
        for j, (other, other_name) in enumerate(zip(chambers, names, strict=True)):
            if j != k and winding_number(v[:1], other[0], other[1])[0] > 0.5:
                raise InputError(f"{name}: the chamber lies inside {other_name}")


def _concatenate(surfaces: Sequence[tuple[NDArray[np.float64], NDArray[np.int64]]]
                 ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    vertices, faces, offset = [], [], 0
    for v, f in surfaces:
        vertices.append(np.asarray(v, dtype=np.float64))
        faces.append(np.asarray(f, dtype=np.int64) + offset)
        offset += len(v)
    return np.vstack(vertices), np.vstack(faces)
