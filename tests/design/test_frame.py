"""Frame structure (paper Sec. 4.3): direction field, quad layout, wireframe, wall rules."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.config import build_params, load_design_config
from synthetic_layout import capsule_surface, make_synthetic_layout

from pneu_ros.design.frame.field import smooth_principal_field
from pneu_ros.design.frame.geometry import inside_surface, remesh_uniform, surface_distance
from pneu_ros.design.frame import FrameParams, build_frame, build_frame_from_layout
from pneu_ros.errors import InputError, RefusedError
from pneu_ros.mesh.surface_strain import face_frames, tangent_principal_strain

MM = 1e-3


def test_yaml_section_equals_dataclass_defaults() -> None:
    config = load_design_config()
    assert build_params(FrameParams, config["frame"], "frame") == FrameParams()
    assert set(config["frame"]) == set(FrameParams.__dataclass_fields__)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("edge_length", 0.0, "frame.edge_length: must be > 0"),
    ("thickness", -1e-3, "frame.thickness: must be > 0"),
    ("strut_length_factor", 1.0, "frame.strut_length_factor: must be < 1"),
    ("offset", 0.4e-3, "frame.offset: must exceed half the thickness"),
    ("clearance", -1.0, "frame.clearance: must be >= 0"),
    ("surface_edge_length", -1.0, "frame.surface_edge_length"),
    ("normal_smoothing_iterations", -1, "frame.normal_smoothing_iterations"),
])
def test_bad_parameters_are_refused(key: str, value: float, message: str) -> None:
    with pytest.raises(InputError, match=message):
        FrameParams(**{key: value})


def test_unknown_config_key_is_refused() -> None:
    with pytest.raises(InputError, match="unknown key"):
        build_params(FrameParams, {"edge_lenght": 6e-3}, "frame")


def _uniform_strain_capsule(stretch: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    v, f = capsule_surface(8.5 * MM, 30 * MM, 1.5 * MM)
    _, b1, b2, _ = face_frames(v, f)
    gradient = np.tile(np.diag(stretch), (len(f), 1, 1))
    major, eigenvalues = tangent_principal_strain(gradient, b1, b2)
    return v, f, major, eigenvalues


def test_isotropic_poles_are_smoothed_into_a_unit_field() -> None:
    v, f, major, eigenvalues = _uniform_strain_capsule(np.array([0.95, 0.95, 1.3]))
    field = smooth_principal_field(v, f, major, eigenvalues, 0.1, 10.0)
    # The poles of the capsule see an isotropic in-plane strain: no data there, yet a unit field.
    assert np.any(field.anisotropy < 0.1)
    np.testing.assert_allclose(np.linalg.norm(field.major, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", field.major, field.face_normals), 0.0, atol=1e-9)
    # On the straight side the major direction is the axis (the stretch).
    centroid = v[f].mean(axis=1)
    side = np.abs(centroid[:, 2]) < 10 * MM
    assert np.mean(np.abs(field.major[side, 2])) > 0.99


def test_isotropic_everywhere_is_an_input_error() -> None:
    v, f, major, eigenvalues = _uniform_strain_capsule(np.array([1.0, 1.0, 1.0]))
    with pytest.raises(InputError, match="isotropic everywhere"):
        smooth_principal_field(v, f, major, eigenvalues, 0.1, 10.0)


def test_mismatched_strain_arrays_are_refused() -> None:
    v, f, major, eigenvalues = _uniform_strain_capsule(np.array([0.95, 0.95, 1.3]))
    outer_v, outer_f = capsule_surface(15 * MM, 40 * MM, 3 * MM)
    with pytest.raises(InputError, match="do not match"):
        build_frame([(v, f)], [major[:-1]], [eigenvalues[:-1]], outer_v, outer_f)
    with pytest.raises(InputError, match="no chambers"):
        build_frame([], [], [], outer_v, outer_f)


def test_walls_too_thin_for_the_frame_layers_are_refused_with_the_thickness_that_would_do() -> None:
    # Each chamber's layer reaches offset + thickness / 2 = 2 mm into its wall (the defaults):
    # two chambers 3 mm apart would cross layers, and TetGen would only say "self-intersections".
    outer_v, outer_f = capsule_surface(20 * MM, 40 * MM, 3 * MM)
    left = capsule_surface(5 * MM, 20 * MM, 1.5 * MM, center=(-6.5 * MM, 0, 0))
    right = capsule_surface(5 * MM, 20 * MM, 1.5 * MM, center=(6.5 * MM, 0, 0))

    def strain(surface: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        _, b1, b2, _ = face_frames(*surface)
        return tangent_principal_strain(np.tile(np.diag([1.0, 1.0, 1.3]), (len(surface[1]), 1, 1)), b1, b2)

    fields = [strain(left), strain(right)]
    with pytest.raises(RefusedError, match=r"chambers 0 and 1 are 3\.0\d mm apart.*wall_thickness above 4 mm"):
        build_frame([left, right], [m for m, _ in fields], [e for _, e in fields], outer_v, outer_f)
    near = capsule_surface(5 * MM, 20 * MM, 1.5 * MM, center=(13.5 * MM, 0, 0))  # about 1.5 mm under the side
    major, eigenvalues = strain(near)
    with pytest.raises(RefusedError, match=r"chamber 0 is 1\.\d\d mm from the outer surface.*above 2 mm"):
        build_frame([near], [major], [eigenvalues], outer_v, outer_f)


@pytest.fixture(scope="module")
def stretch_frame():  # type: ignore[no-untyped-def]
    layout = make_synthetic_layout("stretch")
    return layout, build_frame_from_layout(layout)


@pytest.fixture(scope="module")
def expand_frame():  # type: ignore[no-untyped-def]
    layout = make_synthetic_layout("expand")
    return layout, build_frame_from_layout(layout)


@pytest.mark.parametrize("fixture", ["stretch_frame", "expand_frame"])
def test_quad_layout_meets_angle_and_length_targets(fixture: str, request: pytest.FixtureRequest) -> None:
    _, frame = request.getfixturevalue(fixture)
    params = frame.params
    assert frame.metrics["mean_angle_deg"] <= params.angle_target_deg
    assert frame.metrics["length_share_within_tolerance"] >= params.length_share_target
    # Recompute the length share from the geometry rather than trusting the metric.
    chord = np.linalg.norm(frame.node_surface[frame.edges[:, 1]] - frame.node_surface[frame.edges[:, 0]], axis=1)
    assert np.mean(np.abs(chord / params.edge_length - 1) <= params.length_tolerance) >= 0.9


def test_major_family_follows_the_stretch_and_the_expansion(  # type: ignore[no-untyped-def]
        stretch_frame, expand_frame) -> None:
    for (_, frame), axial_family in ((stretch_frame, 0), (expand_frame, 1)):
        d = frame.node_surface[frame.edges[:, 1]] - frame.node_surface[frame.edges[:, 0]]
        d /= np.linalg.norm(d, axis=1)[:, None]
        mid = 0.5 * (frame.node_surface[frame.edges[:, 1]] + frame.node_surface[frame.edges[:, 0]])
        side = np.abs(mid[:, 2]) < 12 * MM
        axial = np.abs(d[:, 2]) > 0.9
        family = frame.edge_family[side]
        # On the side, edges of the axial family run along z and the other family around.
        assert np.mean(axial[side][family == axial_family]) > 0.9
        assert np.mean(~axial[side][family != axial_family]) > 0.9


def test_wireframe_offset_and_solids(stretch_frame) -> None:  # type: ignore[no-untyped-def]
    layout, frame = stretch_frame
    params = frame.params
    ch = frame.chambers[0]
    active = frame.edge_group >= 0
    # Strut axis end points sit at the offset from the chamber surface.
    d = surface_distance(ch.vertices, ch.faces, frame.node_position[frame.node_group >= 0])
    np.testing.assert_allclose(d, params.offset, rtol=0.05)
    # Struts: thickness x thickness section, strut_length_factor of the edge.
    ends = frame.node_position[frame.edges[active]]
    length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
    np.testing.assert_allclose(2 * frame.strut_half_extent[active, 0], params.strut_length_factor * length)
    np.testing.assert_allclose(2 * frame.strut_half_extent[active, 1:], params.thickness)
    # Every solid is in the union and every union triangle knows its solid.
    assert frame.union_face_group.min() >= 0
    assert set(np.unique(frame.union_face_group)) == set(range(frame.n_groups))
    assert 100 <= frame.n_groups <= 2000


def test_frame_stays_inside_the_wall(stretch_frame) -> None:  # type: ignore[no-untyped-def]
    layout, frame = stretch_frame
    clearance = frame.params.clearance
    outer = surface_distance(layout.rest_vertices, layout.faces, frame.union_vertices)
    assert outer.min() >= clearance
    assert np.all(inside_surface(layout.rest_vertices, layout.faces, frame.union_vertices[::7]))
    ch = frame.chambers[0]
    assert not np.any(inside_surface(ch.vertices, ch.faces, frame.union_vertices[::7]))


def test_no_frame_on_the_wall_between_two_chambers() -> None:
    layout = make_synthetic_layout("stretch", two_chambers=True)
    frame = build_frame_from_layout(layout)
    assert frame.n_groups > 0
    for c, _ch in enumerate(frame.chambers):
        other = frame.chambers[1 - c]
        mine = (frame.node_chamber == c) & (frame.node_group >= 0)
        d_other = surface_distance(other.vertices, other.faces, frame.node_surface[mine])
        d_outer = surface_distance(layout.rest_vertices, layout.faces, frame.node_surface[mine])
        assert np.all(d_other >= d_outer)
        # The facing caps (the shared wall, near z = 0) carry no frame.
        assert not np.any(np.abs(frame.node_surface[mine, 2]) < 4 * MM)
        # The frame of this chamber never reaches the other chamber.
        groups = np.concatenate([frame.edge_group[(frame.edge_chamber == c) & (frame.edge_group >= 0)],
                                 frame.node_group[(frame.node_chamber == c) & (frame.node_group >= 0)]])
        faces = frame.union_faces[np.isin(frame.union_face_group, groups)]
        d_solid = surface_distance(other.vertices, other.faces, frame.union_vertices[np.unique(faces)])
        assert d_solid.min() > frame.params.offset + frame.params.thickness / 2 + frame.params.clearance


def test_frame_obj_keeps_groups(tmp_path, stretch_frame) -> None:  # type: ignore[no-untyped-def]
    _, frame = stretch_frame
    path = tmp_path / "frame.obj"
    frame.write_obj(path)
    text = path.read_text().splitlines()
    assert sum(line.startswith("v ") for line in text) == len(frame.union_vertices)
    assert sum(line.startswith("f ") for line in text) == len(frame.union_faces)
    assert sum(line.startswith("g group_") for line in text) == frame.n_groups
    first = np.array([float(x) for x in next(line for line in text if line.startswith("v ")).split()[1:]])
    np.testing.assert_allclose(first, frame.union_vertices[0] / MM, rtol=1e-8)


def test_remesh_improves_triangles_and_stays_on_the_surface() -> None:
    import trimesh

    # The structured capsule has thin fan triangles at its poles.
    v, f = capsule_surface(8 * MM, 20 * MM, 1.2 * MM)
    mesh = trimesh.Trimesh(v, f, process=False)
    before = np.degrees(mesh.face_angles.min(axis=1)).min()
    new_v, new_f, deviation = remesh_uniform(v, f, 2 * MM)
    after = trimesh.Trimesh(new_v, new_f, process=False)
    assert after.is_watertight and after.is_winding_consistent and after.volume > 0
    assert np.degrees(after.face_angles.min(axis=1)).min() > min(before, 15.0)
    assert deviation < 0.3 * MM
    assert abs(after.volume / mesh.volume - 1) < 0.02
    edges = after.edges_unique_length
    assert 1.5 * MM < np.median(edges) < 2.5 * MM


def test_a_crossing_layer_is_remeshed_finer_before_it_is_refused(monkeypatch) -> None:
    """The frame layer of a chamber is retried with shorter triangles when TetGen finds a crossing
    (the coarse heart's chamber 0 needed it), and refused in one line only when every try fails."""
    import pneu_ros.mesh as mesh_module
    from pneu_ros.design.frame import structure as frame_module
    from pneu_ros.errors import RefusedError
    from pneu_ros.mesh.primitives import sphere_surface

    vertices, faces = sphere_surface(8e-3, 3)
    params = FrameParams()
    edges: list[float] = []
    real_layer = frame_module.frame_layer

    def recording_layer(v, f, offset, thickness, edge):  # type: ignore[no-untyped-def]
        edges.append(edge)
        return real_layer(v, f, offset, thickness, edge)

    calls = {"n": 0}

    def crossing_once(v, f, name):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 1:
            raise InputError(f"{name}: the surface intersects itself (1 triangles involved)")

    monkeypatch.setattr(frame_module, "frame_layer", recording_layer)
    monkeypatch.setattr(mesh_module, "check_no_self_intersection", crossing_once)
    inner, outer = frame_module.chamber_layer(vertices, faces, params, "chamber 0")
    assert len(edges) == 2 and edges[1] == pytest.approx(frame_module.LAYER_EDGE_SHRINK * edges[0])
    assert len(inner[1]) > 0 and len(outer[1]) > 0

    def always_crossing(v, f, name):  # type: ignore[no-untyped-def]
        raise InputError(f"{name}: the surface intersects itself (1 triangles involved)")

    monkeypatch.setattr(mesh_module, "check_no_self_intersection", always_crossing)
    edges.clear()
    with pytest.raises(RefusedError, match=r"chamber 0: the frame layer surfaces .* also with 2 finer remeshes"):
        frame_module.chamber_layer(vertices, faces, params, "chamber 0")
    assert len(edges) == frame_module.LAYER_ATTEMPTS
