"""Quad layout fitting: T-junction edge splitting and the per-chamber stripe spacing search."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.design.frame.quads import QuadLayout, split_long_edges
from pneu_ros.design.chambers import ChamberParams, build_chamber_layout
from pneu_ros.design.frame import FrameParams, build_frame_from_layout
from pneu_ros.design.scenes import make_scene
from pneu_ros.errors import InputError

MM = 1e-3


def _flat_square(size: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat (n+1) x (n+1) grid in z = 0, two triangles per cell."""
    x = np.linspace(0.0, size, n + 1)
    xx, yy = np.meshgrid(x, x, indexing="ij")
    vertices = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return vertices, faces


def _contains(vertices: np.ndarray, faces: np.ndarray, face: int, point: np.ndarray) -> bool:
    p0, p1, p2 = vertices[faces[face]][:, :2]
    m = np.column_stack([p1 - p0, p2 - p0])
    u, v = np.linalg.solve(m, point[:2] - p0)
    return bool(min(u, v, 1 - u - v) >= -1e-9)


def _straight_layout(vertices: np.ndarray, faces: np.ndarray, lines: list[tuple[float, float, float]]) -> QuadLayout:
    """One quad edge per (y, x0, x1) line, with irregular stations like triangle crossings."""
    rng = np.random.default_rng(3)
    nodes, edges, polylines, arcs = [], [], [], []
    for y, x0, x1 in lines:
        inner = np.sort(rng.uniform(x0, x1, 7))
        xs = np.concatenate([[x0], inner, [x1]])
        line = np.stack([xs, np.full_like(xs, y), np.zeros_like(xs)], axis=1)
        edges.append((len(nodes), len(nodes) + 1))
        nodes += [line[0], line[-1]]
        polylines.append(line)
        arcs.append(x1 - x0)
    nodes_a = np.array(nodes)
    centroid = vertices[faces].mean(axis=1)
    nearest = lambda p: int(np.argmin(np.linalg.norm(centroid - p, axis=1)))  # noqa: E731
    mids = np.array([p[len(p) // 2] for p in polylines])
    return QuadLayout(vertices=nodes_a, vertex_face=np.array([nearest(p) for p in nodes_a]),
                      edges=np.array(edges), edge_family=(np.arange(len(lines)) % 2).astype(np.int8),
                      edge_arc_length=np.array(arcs), edge_mid_face=np.array([nearest(p) for p in mids]),
                      edge_mid_point=mids, edge_polylines=tuple(polylines))


def test_split_long_edges_cuts_only_where_the_pieces_fit_the_band() -> None:
    vertices, faces = _flat_square(30 * MM, 15)
    # 10 mm -> two 5 mm pieces (in band); 8 mm -> two 4 mm pieces (below 4.2 mm): left alone;
    # 15 mm -> two 7.5 mm pieces; 6 mm: already in band.
    layout = _straight_layout(vertices, faces, [(5 * MM, 1 * MM, 11 * MM), (10 * MM, 1 * MM, 9 * MM),
                                                (15 * MM, 2 * MM, 17 * MM), (20 * MM, 3 * MM, 9 * MM)])
    out = split_long_edges(layout, vertices, faces, 6 * MM, 0.3)
    chord = np.linalg.norm(out.vertices[out.edges[:, 1]] - out.vertices[out.edges[:, 0]], axis=1)
    assert len(out.edges) == 6 and len(out.vertices) == len(layout.vertices) + 2
    np.testing.assert_allclose(np.sort(chord / MM), [5, 5, 6, 7.5, 7.5, 8], atol=1e-9)
    # The new quad vertices sit on the line at its arc middle, in the faces recorded for them.
    new = out.vertices[len(layout.vertices):]
    np.testing.assert_allclose(new / MM, [[6, 5, 0], [9.5, 15, 0]], atol=1e-9)
    for q in range(len(out.vertices)):
        assert _contains(vertices, faces, int(out.vertex_face[q]), out.vertices[q])
    for e in range(len(out.edges)):
        line = out.edge_polylines[e]
        np.testing.assert_allclose(line[0], out.vertices[out.edges[e, 0]], atol=1e-12)
        np.testing.assert_allclose(line[-1], out.vertices[out.edges[e, 1]], atol=1e-12)
        assert out.edge_arc_length[e] == pytest.approx(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())
        assert _contains(vertices, faces, int(out.edge_mid_face[e]), out.edge_mid_point[e])
    # Pieces keep their line's family; the unsplit 8 mm edge keeps its own data.
    assert sorted(out.edge_family.tolist()) == sorted([0, 0, 1, 0, 0, 1])
    kept = np.flatnonzero(np.isclose(chord, 8 * MM))[0]
    assert out.edge_polylines[kept] is layout.edge_polylines[1]


def test_split_long_edges_returns_the_layout_when_nothing_is_too_long() -> None:
    vertices, faces = _flat_square(30 * MM, 15)
    layout = _straight_layout(vertices, faces, [(5 * MM, 1 * MM, 7 * MM), (10 * MM, 1 * MM, 8.7 * MM)])
    assert split_long_edges(layout, vertices, faces, 6 * MM, 0.3) is layout


@pytest.mark.parametrize(("key", "value"), [("spacing_search", 1.0), ("spacing_search", -0.1),
                                            ("spacing_search_step", 0.0)])
def test_bad_search_parameters_are_refused(key: str, value: float) -> None:
    with pytest.raises(InputError, match=f"frame.{key}: must"):
        FrameParams(**{key: value})


def _check_search_records(frame) -> None:  # type: ignore[no-untyped-def]
    params = frame.params
    for search in frame.metrics["spacing_search"]:
        tried = search["tried"]
        assert tried[0]["factor"] == 1.0
        assert tried[-1]["factor"] == search["factor"]
        assert all(abs(r["factor"] - 1.0) <= params.spacing_search + 1e-12 for r in tried)

        def meets(r: dict) -> bool:  # type: ignore[type-arg]
            return r["share"] >= params.length_share_target and r["angle_deg"] <= params.angle_target_deg

        # Nearest spacing first: every candidate tried before the chosen one missed a target.
        assert not any(meets(r) for r in tried[:-1])
        # Candidates are tried in order of their distance from the requested spacing.
        distance = [abs(r["factor"] - 1.0) for r in tried]
        assert distance == sorted(distance)


@pytest.fixture(scope="module")
def breathing_frame():  # type: ignore[no-untyped-def]
    # The frog at paper size: its small throat chamber is mostly walled in by the rigid body,
    # so its frame is about a dozen edges (the case the spacing search and the splits are for).
    scene = make_scene("breathing")
    layout = build_chamber_layout(scene.rest_vertices, scene.faces, scene.targets, target_names=scene.target_names,
                                  params=ChamberParams(max_tet_volume=scene.max_tet_volume or 0.0))
    return build_frame_from_layout(layout, FrameParams())


def test_breathing_frame_edges_meet_the_length_and_angle_targets(breathing_frame) -> None:  # type: ignore[no-untyped-def]
    frame = breathing_frame
    params = frame.params
    built = frame.edge_group >= 0
    assert built.sum() >= 8
    # Recomputed from the geometry of the frame edges actually built (struts), against l_e itself.
    chord = np.linalg.norm(frame.node_surface[frame.edges[built, 1]] - frame.node_surface[frame.edges[built, 0]],
                           axis=1)
    assert np.mean(np.abs(chord / params.edge_length - 1.0) <= params.length_tolerance) >= params.length_share_target
    assert frame.metrics["mean_angle_deg"] <= params.angle_target_deg
    _check_search_records(frame)
    # Each chamber's record matches the frame built from it.
    record = frame.metrics["spacing_search"][0]
    assert record["n_measured"] == int((built & (frame.edge_chamber == 0)).sum())


def test_search_keeps_the_requested_spacing_when_it_meets_the_targets() -> None:
    from synthetic_layout import make_synthetic_layout

    frame = build_frame_from_layout(make_synthetic_layout("stretch"))
    _check_search_records(frame)
    assert frame.metrics["stripe_spacing_factor"] == [1.0]
    off = build_frame_from_layout(make_synthetic_layout("stretch"), FrameParams(spacing_search=0.0))
    assert off.metrics["spacing_search"][0]["tried"] == [frame.metrics["spacing_search"][0]["tried"][0]]


def test_the_stripe_pattern_does_not_depend_on_the_sign_the_eigen_solver_returns(monkeypatch) -> None:
    """An eigenvector's sign is arbitrary (ARPACK's followed the BLAS thread count); a flipped
    one would shift every stripe by half a period and lay the frame out anew."""
    import scipy.sparse.linalg as spla

    from pneu_ros.design.frame import quads
    from pneu_ros.mesh.primitives import cylinder_surface

    vertices, faces = cylinder_surface(0.01, 0.03, 0.002)
    # Lines around the cylinder (the tangent e_z x n of each vertex).
    radial = vertices * np.array([1.0, 1.0, 0.0])
    line_field = np.cross(np.array([0.0, 0.0, 1.0]), radial)
    norms = np.linalg.norm(line_field, axis=1)
    line_field = np.where(norms[:, None] > 1e-9, line_field / np.maximum(norms, 1e-300)[:, None], [1.0, 0.0, 0.0])
    phase, _, _ = quads.stripe_phase(vertices, faces, line_field, 0.004)
    solve = spla.eigsh

    def flipped(*args, **kwargs):  # type: ignore[no-untyped-def]
        values, vectors = solve(*args, **kwargs)
        return values, -vectors

    monkeypatch.setattr(quads.spla, "eigsh", flipped)
    flipped_phase, _, _ = quads.stripe_phase(vertices, faces, line_field, 0.004)
    assert np.allclose(np.exp(1j * flipped_phase), np.exp(1j * phase), atol=1e-9)
