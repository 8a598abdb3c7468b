"""Design tet mesh (paper Sec. 5.1) on the chambers stage's coarse cylinder scene, and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from design_helpers import layout_of
from scipy.spatial import cKDTree

from pneu_ros.design.frame.geometry import locate_points, surface_distance
from pneu_ros.design.chambers import build_chamber_layout
from pneu_ros.design.design_mesh import (KIND_FRAME, KIND_RIGID, KIND_SOFT, DesignMesh, build_design_mesh,
                                         tet_quality)
from pneu_ros.design.frame import FrameParams, build_frame_from_layout
from pneu_ros.design.scenes import make_scene
from pneu_ros.errors import InputError
from pneu_ros.mesh import boundary_faces_of, signed_tet_volumes


@pytest.fixture(scope="module")
def cylinder():  # type: ignore[no-untyped-def]
    scene = make_scene("cylinder-stretch", coarse=True)
    layout = build_chamber_layout(scene.rest_vertices, scene.faces, scene.targets, target_names=scene.target_names)
    frame = build_frame_from_layout(layout, FrameParams())
    design = build_design_mesh(layout, frame)
    return layout, frame, design


def test_scene_frame_meets_the_layout_targets(cylinder) -> None:  # type: ignore[no-untyped-def]
    _, frame, _ = cylinder
    assert frame.metrics["mean_angle_deg"] <= 15.0
    assert frame.metrics["length_share_within_tolerance"] >= 0.9


def test_frame_edges_follow_the_target_strain_recomputed_independently(cylinder) -> None:  # type: ignore[no-untyped-def]
    """Angle of each frame edge to the principal Green strain directions, from the layout's
    tet meshes directly (not from the frame stage's field)."""
    layout, frame, _ = cylinder
    active = np.flatnonzero(frame.edge_group >= 0)
    a = frame.node_surface[frame.edges[active, 0]]
    b = frame.node_surface[frame.edges[active, 1]]
    direction = (b - a) / np.linalg.norm(b - a, axis=1)[:, None]
    mid = np.array([frame.edge_polylines[e][len(frame.edge_polylines[e]) // 2] for e in active])
    ch = frame.chambers[0]
    _, nearest_face = cKDTree(ch.vertices[ch.faces].mean(axis=1)).query(mid)
    normal = np.cross(ch.vertices[ch.faces[nearest_face, 1]] - ch.vertices[ch.faces[nearest_face, 0]],
                      ch.vertices[ch.faces[nearest_face, 2]] - ch.vertices[ch.faces[nearest_face, 0]])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    mesh = layout.tet_mesh
    located = locate_points(mesh.vertices, mesh.tets, mid)
    assert np.all(located >= 0)
    x0 = mesh.vertices[mesh.tets[located]]
    x1 = layout.deformed[0][mesh.tets[located]]
    rest = np.stack([x0[:, k] - x0[:, 0] for k in (1, 2, 3)], axis=2)
    deformed = np.stack([x1[:, k] - x1[:, 0] for k in (1, 2, 3)], axis=2)
    gradient = deformed @ np.linalg.inv(rest)
    green = 0.5 * (np.einsum("pki,pkj->pij", gradient, gradient) - np.eye(3))
    projector = np.eye(3) - np.einsum("pi,pj->pij", normal, normal)
    tangent_strain = projector @ green @ projector
    values, vectors = np.linalg.eigh(tangent_strain)
    # The two largest-|.| eigenvectors orthogonal to the normal are the principal directions.
    cosine = np.max(np.abs(np.einsum("pi,pik->pk", direction, vectors)), axis=1)
    angle = np.degrees(np.arccos(np.clip(cosine, 0, 1)))
    assert angle.mean() <= 15.0
    assert np.mean(np.abs(np.linalg.norm(b - a, axis=1) / frame.params.edge_length - 1) <= 0.3) >= 0.9
    del values


def test_outer_surface_is_kept_vertex_by_vertex(cylinder) -> None:  # type: ignore[no-untyped-def]
    layout, _, design = cylinder
    n = len(layout.rest_vertices)
    assert np.array_equal(design.mesh.vertices[:n], layout.rest_vertices)
    assert np.array_equal(design.outer_faces, layout.faces)
    assert len(design.targets) == len(layout.targets)
    assert design.targets[0].shape == (n, 3)


def test_boundary_is_outer_plus_chamber_faces(cylinder) -> None:  # type: ignore[no-untyped-def]
    _, _, design = cylinder
    boundary = np.sort(boundary_faces_of(design.mesh.tets), axis=1)
    expected = np.sort(np.vstack([design.outer_faces, *design.chamber_faces]), axis=1)
    key = lambda a: a[np.lexsort(a.T[::-1])]  # noqa: E731
    assert np.array_equal(key(boundary), key(expected))
    assert len(design.chamber_faces) == 1
    assert np.all(signed_tet_volumes(design.mesh.vertices, design.mesh.tets) > 0)


def test_every_frame_group_has_tets_and_is_frame(cylinder) -> None:  # type: ignore[no-untyped-def]
    _, frame, design = cylinder
    counts = np.bincount(design.tet_group[design.tet_group >= 0], minlength=design.n_groups)
    assert np.all(counts > 0)
    assert np.array_equal(design.tet_group >= 0, design.tet_kind == KIND_FRAME)
    # Table 1 order: hundreds of material variables for the cylinder.
    assert 100 <= design.n_groups <= 2000
    assert design.n_groups >= 0.95 * frame.n_groups
    assert design.metrics["table1"]["var_mat"] == design.n_groups
    # Struts come first, then nodes, and each group names its quad edge or vertex.
    assert np.all(np.diff(design.group_kind) >= 0)
    assert np.all(frame.edge_group[design.group_source[design.group_kind == 0]] >= 0)
    assert np.all(frame.node_group[design.group_source[design.group_kind == 1]] >= 0)


def test_frame_tets_stay_off_the_outer_surface_and_the_chamber(cylinder) -> None:  # type: ignore[no-untyped-def]
    layout, frame, design = cylinder
    frame_tets = design.mesh.tets[design.tet_kind == KIND_FRAME]
    boundary_vertices = np.unique(np.concatenate([design.outer_faces.ravel(), design.chamber_faces[0].ravel()]))
    assert not np.any(np.isin(frame_tets, boundary_vertices))
    corners = design.mesh.vertices[np.unique(frame_tets)]
    params = frame.params
    d_outer = surface_distance(layout.rest_vertices, layout.faces, corners)
    assert d_outer.min() > params.clearance
    ch = frame.chambers[0]
    d_chamber = surface_distance(ch.vertices, ch.faces, corners)
    assert d_chamber.min() > 0.8 * (params.offset - params.thickness / 2)
    assert d_chamber.max() < 1.2 * (params.offset + params.thickness / 2)


def test_strut_width_is_close_to_r(cylinder) -> None:  # type: ignore[no-untyped-def]
    _, frame, design = cylinder
    width = design.metrics["strut_width"]
    assert 0.7 <= width["mean_over_r"] <= 1.4
    assert width["target_m"] == frame.params.thickness


def test_rigid_labels_are_transferred(cylinder) -> None:  # type: ignore[no-untyped-def]
    layout, _, design = cylinder
    first = layout.tet_mesh
    centroid = design.mesh.vertices[design.mesh.tets].mean(axis=1)
    located = locate_points(first.vertices, first.tets, centroid)
    in_rigid = (located >= 0) & (layout.tet_label[np.maximum(located, 0)] == -2)
    assert np.array_equal(design.tet_kind == KIND_RIGID, in_rigid & (design.tet_kind != KIND_FRAME))
    assert np.sum(design.tet_kind == KIND_RIGID) > 0
    assert np.sum(design.tet_kind == KIND_SOFT) > 0


def test_locate_points_matches_brute_force_on_a_non_convex_mesh(cylinder) -> None:  # type: ignore[no-untyped-def]
    _, _, design = cylinder
    mesh = design.mesh  # a cylinder with a chamber hole: not convex
    rng = np.random.default_rng(3)
    tets = rng.choice(mesh.n_tets, 200, replace=False)
    weights = rng.dirichlet(np.ones(4), size=200)
    inside = np.einsum("pk,pki->pi", weights, mesh.vertices[mesh.tets[tets]])
    found = locate_points(mesh.vertices, mesh.tets, inside)
    assert np.array_equal(found, tets)
    hole_center = design.mesh.vertices[np.unique(design.chamber_faces[0])].mean(axis=0)
    assert locate_points(mesh.vertices, mesh.tets, hole_center[None, :])[0] == -1
    assert locate_points(mesh.vertices, mesh.tets, np.array([[1.0, 1.0, 1.0]]))[0] == -1


def test_quality_is_reported(cylinder) -> None:  # type: ignore[no-untyped-def]
    _, _, design = cylinder
    quality = design.metrics["quality"]
    assert 0 < quality["min_dihedral_deg"] < 70.6
    assert quality["radius_edge_ratio_max"] >= quality["radius_edge_ratio_mean"] >= 0.6
    # A regular tet: dihedral 70.53°, radius-edge sqrt(6)/4.
    regular = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    q = tet_quality(regular, np.array([[0, 1, 2, 3]]))
    assert q["min_dihedral_deg"] == pytest.approx(np.degrees(np.arccos(1 / 3)))
    assert q["radius_edge_ratio_max"] == pytest.approx(np.sqrt(6) / 4)


def test_save_load_round_trip(tmp_path, cylinder) -> None:  # type: ignore[no-untyped-def]
    _, _, design = cylinder
    design.save(tmp_path)
    loaded = DesignMesh.load(tmp_path)
    assert np.array_equal(loaded.mesh.vertices, design.mesh.vertices)
    assert np.array_equal(loaded.mesh.tets, design.mesh.tets)
    assert np.array_equal(loaded.tet_kind, design.tet_kind)
    assert np.array_equal(loaded.tet_group, design.tet_group)
    assert loaded.n_groups == design.n_groups
    assert all(np.array_equal(a, b) for a, b in zip(loaded.chamber_faces, design.chamber_faces, strict=True))
    assert all(np.array_equal(a, b) for a, b in zip(loaded.targets, design.targets, strict=True))
    assert loaded.target_names == design.target_names and loaded.chamber_names == design.chamber_names
    assert loaded.table1() == design.table1()
    import meshio

    vtu = meshio.read(tmp_path / "design_mesh.vtu")
    assert {"region", "group", "kind"} <= set(vtu.cell_data)
    np.testing.assert_allclose(vtu.points, design.mesh.vertices * 1e3)


def test_load_errors(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InputError, match="no such file"):
        DesignMesh.load(tmp_path / "missing")
    (tmp_path / "design_mesh.npz").write_bytes(b"not a zip")
    (tmp_path / "design_mesh.json").write_text("{}")
    with pytest.raises(InputError, match="unreadable design mesh"):
        DesignMesh.load(tmp_path)


def test_mismatched_frame_and_layout_is_refused(cylinder) -> None:  # type: ignore[no-untyped-def]
    layout, frame, _ = cylinder
    import dataclasses

    other = dataclasses.replace(layout, chamber_surfaces=layout.chamber_surfaces * 2)
    with pytest.raises(InputError, match="build both from the same layout"):
        build_design_mesh(other, frame)


def test_cli_writes_all_outputs(tmp_path, cylinder, capsys) -> None:  # type: ignore[no-untyped-def]
    from pneu_ros.cli.main import main

    layout, _, _ = cylinder
    layout.save(tmp_path / "chambers", picture=False)
    out = tmp_path / "frame"
    assert main(["frame", str(tmp_path / "chambers"), "-o", str(out)]) == 0
    for name in ("frame.obj", "frame.png", "frame.json", "design_mesh.vtu", "design_mesh.npz", "design_mesh.json"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "frame.json").read_text())
    assert summary["design_mesh"]["table1"]["var_mat"] > 0
    assert "#var-mat" in capsys.readouterr().out
    assert main(["frame", str(tmp_path / "nowhere"), "-o", str(tmp_path / "x")]) == 2
    assert "error" in capsys.readouterr().err
    assert main(["frame", str(tmp_path / "chambers"), "-o", str(tmp_path / "y"), "--set", "frame.thickness=0"]) == 2
    assert not (tmp_path / "y").exists()


@pytest.fixture(scope="module")
def heart():  # type: ignore[no-untyped-def]
    """The coarse two-chamber heart scene through the chamber, frame and design-mesh stages."""
    layout = layout_of("heart")
    frame = build_frame_from_layout(layout, FrameParams())
    return layout, frame, build_design_mesh(layout, frame)


def test_two_chamber_scene_frame_groups_targets_and_clearances(heart) -> None:  # type: ignore[no-untyped-def]
    layout, frame, design = heart
    params = frame.params
    assert design.metrics["table1"]["chamber"] == 2
    # Every group has tets; hundreds of variables.
    counts = np.bincount(design.tet_group[design.tet_group >= 0], minlength=design.n_groups)
    assert np.all(counts > 0) and 100 <= design.n_groups <= 2000
    # The layout figures, the length share recomputed from the quad vertices.
    assert frame.metrics["mean_angle_deg"] <= params.angle_target_deg
    active = frame.edge_group >= 0
    chord = np.linalg.norm(frame.node_surface[frame.edges[active, 1]] - frame.node_surface[frame.edges[active, 0]],
                           axis=1)
    assert np.mean(np.abs(chord / params.edge_length - 1) <= params.length_tolerance) >= params.length_share_target
    # Each chamber's frame tets stay inside its own wall: off the outer surface and the other chamber.
    chamber_of_group = np.where(design.group_kind == 0, frame.edge_chamber[np.where(design.group_kind == 0,
                                                                                    design.group_source, 0)],
                                frame.node_chamber[np.where(design.group_kind == 1, design.group_source, 0)])
    frame_tets = np.flatnonzero(design.tet_kind == KIND_FRAME)
    boundary_vertices = np.unique(np.concatenate([design.outer_faces.ravel(),
                                                  *[f.ravel() for f in design.chamber_faces]]))
    assert not np.any(np.isin(design.mesh.tets[frame_tets], boundary_vertices))
    for c, ch in enumerate(frame.chambers):
        mine = frame_tets[chamber_of_group[design.tet_group[frame_tets]] == c]
        assert len(mine) > 0
        corners = design.mesh.vertices[np.unique(design.mesh.tets[mine])]
        assert surface_distance(layout.rest_vertices, layout.faces, corners).min() > params.clearance
        other = frame.chambers[1 - c]
        assert surface_distance(other.vertices, other.faces, corners).min() > params.clearance
        assert surface_distance(ch.vertices, ch.faces, corners).min() > 0.8 * (params.offset - params.thickness / 2)
