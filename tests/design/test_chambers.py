"""The chamber construction on the coarse scenes (paper Sec. 4.1-4.2, Table 1 chamber counts),
its files and ``pneu chambers``."""

from __future__ import annotations

import json

import meshio
import numpy as np
import pytest
from design_helpers import layout_of

from pneu_ros.cli.main import main
from pneu_ros.design.chambers import ChamberLayout, ChamberParams, build_chamber_layout
from pneu_ros.design.scenes import PAPER_CHAMBERS, SCENE_NAMES, make_scene
from pneu_ros.errors import RefusedError
from pneu_ros.mesh import check_no_self_intersection, validate_surface, winding_number
from pneu_ros.mesh.validate import signed_volume

REALIZABLE = [name for name in SCENE_NAMES if PAPER_CHAMBERS[name] > 0]


@pytest.mark.parametrize("name", REALIZABLE)
def test_scene_gives_the_papers_chamber_count(name: str) -> None:
    layout = layout_of(name)
    assert layout.n_chambers == PAPER_CHAMBERS[name]
    # Each chamber inflates towards a different target; with K targets and K chambers, all.
    assert len(set(layout.chamber_inflating_target)) == layout.n_chambers
    for relative, target in zip(layout.chamber_volume_changes, layout.chamber_inflating_target, strict=True):
        assert relative[target] > 0.01


@pytest.mark.parametrize("name", REALIZABLE)
def test_chamber_walls_are_at_least_6_mm_and_surfaces_watertight(name: str) -> None:
    layout = layout_of(name)
    assert layout.min_wall_thickness >= 6e-3
    rest, faces = layout.rest_vertices, layout.faces
    import igl

    for i, (v, f) in enumerate(layout.chamber_surfaces):
        validate_surface(v, f, f"chamber {i}")  # closed, manifold, oriented outward, no degenerate faces
        check_no_self_intersection(v, f, f"chamber {i}")
        assert signed_volume(v, f) > 0
        assert np.all(winding_number(v[::25], rest, faces) > 0.5)  # inside the object
        # Measured independently of the library: exact point-to-surface distances.
        distance = np.sqrt(igl.point_mesh_squared_distance(v, rest, faces)[0])
        assert distance.min() >= 6e-3 - 1e-9
        for j, (other_v, other_f) in enumerate(layout.chamber_surfaces):
            if j != i:
                gap = np.sqrt(igl.point_mesh_squared_distance(v, other_v, other_f)[0])
                assert gap.min() >= 6e-3 - 1e-9


def test_pure_twist_is_refused_and_twist_with_expansion_passes() -> None:
    scene = make_scene("twist-cube", coarse=True)
    with pytest.raises(RefusedError, match="no region gains volume .* pure twist cannot be realized"):
        build_chamber_layout(scene.rest_vertices, scene.faces, scene.targets)
    assert layout_of("twist-expand-cube").n_chambers == 1


def test_labels_rigid_regions_and_strain_field() -> None:
    layout = layout_of("breathing")
    labels = layout.tet_label
    assert set(np.unique(labels)) <= {-2, -1, 0}
    # The frog's body does not move: most tets are always-rigid, the throat is the chamber.
    assert np.mean(labels == -2) > 0.5
    centroids = layout.tet_mesh.vertices[layout.tet_mesh.tets].mean(axis=1)
    assert centroids[labels == 0, 0].mean() > 0.01 and centroids[labels == 0, 2].mean() < -0.005
    assert layout.fixed.sum() > 0.5 * len(layout.fixed)
    for (v, f), directions, eigenvalues in zip(layout.chamber_surfaces, layout.chamber_strain_directions,
                                               layout.chamber_strain_eigenvalues, strict=True):
        assert directions.shape == (len(f), 2, 3) and eigenvalues.shape == (len(f), 2)
        assert np.allclose(np.linalg.norm(directions, axis=2), 1.0)
        normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        assert np.allclose(np.einsum("fki,fi->fk", directions, normal), 0.0, atol=1e-9)  # tangent
        assert np.allclose(np.einsum("fi,fi->f", directions[:, 0], directions[:, 1]), 0.0, atol=1e-9)
        assert np.all(eigenvalues[:, 0] >= eigenvalues[:, 1])


def test_bend_strain_directions_follow_the_cylinder_axis() -> None:
    """On the cylinder bend the major principal strain of the chamber wall runs along the axis."""
    layout = layout_of("cylinder-bend")
    directions = layout.chamber_strain_directions[0]
    eigenvalues = layout.chamber_strain_eigenvalues[0]
    v, f = layout.chamber_surfaces[0]
    centroids = v[f].mean(axis=1)
    middle = (np.abs(centroids[:, 2] - 0.035) < 0.008) & (centroids[:, 0] > 0.002)  # convex side
    along_axis = np.abs(directions[middle, 0, 2])
    assert np.median(along_axis) > 0.9 and np.median(eigenvalues[middle, 0]) > 0.05


@pytest.mark.parametrize("name", ["bending-cylinder", "heart"])
def test_bounded_analysis_mesh_gives_mirror_symmetric_targets_chambers_of_equal_size(name: str) -> None:
    # The four bends and the heart's two beats are mirror images of each other, so their chambers
    # should be too. On TetGen's quality mesh alone (large interior tets; the default) the bending
    # cylinder's come out 2.02 / 1.54 / 1.11 / 0.44 cm^3 and the heart's 7.22 / 5.09.
    from pneu_ros.fem.pneumatic import chamber_volume

    scene = make_scene(name, coarse=True)
    layout = build_chamber_layout(scene.rest_vertices, scene.faces, scene.targets,
                                  target_names=scene.target_names, params=ChamberParams(max_tet_edge=4.5e-3))
    volumes = [chamber_volume(v, f) for v, f in layout.chamber_surfaces]
    assert max(volumes) <= 1.15 * min(volumes), [f"{v * 1e6:.2f} cm^3" for v in volumes]


def test_analysis_mesh_bound_applies_to_several_targets_and_is_capped() -> None:
    from pneu_ros.design.chambers.layout import ChamberParams, analysis_tet_volume

    scene = make_scene("bending-cylinder", coarse=True)
    rest, faces = scene.rest_vertices, scene.faces
    assert analysis_tet_volume(rest, faces, 4, ChamberParams()) is None  # off by default
    params = ChamberParams(max_tet_edge=4.5e-3)
    regular = params.max_tet_edge ** 3 / (6 * np.sqrt(2))
    assert analysis_tet_volume(rest, faces, 1, params) is None  # one target: the quality mesh
    assert analysis_tet_volume(rest, faces, 4, params) == pytest.approx(regular)
    assert analysis_tet_volume(rest, faces, 4, ChamberParams(max_tet_volume=2e-8)) == 2e-8
    # 100 tets at most: the bound grows to about twice the object's volume over 100.
    capped = analysis_tet_volume(rest, faces, 4, ChamberParams(max_tet_edge=4.5e-3, max_tets=100))
    assert capped == pytest.approx(2 * np.pi * 0.02 ** 2 * 0.08 / 100, rel=0.05)


def test_deformed_tet_meshes_match_the_targets() -> None:
    layout = layout_of("bending-cylinder")
    n = len(layout.rest_vertices)
    assert np.array_equal(layout.tet_mesh.vertices[:n], layout.rest_vertices)
    for target, deformed in zip(layout.targets, layout.deformed, strict=True):
        assert np.allclose(deformed[:n], target, rtol=0, atol=1e-12)
        from pneu_ros.mesh import signed_tet_volumes

        assert np.all(signed_tet_volumes(deformed, layout.tet_mesh.tets) > 0)


def test_save_load_round_trip_and_files(tmp_path) -> None:  # type: ignore[no-untyped-def]
    layout = layout_of("heart")
    layout.save(tmp_path)
    summary = json.loads((tmp_path / "chambers.json").read_text())
    assert summary["n_chambers"] == 2
    assert summary["min_wall_thickness_m"] == pytest.approx(layout.min_wall_thickness)
    assert summary["always_rigid_tets"] == layout.n_always_rigid
    for i, chamber in enumerate(summary["chambers"]):
        assert chamber["rest_volume_m3"] == pytest.approx(layout.chamber_rest_volumes[i])
        assert chamber["inflating_target"] == layout.chamber_inflating_target[i]
        text = (tmp_path / f"chamber_{i}.obj").read_text()
        first = [float(x) for x in text.splitlines()[0].split()[1:]]
        assert max(abs(x) for x in first) > 1.0  # mm on disk
    for name, deformed in zip(layout.target_names, layout.deformed, strict=True):
        vtu = meshio.read(tmp_path / f"deformed_{name}.vtu")
        assert np.allclose(vtu.points, deformed * 1e3)
        assert {"F", "volume_change", "label", "relative_volume_change"} <= set(vtu.cell_data)
        assert np.array_equal(np.asarray(vtu.cell_data["label"][0]).ravel(), layout.tet_label)
        assert np.asarray(vtu.cell_data["F"][0]).shape == (layout.tet_mesh.n_tets, 9)
    png = (tmp_path / "chambers.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    loaded = ChamberLayout.load(tmp_path)
    assert loaded.n_chambers == layout.n_chambers and loaded.target_names == layout.target_names
    assert np.array_equal(loaded.tet_label, layout.tet_label)
    assert np.array_equal(loaded.tet_mesh.tets, layout.tet_mesh.tets)
    for (a, b), (c, d) in zip(loaded.chamber_surfaces, layout.chamber_surfaces, strict=True):
        assert np.array_equal(a, c) and np.array_equal(b, d)
    for a, b in zip(loaded.chamber_strain_directions, layout.chamber_strain_directions, strict=True):
        assert np.array_equal(a, b)
    assert loaded.min_wall_thickness == layout.min_wall_thickness


def test_load_of_a_missing_bundle_is_an_input_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from pneu_ros.errors import InputError

    with pytest.raises(InputError, match="layout.npz: no such file"):
        ChamberLayout.load(tmp_path)


def test_cli_chambers_writes_the_bundle_and_refuses_in_one_line(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["scene", "cylinder-stretch", "--coarse", "-o", str(tmp_path / "scene")]) == 0
    out = tmp_path / "out"
    assert main(["chambers", str(tmp_path / "scene" / "rest.obj"), str(tmp_path / "scene" / "target_stretch.obj"),
                 "-o", str(out), "--quiet"]) == 0
    assert "1 chamber(s)" in capsys.readouterr().out
    summary = json.loads((out / "chambers.json").read_text())
    assert summary["n_chambers"] == 1 and summary["min_wall_thickness_m"] >= 6e-3
    assert summary["chambers"][0]["inflating_target_name"] == "stretch"
    for name in ("chamber_0.obj", "deformed_stretch.vtu", "chambers.png", "layout.npz"):
        assert (out / name).is_file()

    assert main(["scene", "twist-cube", "--coarse", "-o", str(tmp_path / "twist")]) == 0
    capsys.readouterr()
    code = main(["chambers", str(tmp_path / "twist" / "rest.obj"), str(tmp_path / "twist" / "target_twist.obj"),
                 "-o", str(tmp_path / "refused"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "no region gains volume" in err
    assert not (tmp_path / "refused").exists()


def test_cli_chambers_input_errors(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["scene", "cylinder-stretch", "--coarse", "-o", str(tmp_path / "a")]) == 0
    assert main(["scene", "heart", "--coarse", "-o", str(tmp_path / "b")]) == 0
    capsys.readouterr()
    rest = str(tmp_path / "a" / "rest.obj")
    assert main(["chambers", rest, str(tmp_path / "b" / "target_beat-left.obj"), "-o", str(tmp_path / "x")]) == 2
    assert "target_beat-left.obj: has" in capsys.readouterr().err
    (tmp_path / "idx.txt").write_text("0 1 999999\n")
    assert main(["chambers", rest, str(tmp_path / "a" / "target_stretch.obj"), "-o", str(tmp_path / "x"),
                 "--fixed-indices", str(tmp_path / "idx.txt")]) == 2
    assert "idx.txt: vertex indices must lie in" in capsys.readouterr().err
    assert main(["chambers", rest, str(tmp_path / "a" / "target_stretch.obj"), "-o", str(tmp_path / "x"),
                 "--set", "chambers.wall_thickness=6mm"]) == 2
    assert "chambers.wall_thickness" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_chamber_surfaces_mesh_as_tetgen_holes() -> None:
    from pneu_ros.mesh import tetrahedralize

    layout = layout_of("bending-cylinder")
    mesh = tetrahedralize(layout.rest_vertices, layout.faces, holes=list(layout.chamber_surfaces))
    solid = signed_volume(layout.rest_vertices, layout.faces) - sum(signed_volume(v, f)
                                                                    for v, f in layout.chamber_surfaces)
    assert mesh.volumes.sum() == pytest.approx(solid, rel=1e-9)
