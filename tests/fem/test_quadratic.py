"""Quadratic (P2) tets: finite differences, patch test, curved chamber volumes, the thick sphere."""

from __future__ import annotations

import numpy as np
import pytest
from fem_helpers import off_axis_rod, random_deformation
from radial_sphere import inflate_sphere

from pneu_ros.errors import InputError
from pneu_ros.fem import (
    ElasticModel,
    FemParams,
    QuadraticModel,
    chamber_volume,
    chamber_volume_gradient,
    chamber_volume_hessian,
    elastic_model,
    lame_parameters,
    signed_chamber_volume,
    solve_equilibrium,
)
from pneu_ros.fem.elastic import QUADRATIC_ELEMENTS
from pneu_ros.mesh import TetMesh, sphere_surface, tetrahedralize


def _curved(model: QuadraticModel, scale: float, seed: int) -> np.ndarray:
    """Node positions of a smooth deformation that also bends the edges (edge nodes off the midpoints)."""
    return random_deformation(model.mesh, scale, seed)  # type: ignore[arg-type]


@pytest.mark.parametrize("element", QUADRATIC_ELEMENTS)
@pytest.mark.parametrize("lame", ["paper", "standard"])
def test_gradient_and_hessian_match_finite_differences(ball: TetMesh, element: str, lame: str) -> None:
    rng = np.random.default_rng(1)
    model = QuadraticModel(ball, rng.uniform(1e5, 1e6, ball.n_tets), rng.uniform(0.3, 0.49, ball.n_tets), lame, element)
    x = _curved(model, 0.05, seed=2).ravel()
    assert np.all(model.det_f(x) > 0)
    gradient = model.gradient(x)
    hessian = model.hessian(x)
    direction = rng.normal(size=x.size) * 1e-3
    h = 1e-4
    fd_energy = (model.energy(x + h * direction) - model.energy(x - h * direction)) / (2 * h)
    assert fd_energy == pytest.approx(gradient @ direction, rel=1e-6)
    fd_gradient = (model.gradient(x + h * direction) - model.gradient(x - h * direction)) / (2 * h)
    np.testing.assert_allclose(fd_gradient, hessian @ direction, atol=1e-6 * np.abs(hessian @ direction).max())
    assert abs(hessian - hessian.T).max() <= 1e-12 * abs(hessian).max()
    assert model.energy_per_tet(x).sum() == pytest.approx(model.energy(x), rel=1e-12)


@pytest.mark.parametrize("element", QUADRATIC_ELEMENTS)
def test_patch_test_affine_field_is_exact(ball: TetMesh, element: str) -> None:
    # An affine motion: every Gauss point has the same F, the energy is Ψ(F) times the volume,
    # interior nodes carry no force, and with the boundary held the solve stays on it.
    model = QuadraticModel(ball, 1e6, 0.49, element=element)
    f = np.array([[1.2, 0.1, 0.0], [0.0, 0.9, 0.2], [0.1, 0.0, 1.1]])
    nodes = model.mesh.vertices @ f.T + 0.01
    mu, lam = (float(v) for v in lame_parameters(1e6, 0.49))
    j = np.linalg.det(f)
    psi = 0.5 * mu * (np.sum(f * f) - 3) - mu * np.log(j) + 0.5 * lam * np.log(j) ** 2
    assert model.energy(nodes) == pytest.approx(psi * model.rest_volumes.sum(), rel=1e-10)
    boundary = ball.boundary_vertex_mask
    interior_nodes = ~model.mesh.lift_mask(boundary)
    force = model.gradient(nodes).reshape(-1, 3)
    assert interior_nodes.sum() > boundary.size - boundary.sum()
    assert np.abs(force[interior_nodes]).max() <= 1e-9 * np.abs(force).max()
    x0 = ball.vertices @ f.T + 0.01
    x0[~boundary] += np.random.default_rng(5).normal(scale=1e-4, size=(int((~boundary).sum()), 3))  # off the field
    result = solve_equilibrium(model, fixed=boundary, x0=x0)
    assert result.converged
    np.testing.assert_allclose(result.nodes, nodes, atol=1e-12)
    np.testing.assert_allclose(result.x, nodes[: ball.n_vertices], atol=1e-12)


def test_curved_chamber_volume_derivatives_and_affine_covariance(hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    model = QuadraticModel(mesh, 1e6, 0.45)
    faces = model.mesh.lift_faces(chamber)
    assert faces.shape == (len(chamber), 6)
    # At rest the 6-node surface is the flat triangulation.
    flat_volume = chamber_volume(mesh.vertices, chamber)
    assert chamber_volume(model.mesh.vertices, faces) == pytest.approx(flat_volume, rel=1e-13)
    x = _curved(model, 0.05, seed=3)
    rng = np.random.default_rng(4)
    direction = rng.normal(size=x.size) * 1e-3
    h = 1e-4
    gradient = chamber_volume_gradient(x, faces)
    hessian = chamber_volume_hessian(x, faces)
    fd = (chamber_volume(x.ravel() + h * direction, faces) - chamber_volume(x.ravel() - h * direction, faces)) / (2 * h)
    assert fd == pytest.approx(gradient @ direction, rel=1e-8)
    fd_gradient = (chamber_volume_gradient(x.ravel() + h * direction, faces)
                   - chamber_volume_gradient(x.ravel() - h * direction, faces)) / (2 * h)
    np.testing.assert_allclose(fd_gradient, hessian @ direction, atol=1e-8 * np.abs(hessian @ direction).max())
    # The volume of a curved (quadratic) surface is a cubic polynomial integrated exactly:
    # an affine map scales it by det A whatever the curvature.
    a = np.eye(3) + 0.2 * rng.normal(size=(3, 3))
    moved = x @ a.T + np.array([0.02, -0.01, 0.03])
    assert signed_chamber_volume(moved, faces) == pytest.approx(np.linalg.det(a) * signed_chamber_volume(x, faces),
                                                                rel=1e-12)


def test_sphere_within_one_percent_at_the_palettes_poisson_ratio() -> None:
    # 3.8k tets: P2 mean dilatation measured -0.22 % at ν 0.49 (-0.16 % at 0.3); the
    # nodal-pressure tet on this mesh -30 % (and -4 % at 23.5k tets, test_equilibrium.py).
    inner, outer, youngs, nu = 7.5e-3, 10e-3, 1e5, 0.49
    pressure = 0.05 * youngs
    outer_v, outer_f = sphere_surface(outer, 2)
    inner_v, inner_f = sphere_surface(inner, 2)
    mesh = tetrahedralize(outer_v, outer_f, holes=[(inner_v, inner_f)])
    assert 3000 <= mesh.n_tets <= 5000
    chamber = inner_f + len(outer_v)
    mu, lam = lame_parameters(youngs, nu, "paper")
    radius = inflate_sphere(inner, outer, pressure, float(mu), float(lam))
    reference = (radius**3 - inner**3) / inner**3
    rest = chamber_volume(mesh.vertices, chamber)
    errors = {}
    for element in ("quadratic_mean_dilatation", "nodal_pressure"):
        result = solve_equilibrium(elastic_model(mesh, youngs, nu, element=element), [chamber], [pressure])
        assert result.converged
        errors[element] = ((result.chamber_volumes[0] - rest) / rest - reference) / reference
    assert abs(errors["quadratic_mean_dilatation"]) < 0.01
    assert errors["nodal_pressure"] < -0.1  # the same mesh, one F per tet


def test_bending_one_f_tets_are_far_too_stiff_against_the_p2_reference() -> None:
    # The rod bent by an off-axis chamber, ν 0.49, E 0.5 MPa, 40 kPa. Tip deflection measured:
    # P2 (mean dilatation) -0.588 / -0.575 / -0.612 mm at 3.4k / 6.5k / 11k tets, so about
    # -0.6 mm, converged to a few per cent (the chamber's facets change with the mesh); the
    # nodal-pressure tet -0.087 / -0.165 / -0.209 mm, 15-34 % of it: with one or two tets
    # through the 2.5 mm wall a constant-strain tet cannot bend (docs/fem.md).
    tips = {}
    for edge, element in ((3e-3, "quadratic_mean_dilatation"), (2e-3, "quadratic_mean_dilatation"),
                          (3e-3, "nodal_pressure")):
        mesh, chamber, fixed, top = off_axis_rod(edge)
        result = solve_equilibrium(elastic_model(mesh, 5e5, 0.49, element=element), [chamber], [4e4], fixed=fixed,
                                   params=FemParams(load_steps=2))
        assert result.converged
        tips[edge, element] = float((result.x[top] - mesh.vertices[top])[:, 0].mean())
    coarse, fine = tips[3e-3, "quadratic_mean_dilatation"], tips[2e-3, "quadratic_mean_dilatation"]
    assert fine < -4e-4 and coarse == pytest.approx(fine, rel=0.05)  # bends towards -x; P2 has converged
    assert 0.3 * fine < tips[3e-3, "nodal_pressure"] < 0  # the same direction, under a third of the bend


def test_quadratic_elements_are_refused_where_the_optimizer_needs_a_linear_one(ball: TetMesh) -> None:
    assert FemParams(element="quadratic").element == "quadratic"
    with pytest.raises(InputError, match="forward solves"):
        ElasticModel(ball, 1e6, 0.45, element="quadratic_mean_dilatation")
    with pytest.raises(InputError, match="fem.element"):
        elastic_model(ball, 1e6, 0.45, element="cubic")
    with pytest.raises(InputError, match="project"):
        QuadraticModel(ball, 1e6, 0.45).hessian_blocks(QuadraticModel(ball, 1e6, 0.45).mesh.vertices,
                                                       [(np.array([0]), np.array([0]))], True, "project")
