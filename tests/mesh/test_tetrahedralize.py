"""TetGen meshing: the vertex-order contract, holes, regions, boundary-tet splitting."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.errors import InputError
from pneu_ros.mesh import (TetMesh, boundary_faces_of, cylinder_surface, signed_tet_volumes, sphere_surface,
                           split_all_boundary_tets, tetrahedralize)


def _sorted_faces(faces: np.ndarray) -> np.ndarray:
    f = np.sort(faces, axis=1)
    return f[np.lexsort(f.T[::-1])]


def test_outer_vertices_come_first_in_input_order_and_surface_is_kept() -> None:
    outer_v, outer_f = cylinder_surface(0.01, 0.03, 0.003)
    mesh = tetrahedralize(outer_v, outer_f, max_volume=2e-9)
    assert np.array_equal(mesh.vertices[: len(outer_v)], outer_v)
    assert np.array_equal(_sorted_faces(mesh.boundary_faces), _sorted_faces(outer_f))
    assert np.all(mesh.volumes > 0)
    # With the surface kept (-Y), tets touching it are sized by its triangles; away from it
    # TetGen honours the bound.
    interior = ~np.any(mesh.tets < len(outer_v), axis=1)
    assert np.mean(mesh.volumes[interior] <= 2e-9) > 0.99
    outer_volume = np.einsum("fi,fi->", outer_v[outer_f[:, 0]],
                             np.cross(outer_v[outer_f[:, 1]], outer_v[outer_f[:, 2]])) / 6
    assert mesh.volumes.sum() == pytest.approx(outer_volume, rel=1e-12)


def test_max_volume_controls_the_tet_count() -> None:
    outer_v, outer_f = sphere_surface(0.01, 2)
    coarse = tetrahedralize(outer_v, outer_f, max_volume=1e-7)  # surface edge ~2 mm
    fine = tetrahedralize(outer_v, outer_f, max_volume=1e-9)
    assert fine.n_tets > 3 * coarse.n_tets


def test_max_edge_length_bounds_the_interior_edges() -> None:
    outer_v, outer_f = sphere_surface(0.01, 2)
    coarse = tetrahedralize(outer_v, outer_f, max_edge_length=0.004)
    fine = tetrahedralize(outer_v, outer_f, max_edge_length=0.0015)
    assert fine.n_tets > 3 * coarse.n_tets
    interior = ~np.any(fine.tets < len(outer_v), axis=1)
    regular_volume = 0.0015**3 / (6 * np.sqrt(2))
    assert np.mean(fine.volumes[interior] <= regular_volume * (1 + 1e-9)) > 0.99
    with pytest.raises(InputError, match="max_edge_length"):
        tetrahedralize(outer_v, outer_f, max_edge_length=-1.0)


def test_hole_vertices_follow_outer_vertices_and_hole_is_empty() -> None:
    outer_v, outer_f = sphere_surface(0.01, 2)
    hole_v, hole_f = sphere_surface(0.004, 1, center=(0.001, 0.0, 0.0))
    mesh = tetrahedralize(outer_v, outer_f, holes=[(hole_v, hole_f)])
    n = len(outer_v)
    assert np.array_equal(mesh.vertices[:n], outer_v)
    assert np.array_equal(mesh.vertices[n: n + len(hole_v)], hole_v)
    components = mesh.boundary_components()
    assert len(components) == 2
    assert np.array_equal(_sorted_faces(components[1]), _sorted_faces(hole_f + n))
    volume = lambda v, f: np.einsum("fi,fi->", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])) / 6  # noqa: E731
    assert mesh.volumes.sum() == pytest.approx(volume(outer_v, outer_f) - volume(hole_v, hole_f), rel=1e-12)


def test_regions_get_their_attribute_and_exact_volume() -> None:
    outer_v, outer_f = sphere_surface(0.01, 2)
    inner_v, inner_f = sphere_surface(0.005, 1)
    mesh = tetrahedralize(outer_v, outer_f, regions=[(inner_v, inner_f, 7)])
    assert set(np.unique(mesh.region)) == {0, 7}
    inner_volume = np.einsum("fi,fi->", inner_v[inner_f[:, 0]],
                             np.cross(inner_v[inner_f[:, 1]], inner_v[inner_f[:, 2]])) / 6
    assert mesh.volumes[mesh.region == 7].sum() == pytest.approx(inner_volume, rel=1e-12)
    centroids = mesh.vertices[mesh.tets].mean(axis=1)
    assert np.all(np.linalg.norm(centroids[mesh.region == 7], axis=1) < 0.005)


def test_no_tet_keeps_all_four_vertices_on_the_boundary() -> None:
    # A coarse mesh without quality refinement has many all-boundary tets to split.
    outer_v, outer_f = sphere_surface(0.01, 1)
    raw = tetrahedralize(outer_v, outer_f, quality=False, split_boundary_tets=False)
    all_boundary = np.all(raw.tets < len(outer_v), axis=1)
    assert all_boundary.sum() > 0
    mesh = tetrahedralize(outer_v, outer_f, quality=False)
    assert not np.any(np.all(mesh.tets < len(outer_v), axis=1))
    assert mesh.n_tets == raw.n_tets + 3 * all_boundary.sum()
    assert np.all(mesh.volumes > 0)
    assert mesh.volumes.sum() == pytest.approx(raw.volumes.sum(), rel=1e-12)
    assert np.array_equal(mesh.vertices[: raw.n_vertices], raw.vertices)
    assert np.array_equal(_sorted_faces(mesh.boundary_faces), _sorted_faces(outer_f))


def test_split_all_boundary_tets_on_a_single_tet() -> None:
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    tets = np.array([[0, 1, 2, 3]])
    v, t, r = split_all_boundary_tets(vertices, tets, np.array([5]), 4)
    assert len(t) == 4 and np.all(r == 5)
    assert np.allclose(v[4], [0.25, 0.25, 0.25])
    assert np.all(signed_tet_volumes(v, t) > 0)
    assert signed_tet_volumes(v, t).sum() == pytest.approx(1 / 6)


def test_boundary_faces_point_outward() -> None:
    outer_v, outer_f = sphere_surface(0.01, 1)
    mesh = tetrahedralize(outer_v, outer_f)
    faces = boundary_faces_of(mesh.tets)
    tri = mesh.vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.einsum("fi,fi->f", normals, tri.mean(axis=1)) > 0)


def test_self_intersecting_input_is_an_input_error() -> None:
    outer_v, outer_f = sphere_surface(0.01, 2)
    hole_v, hole_f = sphere_surface(0.004, 1, center=(0.008, 0.0, 0.0))
    with pytest.raises(InputError, match="TetGen failed"):
        tetrahedralize(outer_v, outer_f, holes=[(hole_v, hole_f)])


def test_inward_surface_and_bad_arguments_are_input_errors() -> None:
    outer_v, outer_f = sphere_surface(0.01, 1)
    with pytest.raises(InputError, match="not outward oriented"):
        tetrahedralize(outer_v, outer_f[:, ::-1])
    with pytest.raises(InputError, match="max_volume"):
        tetrahedralize(outer_v, outer_f, max_volume=0.0)
    with pytest.raises(InputError, match="must be"):
        tetrahedralize(outer_v[:, :2], outer_f)
    with pytest.raises(InputError, match="regions"):
        tetrahedralize(outer_v, outer_f, regions=[(outer_v, outer_f)])


def test_tetmesh_checks_its_arrays() -> None:
    with pytest.raises(InputError, match="tet indices"):
        TetMesh(np.zeros((3, 3)), np.array([[0, 1, 2, 3]]))
    with pytest.raises(InputError, match="len\\(region\\)"):
        TetMesh(np.eye(4, 3), np.array([[0, 1, 2, 3]]), np.array([0, 1]))
    with pytest.raises(InputError, match="vertices must be"):
        TetMesh(np.zeros((4, 2)), np.array([[0, 1, 2, 3]]))


def test_tetgen_leaves_nothing_in_the_working_directory(tmp_path, monkeypatch) -> None:
    import os

    import tetgen

    from pneu_ros.mesh import check_no_self_intersection

    outer_v, outer_f = sphere_surface(0.01, 2)
    hole_v, hole_f = sphere_surface(0.004, 1, center=(0.008, 0.0, 0.0))  # crosses the outer surface
    crossing_v = np.vstack([outer_v, hole_v])
    crossing_f = np.vstack([outer_f, hole_f + len(outer_v)]).astype(np.int32)
    # Premise: TetGen itself writes tetgen-tmpfile_* into the cwd on this input.
    raw = tmp_path / "raw"
    raw.mkdir()
    monkeypatch.chdir(raw)
    with pytest.raises(RuntimeError):
        tetgen.TetGen(crossing_v, crossing_f).tetrahedralize(switches="pYQ")
    assert any(name.startswith("tetgen-tmpfile") for name in os.listdir(raw))

    clean = tmp_path / "clean"
    clean.mkdir()
    monkeypatch.chdir(clean)
    tetrahedralize(outer_v, outer_f, holes=[(sphere_surface(0.004, 1)[0], hole_f)])
    with pytest.raises(InputError, match="TetGen failed"):
        tetrahedralize(outer_v, outer_f, holes=[(hole_v, hole_f)])
    with pytest.raises(InputError, match="intersects itself"):
        check_no_self_intersection(crossing_v, crossing_f, "crossing")
    assert os.listdir(clean) == []
    assert os.getcwd() == str(clean)  # and the cwd is restored
