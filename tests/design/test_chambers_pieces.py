"""Pieces of the chamber construction that need no FEM: clustering, descriptors, merging,
strain-direction checks, input validation and surface reconstruction."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pneu_ros.config import build_params, load_design_config
from pneu_ros.design.chambers.clusters import (cluster_volume_changes, descriptor_components,
                                               merge_small_clusters, volume_descriptors)
from pneu_ros.design.chambers import (ChamberParams, anchored_vertices, boundary_facet_owners,
                                      chamber_clusters, check_strain_directions, validate_inputs,
                                      violated_facets)
from pneu_ros.design.chambers.rigid import (adjacency_matrix, greedy_clusters, rigid_cluster_mask, rigid_patches,
                                   tet_adjacency, triangle_adjacency)
from pneu_ros.design.scenes import make_scene
from pneu_ros.mesh import tet_deformation_gradients
from pneu_ros.design.chambers.surfaces import (SurfaceParams, contour_chambers, rasterize_labels, refine_thickness,
                                      wall_clearance)
from pneu_ros.errors import InputError, RefusedError
from pneu_ros.mesh import check_no_self_intersection, tetrahedralize, validate_surface
from pneu_ros.mesh.surface_strain import triangle_deformation_gradients
from pneu_ros.mesh.labels import ChamberLabel


def chain(n: int):  # type: ignore[no-untyped-def]
    pairs = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    return pairs, adjacency_matrix(pairs, n)


# ---------------------------------------------------------------- rigid regions


def test_config_section_equals_dataclass_defaults() -> None:
    section = load_design_config()["chambers"]
    assert build_params(ChamberParams, section, "chambers") == ChamberParams()
    assert set(section) == {f.name for f in dataclasses.fields(ChamberParams)}


def test_out_of_range_parameters_are_refused_naming_the_key() -> None:
    with pytest.raises(InputError, match=r"chambers.wall_thickness: must be > 0, got -0.001"):
        ChamberParams(wall_thickness=-1e-3)
    with pytest.raises(InputError, match=r"chambers.poisson_ratio: must lie in \(-1, 0.5\)"):
        ChamberParams(poisson_ratio=0.5)


def test_greedy_clusters_split_at_a_jump_and_repeat_with_the_seed() -> None:
    n = 40
    gradients = np.repeat(np.eye(3)[None], n, axis=0)
    gradients[20:] *= 1.5  # ||F_l - F_m||^2 = 3 * 0.25 > 0.03
    gradients[:20] += np.linspace(0, 0.05, 20)[:, None, None] * np.eye(3)  # drift below the threshold
    _, graph = chain(n)
    labels = greedy_clusters(gradients, graph, 0.03, seed=3)
    assert len(np.unique(labels[:20])) == 1 and len(np.unique(labels[20:])) == 1
    assert labels[0] != labels[-1]
    assert np.array_equal(labels, greedy_clusters(gradients, graph, 0.03, seed=3))


def test_greedy_clusters_compare_with_the_seed_not_the_neighbour() -> None:
    """A slow ramp is cut into several clusters even though neighbours differ by little."""
    n = 200
    gradients = np.repeat(np.eye(3)[None], n, axis=0) * np.linspace(1.0, 2.0, n)[:, None, None]
    _, graph = chain(n)
    labels = greedy_clusters(gradients, graph, 0.03, seed=0)
    assert labels.max() + 1 >= 5
    for c in range(labels.max() + 1):  # each cluster is a contiguous run
        members = np.flatnonzero(labels == c)
        assert np.array_equal(members, np.arange(members[0], members[-1] + 1))


def test_rigid_cluster_mask_accepts_rotations_only() -> None:
    rotation = Rotation.from_euler("xyz", [30, 10, 5], degrees=True).as_matrix()
    gradients = np.stack([rotation] * 5 + [rotation @ np.diag([1.02, 1, 1])] * 5)
    labels = np.array([0] * 5 + [1] * 5)
    assert np.array_equal(rigid_cluster_mask(gradients, labels, 0.01), [True] * 5 + [False] * 5)
    # Compression is measured through 1 / sigma_min.
    squeezed = np.stack([np.diag([0.995, 1, 1])] * 3)
    assert rigid_cluster_mask(squeezed, np.zeros(3, dtype=np.int64), 0.01).all()
    assert not rigid_cluster_mask(squeezed * 0.98, np.zeros(3, dtype=np.int64), 0.01).any()


def test_rigid_patches_find_the_flat_end_a_bend_only_rotates() -> None:
    """The paper's greedy clusters grow from a bent box's top face into its strained sides, so
    their mean F is no rotation; the patch rule finds the top face (and the side the bend keeps
    at its length), and leaves the stretched side alone."""
    from user_corpus import bent_box

    box = bent_box()
    rest, target, faces = box.rest * 1e-3, box.targets[0] * 1e-3, box.faces
    gradients = triangle_deformation_gradients(rest, target, faces)
    graph = adjacency_matrix(triangle_adjacency(faces), len(faces))
    centre = rest[faces].mean(axis=1)
    top, kept, stretched = centre[:, 2] > 0.0599, centre[:, 0] > 0.0149, centre[:, 0] < -0.0149
    clustered = rigid_cluster_mask(gradients, greedy_clusters(gradients, graph, 0.03, 0), 0.01)
    assert not clustered[top].any()
    patches = rigid_patches(gradients, graph, rest, faces, 0.01, 1.44e-4)
    assert patches[top].all() and patches[kept].all() and not patches[stretched].any()
    # A patch below the area is left out (the whole box is 9e-3 m^2).
    assert not rigid_patches(gradients, graph, rest, faces, 0.01, 9.1e-3).any()


def test_deformation_gradients_of_tets_and_triangles() -> None:
    rng = np.random.default_rng(0)
    rest = rng.normal(size=(4, 3))
    affine = np.array([[1.1, 0.2, 0], [0, 0.9, 0.1], [0.05, 0, 1.3]])
    tets = np.array([[0, 1, 2, 3]])
    assert np.allclose(tet_deformation_gradients(rest, rest @ affine.T, tets)[0], affine)
    rotation = Rotation.from_euler("z", 40, degrees=True).as_matrix()
    tri = np.array([[0, 1, 2]])
    f_rot = triangle_deformation_gradients(rest, rest @ rotation.T + 1.0, tri)[0]
    assert np.allclose(f_rot, rotation)
    flat = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    stretched = flat * [2.0, 1.0, 1.0]
    assert np.allclose(np.linalg.svd(triangle_deformation_gradients(flat, stretched, tri)[0], compute_uv=False),
                       [2, 1, 1])


def test_adjacency_of_tets_and_triangles() -> None:
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4], [5, 6, 7, 8]])
    assert sorted(map(tuple, tet_adjacency(tets))) == [(0, 1)]
    faces = np.array([[0, 1, 2], [2, 1, 3], [4, 5, 6]])
    assert sorted(map(tuple, triangle_adjacency(faces))) == [(0, 1)]
    owners = boundary_facet_owners(tets, np.array([[3, 2, 4], [5, 8, 7]]), 9)
    assert owners.tolist() == [1, 2]


# ---------------------------------------------------------------- chamber candidates


def test_volume_descriptors_follow_the_paper() -> None:
    changes = np.array([[0.3, 0.1, -0.2], [-0.1, -0.1, -0.1], [0.0, 0.2, 0.25]])
    assert volume_descriptors(changes).tolist() == [[1, 0, -1], [-1, -1, -1], [0, 0, 1]]
    # With a margin, a near tie has no 1 entry.
    volumes = np.ones(3)
    assert volume_descriptors(changes, volumes, 0.1).tolist() == [[1, 0, -1], [-1, -1, -1], [0, 0, 0]]
    # K = 1: 1 when the relative gain exceeds the margin.
    assert volume_descriptors(np.array([[0.01], [0.05]]), np.ones(2), 0.02).tolist() == [[0], [1]]


def test_descriptor_components_split_isolated_regions() -> None:
    descriptor = np.array([[1], [1], [-1], [1], [1], [1]], dtype=np.int8)
    pairs, _ = chain(6)
    active = np.array([True, True, True, True, False, True])
    labels = descriptor_components(descriptor, pairs, active)
    assert labels[4] == -1
    assert labels[0] == labels[1] and len({labels[0], labels[2], labels[3], labels[5]}) == 4


def test_merge_small_clusters_into_the_largest_neighbour() -> None:
    # Clusters along a chain: A(10) s(1) B(20) t(1)  u(1, isolated)
    labels = np.array([0] * 10 + [1] + [2] * 20 + [3] + [-1] + [4])
    volumes = np.ones(len(labels))
    pairs, _ = chain(len(labels))
    pairs = pairs[~np.isin(pairs, [32]).any(axis=1)]  # tet 32 (-1) cuts the chain before u
    merged, roots = merge_small_clusters(labels, volumes, pairs, 0.1)
    assert merged[10] == merged[11]  # s joins B (the larger neighbour), not A
    assert merged[31] == merged[11]  # t joins B
    assert merged[0] != merged[11]
    assert merged[32] == -1
    assert merged[33] not in (merged[0], merged[11])  # u has no neighbour and stays
    assert len(roots) == merged.max() + 1 and 2 in roots.tolist()


def test_chamber_clusters_keep_gaining_regions_and_refuse_otherwise() -> None:
    n = 30
    pairs, _ = chain(n)
    volumes = np.full(n, 1e-9)
    changes = np.zeros((n, 1))
    changes[:15, 0] = 0.2e-9  # gains 20 %
    changes[15:, 0] = -0.1e-9
    labels, chamber_volumes, relative = chamber_clusters(volumes, changes, pairs, np.zeros(n, bool), ChamberParams())
    assert np.all(labels[:15] == 0) and np.all(labels[15:] == -1)
    assert chamber_volumes.tolist() == pytest.approx([15e-9]) and relative[0, 0] == pytest.approx(0.2)
    rigid = np.zeros(n, bool)
    rigid[:3] = True
    labels, _, _ = chamber_clusters(volumes, changes, pairs, rigid, ChamberParams())
    assert np.all(labels[:3] == -2)
    with pytest.raises(RefusedError, match="no region gains volume"):
        chamber_clusters(volumes, np.full((n, 1), 0.001e-9), pairs, np.zeros(n, bool), ChamberParams())
    with pytest.raises(RefusedError, match="every tet is rigid"):
        chamber_clusters(volumes, changes, pairs, np.ones(n, bool), ChamberParams())
    volume, change = cluster_volume_changes(np.zeros(n, dtype=np.int64), volumes, changes)
    assert change[0, 0] == pytest.approx(changes.sum())


# ---------------------------------------------------------------- strain directions


def _grid_patch():  # type: ignore[no-untyped-def]
    """A closed surface for the strain checks: the coarse 40 mm cube scene's grid."""
    scene = make_scene("twist-cube", coarse=True)
    return scene.rest_vertices, scene.faces


def test_violated_facets_use_the_cross_of_principal_directions() -> None:
    rest, faces = _grid_patch()
    along_x = rest * [1.2, 1.0, 1.0]
    along_y = rest * [1.0, 1.2, 1.0]
    shear = rest.copy()
    shear[:, 0] += 0.3 * rest[:, 1]  # principal directions at about 45 degrees on z faces
    params = ChamberParams()
    top = np.abs(rest[faces].mean(axis=1)[:, 2] - rest[:, 2].max()) < 1e-9
    # x and y stretches share the same cross of directions.
    assert not violated_facets(rest, (along_x, along_y), faces, 20.0, 1e-3)[top].any()
    assert violated_facets(rest, (along_x, shear), faces, 20.0, 1e-3)[top].all()
    # Nothing is violated with one target, and an isotropic facet has no direction.
    assert check_strain_directions(rest, (along_x,), faces, params) == 0.0
    assert not violated_facets(rest, (rest * 1.1, shear), faces, 20.0, 1e-3).any()


def test_violated_share_above_the_limit_is_refused() -> None:
    rest, faces = _grid_patch()
    along_z = rest * [1.0, 1.0, 1.3]
    twisted = rest.copy()
    angle = np.radians(25) * (rest[:, 2] - rest[:, 2].min()) / np.ptp(rest[:, 2])
    twisted[:, 0] = rest[:, 0] * np.cos(angle) - rest[:, 1] * np.sin(angle)
    twisted[:, 1] = rest[:, 0] * np.sin(angle) + rest[:, 1] * np.cos(angle)
    with pytest.raises(RefusedError, match=r"\d+\.\d % of the surface area .* 20 degrees"):
        check_strain_directions(rest, (along_z, twisted), faces, ChamberParams())
    lenient = ChamberParams(max_violated_share=0.99)
    share = check_strain_directions(rest, (along_z, twisted), faces, lenient)
    assert 0.2 < share < 0.99


# ---------------------------------------------------------------- inputs


def test_validate_inputs_errors() -> None:
    scene = make_scene("cylinder-stretch", coarse=True)
    rest, faces = scene.rest_vertices, scene.faces
    validate_inputs(rest, faces, scene.targets)
    with pytest.raises(InputError, match="at least one target"):
        validate_inputs(rest, faces, [])
    n = len(rest)
    with pytest.raises(InputError, match=rf"b\.obj: has {n - 1} vertices, but rest has {n}"):
        validate_inputs(rest, faces, [rest, rest[:-1]], target_names=["a.obj", "b.obj"])
    other = faces.copy()
    other[7] = other[7][[1, 2, 0]][::-1]
    with pytest.raises(InputError, match=r"t\.obj: face 7 is .* but rest has"):
        validate_inputs(rest, faces, [rest], target_names=["t.obj"], target_faces=[other])
    with pytest.raises(InputError, match=r"t\.obj: has 10 faces"):
        validate_inputs(rest, faces, [rest], target_names=["t.obj"], target_faces=[faces[:10]])
    bad = scene.targets[0].copy()
    bad[3] = np.nan
    with pytest.raises(InputError, match="target 0: 1 vertices are not finite"):
        validate_inputs(rest, faces, [bad])
    with pytest.raises(InputError, match="rest: not watertight"):
        validate_inputs(rest, faces[1:], [rest])
    with pytest.raises(InputError, match="oriented inward"):
        validate_inputs(rest, faces[:, ::-1], [rest])
    flat = rest.copy()
    flat[faces[0, 1]] = flat[faces[0, 0]]
    with pytest.raises(InputError, match="degenerate"):
        validate_inputs(rest, faces, [flat])


def test_anchored_vertices_with_tolerance_and_selector() -> None:
    scene = make_scene("cylinder-stretch", coarse=True)
    fixed = anchored_vertices(scene.rest_vertices, scene.targets, 1e-6)
    z = scene.rest_vertices[:, 2]
    assert fixed[z < 1e-9].all() and not fixed[z > z.max() - 1e-9].any()
    selector = np.zeros(len(z), bool)
    selector[z > z.max() - 1e-9] = True
    assert (anchored_vertices(scene.rest_vertices, scene.targets, 1e-6, selector) == (fixed | selector)).all()
    with pytest.raises(InputError, match=f"fixed: expected a mask of {len(z)}"):
        anchored_vertices(scene.rest_vertices, scene.targets, 1e-6, selector[:5])


# ---------------------------------------------------------------- chamber surfaces


@pytest.fixture(scope="module")
def box_with_two_clusters():  # type: ignore[no-untyped-def]
    """A 60 x 36 x 36 mm box whose tets are labelled by x: two adjacent chamber regions."""
    import trimesh

    box = trimesh.creation.box(extents=[0.06, 0.036, 0.036])
    box = box.subdivide().subdivide()
    vertices, faces = np.asarray(box.vertices), np.asarray(box.faces, dtype=np.int64)
    mesh = tetrahedralize(vertices, faces, max_volume=2e-8)
    centroids = mesh.vertices[mesh.tets].mean(axis=1)
    labels = np.where(centroids[:, 0] < 0, 0, 1)
    return mesh, labels, (vertices, faces)


def test_surfaces_are_watertight_and_keep_the_wall_thickness(box_with_two_clusters) -> None:  # type: ignore[no-untyped-def]
    mesh, labels, outer = box_with_two_clusters
    params = SurfaceParams()
    origin, grid, inside = rasterize_labels(mesh.vertices, mesh.tets, labels, outer, params.grid_spacing, 0.01)
    surfaces = contour_chambers(origin, grid, inside, 2, params)
    assert all(s is not None for s in surfaces)
    refined, clearance, _ = refine_thickness(surfaces, outer, params)  # type: ignore[arg-type]
    assert clearance >= params.wall_thickness
    for k, (v, f) in enumerate(refined):
        validate_surface(v, f, f"chamber {k}")
        check_no_self_intersection(v, f, f"chamber {k}")
    for clear, _ in wall_clearance(refined, outer):
        assert clear.min() >= params.wall_thickness
    # The two chambers stay on their own sides of the x = 0 wall.
    left, right = refined[0][0][:, 0].max(), refined[1][0][:, 0].min()
    assert left < 0 < right


def test_refinement_pushes_a_too_close_chamber_inward(box_with_two_clusters) -> None:  # type: ignore[no-untyped-def]
    import trimesh

    _, _, outer = box_with_two_clusters
    params = SurfaceParams()
    # A sphere 4 mm from the box's +y face (the box spans +-18 mm): too close.
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.008)
    v = np.asarray(sphere.vertices) + [0.0, 0.006, 0.0]
    f = np.asarray(sphere.faces, dtype=np.int64)
    before = wall_clearance([(v, f)], outer)[0][0].min()
    assert before < 0.0045
    refined, clearance, iterations = refine_thickness([(v, f)], outer, params)
    assert clearance >= params.wall_thickness and iterations >= 1
    validate_surface(*refined[0], "refined sphere")
    check_no_self_intersection(*refined[0], "refined sphere")


def test_soft_reach_gives_chambers_the_undecided_band_between_them(box_with_two_clusters) -> None:  # type: ignore[no-untyped-def]
    # Two chamber regions with a 16 mm band of soft tets (no decisive target) between them, as a
    # bar bent either way has along its middle: the band is room for both chambers.
    import trimesh

    mesh, _, outer = box_with_two_clusters
    centroids = mesh.vertices[mesh.tets].mean(axis=1)
    labels = np.where(centroids[:, 0] < -0.008, 0, np.where(centroids[:, 0] > 0.008, 1, ChamberLabel.SOFT))
    volumes, extents = {}, {}
    for reach in (0.0, 6e-3):
        params = SurfaceParams(soft_reach=reach)
        origin, grid, inside = rasterize_labels(mesh.vertices, mesh.tets, labels, outer, params.grid_spacing, 0.01)
        refined, clearance, _ = refine_thickness(contour_chambers(origin, grid, inside, 2, params), outer,  # type: ignore[arg-type]
                                                 params)
        assert clearance >= params.wall_thickness
        volumes[reach] = [trimesh.Trimesh(v, f).volume for v, f in refined]
        extents[reach] = (refined[0][0][:, 0].max(), refined[1][0][:, 0].min())
    # Without reach each chamber ends near its own region's edge at 8 mm...
    assert extents[0.0][0] < -0.006 and extents[0.0][1] > 0.006
    # ... with it, each reaches into the band (the walls between them measured above) and stays
    # on its side of the middle, and gains volume.
    assert -0.006 < extents[6e-3][0] < 0 < extents[6e-3][1] < 0.006
    assert all(big > 1.2 * small for big, small in zip(volumes[6e-3], volumes[0.0], strict=True))


def test_soft_reach_does_not_take_always_rigid_room(box_with_two_clusters) -> None:  # type: ignore[no-untyped-def]
    mesh, _, outer = box_with_two_clusters
    centroids = mesh.vertices[mesh.tets].mean(axis=1)
    labels = np.where(centroids[:, 0] < -0.008, 0, ChamberLabel.ALWAYS_RIGID)
    surfaces = []
    for reach in (0.0, 6e-3):
        params = SurfaceParams(soft_reach=reach)
        origin, grid, inside = rasterize_labels(mesh.vertices, mesh.tets, labels, outer, params.grid_spacing, 0.01)
        surfaces.append(contour_chambers(origin, grid, inside, 1, params)[0])
    assert surfaces[0] is not None and surfaces[1] is not None
    assert np.array_equal(surfaces[0][0], surfaces[1][0])


def test_a_region_too_thin_for_its_walls_gives_no_surface(box_with_two_clusters) -> None:  # type: ignore[no-untyped-def]
    mesh, _, outer = box_with_two_clusters
    centroids = mesh.vertices[mesh.tets].mean(axis=1)
    labels = np.where(centroids[:, 1] > 0.014, 0, -1)  # a 4 mm layer under the +y face
    params = SurfaceParams()
    origin, grid, inside = rasterize_labels(mesh.vertices, mesh.tets, labels, outer, params.grid_spacing, 0.01)
    assert contour_chambers(origin, grid, inside, 1, params) == [None]


def test_wall_thickness_parameter_is_respected(box_with_two_clusters) -> None:  # type: ignore[no-untyped-def]
    mesh, labels, outer = box_with_two_clusters
    params = SurfaceParams(wall_thickness=4e-3)
    origin, grid, inside = rasterize_labels(mesh.vertices, mesh.tets, labels, outer, params.grid_spacing, 0.01)
    surfaces, clearance, _ = refine_thickness(contour_chambers(origin, grid, inside, 2, params), outer,  # type: ignore[arg-type]
                                              params)
    assert 4e-3 <= clearance < 6e-3
    assert math.isfinite(clearance)


def test_equal_gains_in_every_target_are_refused_with_the_reason() -> None:
    n = 30
    pairs, _ = chain(n)
    volumes = np.full(n, 1e-9)
    changes = np.full((n, 2), 0.1e-9)  # 10 % in both targets: no target is decisive
    with pytest.raises(RefusedError, match="about equally in every target"):
        chamber_clusters(volumes, changes, pairs, np.zeros(n, bool), ChamberParams())
    changes[:, 1] = 0.0
    labels, _, relative = chamber_clusters(volumes, changes, pairs, np.zeros(n, bool), ChamberParams())
    assert np.all(labels == 0) and np.argmax(relative[0]) == 0


def test_touching_chambers_of_one_target_are_united_unless_disabled() -> None:
    # A chain: tets 0-9 inflate towards target 0 (D = (1, -1)); tets 10-12 (D = (0, 1)) and
    # 13-15 (D = (-1, 1)) are different descriptor components, touching, that both inflate
    # most towards target 1; the rest shrinks.
    n = 40
    pairs, _ = chain(n)
    volumes = np.full(n, 1e-9)
    volumes[10:13] = 5e-9  # big tets: V_r above 0.02 on their own, so V_r merging leaves them
    changes = np.full((n, 2), -0.05e-9)
    changes[:10, 0] = 0.2e-9
    changes[10:13, 0] = 0.5e-9 * 0.05
    changes[10:13, 1] = 0.5e-9 * 0.3  # most towards target 1 ...
    changes[13:16, 1] = 0.3e-9  # ... as is this region, which touches it
    labels, chamber_volumes, relative = chamber_clusters(volumes, changes, pairs, np.zeros(n, bool),
                                                         ChamberParams(merge_same_target=False))
    assert len(chamber_volumes) == 3
    united, united_volumes, united_relative = chamber_clusters(volumes, changes, pairs, np.zeros(n, bool),
                                                               ChamberParams())
    assert len(united_volumes) == 2
    assert len(set(united[10:16].tolist())) == 1 and united[10] >= 0
    assert united[0] != united[10]
    assert np.argmax(united_relative[united[10]]) == 1
    assert sum(united_volumes) == pytest.approx(sum(chamber_volumes))


def test_a_region_whose_smoothed_contour_is_empty_gives_no_surface() -> None:
    # A 6 x 7 x 7 voxel block survives the erosion test but its smoothed indicator never
    # reaches 1/2, so marching cubes returns no triangle (this crashed Taubin smoothing).
    labels = np.full((40, 40, 40), -1, dtype=np.int64)
    labels[15:21, 15:22, 15:22] = 0
    labels[5:13, 5:35, 25:35] = 1  # and a real chamber next to it still gets its surface
    inside = np.zeros(labels.shape, dtype=bool)
    inside[1:-1, 1:-1, 1:-1] = True
    params = SurfaceParams(wall_thickness=2e-3, grid_spacing=1e-3, smoothing_sigma=2e-3, thickness_margin=0.0)
    surfaces = contour_chambers(np.zeros(3), labels, inside, 2, params)
    assert surfaces[0] is None
    assert surfaces[1] is not None
    validate_surface(*surfaces[1], "chamber 1")
