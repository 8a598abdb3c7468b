"""The built-in scenes (paper Table 1) and ``pneu scene``."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from pneu_ros.cli.main import main
from pneu_ros.design.scenes import (PAPER_BOUNDARY_VERTICES, PAPER_CHAMBERS, PAPER_TETS, PAPER_VERTICES, SCENE_NAMES,
                                    make_scene, smoothstep)
from pneu_ros.errors import InputError
from pneu_ros.mesh import read_surface, signed_volume, tetrahedralize, validate_surface


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_scene_is_closed_with_same_connectivity_targets(name: str) -> None:
    scene = make_scene(name, coarse=True)
    validate_surface(scene.rest_vertices, scene.faces, name)
    assert len(scene.targets) == len(scene.target_names) >= 1
    extent_mm = np.ptp(scene.rest_vertices, axis=0) * 1e3
    assert np.all(extent_mm > 15) and np.all(extent_mm < 120), extent_mm  # tens of mm across
    for target in scene.targets:
        assert target.shape == scene.rest_vertices.shape
        validate_surface(target, scene.faces, f"{name} target")


_FULL_MESHES: dict[bytes, tuple[int, int]] = {}


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_full_resolution_tet_mesh_has_table1_vertex_and_tet_counts(name: str) -> None:
    scene = make_scene(name)
    key = hashlib.sha1(scene.rest_vertices.tobytes() + scene.faces.tobytes()).digest()
    if key not in _FULL_MESHES:  # the cylinders (and the cubes) share one rest surface
        mesh = tetrahedralize(scene.rest_vertices, scene.faces, max_volume=scene.max_tet_volume)
        _FULL_MESHES[key] = (mesh.n_vertices, mesh.n_tets)
    n_vertices, n_tets = _FULL_MESHES[key]
    assert 0.75 * PAPER_VERTICES[name] <= n_vertices <= 1.25 * PAPER_VERTICES[name]
    assert 0.75 * PAPER_TETS[name] <= n_tets <= 1.25 * PAPER_TETS[name]
    assert len(make_scene(name, coarse=True).rest_vertices) <= 0.5 * len(scene.rest_vertices)


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_targets_are_smooth_and_plausible(name: str) -> None:
    """No edge is stretched or shrunk by more than a factor 2, no triangle flips."""
    scene = make_scene(name, coarse=True)
    edges = np.concatenate([scene.faces[:, [0, 1]], scene.faces[:, [1, 2]], scene.faces[:, [2, 0]]])
    rest_length = np.linalg.norm(np.diff(scene.rest_vertices[edges], axis=1)[:, 0], axis=1)
    rest_normal = np.cross(*(scene.rest_vertices[scene.faces[:, 1:]] - scene.rest_vertices[scene.faces[:, :1]])
                           .transpose(1, 0, 2))
    for target in scene.targets:
        ratio = np.linalg.norm(np.diff(target[edges], axis=1)[:, 0], axis=1) / rest_length
        assert 0.5 < ratio.min() and ratio.max() < 2.0
        normal = np.cross(*(target[scene.faces[:, 1:]] - target[scene.faces[:, :1]]).transpose(1, 0, 2))
        assert np.all(np.einsum("fi,fi->f", normal, rest_normal) > 0)


def test_pneumatic_realizability_of_the_enclosed_volume() -> None:
    """Every realizable scene's target encloses more volume somewhere; the pure twist does not."""
    for name in SCENE_NAMES:
        scene = make_scene(name, coarse=True)
        rest_volume = signed_volume(scene.rest_vertices, scene.faces)
        changes = [signed_volume(t, scene.faces) / rest_volume - 1 for t in scene.targets]
        if name == "twist-cube":
            assert abs(changes[0]) < 1e-3
        else:
            assert max(changes) > 0.005, (name, changes)


def test_anchors_exist_where_the_scene_is_held() -> None:
    for name in ("cylinder-stretch", "bending-cylinder", "twist-cube", "breathing", "heart", "gripper"):
        scene = make_scene(name, coarse=True)
        moved = np.max([np.linalg.norm(t - scene.rest_vertices, axis=1) for t in scene.targets], axis=0)
        diagonal = np.linalg.norm(np.ptp(scene.rest_vertices, axis=0))
        assert np.count_nonzero(moved <= 1e-6 * diagonal) >= 8, name


def test_bending_cylinder_bends_four_ways() -> None:
    scene = make_scene("bending-cylinder", coarse=True)
    top = scene.rest_vertices[:, 2] > scene.rest_vertices[:, 2].max() - 1e-9
    tips = np.array([t[top].mean(axis=0)[:2] for t in scene.targets])
    directions = tips / np.linalg.norm(tips, axis=1, keepdims=True)
    # Left/right and backward/forward are opposite, the two pairs perpendicular.
    assert directions[0] @ directions[1] < -0.99 and directions[2] @ directions[3] < -0.99
    assert abs(directions[0] @ directions[2]) < 0.05


def test_smoothstep_is_a_c2_step() -> None:
    t = np.linspace(-0.5, 1.5, 2001)
    s = smoothstep(t)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    second = np.diff(s, 2) / (t[1] - t[0]) ** 2
    assert np.max(np.abs(np.diff(second))) < 1.0  # no jump in the second derivative


def test_unknown_scene_is_an_input_error() -> None:
    with pytest.raises(InputError, match="scene 'sphere': unknown"):
        make_scene("sphere")


def test_cli_scene_list_and_write(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["scene", "--list"]) == 0
    listed = capsys.readouterr().out
    for name in SCENE_NAMES:
        assert name in listed
    assert main(["scene", "heart", "--coarse", "-o", str(tmp_path / "heart")]) == 0
    scene = make_scene("heart", coarse=True)
    v, f = read_surface(tmp_path / "heart" / "rest.obj", units="mm")
    assert np.array_equal(f, scene.faces)
    assert np.allclose(v, scene.rest_vertices, rtol=0, atol=1e-12)
    for target_name, target in zip(scene.target_names, scene.targets, strict=True):
        tv, tf = read_surface(tmp_path / "heart" / f"target_{target_name}.obj", units="mm")
        assert np.array_equal(tf, scene.faces) and np.allclose(tv, target, rtol=0, atol=1e-12)
    info = json.loads((tmp_path / "heart" / "scene.json").read_text())
    assert info["name"] == "heart" and info["target_names"] == list(scene.target_names)
    assert info["max_tet_volume_m3"] == (scene.max_tet_volume or 0.0)
    # mm on disk: coordinates of tens, not hundredths.
    first = (tmp_path / "heart" / "rest.obj").read_text().splitlines()[0].split()
    assert max(abs(float(x)) for x in first[1:]) > 1.0


def test_cli_scene_errors(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["scene", "nope", "-o", str(tmp_path / "x")]) == 2
    assert "unknown" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["scene", "heart"]) == 2
    assert "-o/--output" in capsys.readouterr().err
    assert main(["scene"]) == 2


def test_expected_chamber_counts_cover_every_scene() -> None:
    assert set(PAPER_CHAMBERS) == set(SCENE_NAMES) == set(PAPER_BOUNDARY_VERTICES) == set(PAPER_VERTICES)
