"""Neo-Hookean energy, both elements: finite-difference checks, rigid invariance, patch test, material derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from fem_helpers import random_deformation

from pneu_ros.errors import InputError
import scipy.sparse as sp

from pneu_ros.fem import ElasticModel, lame_parameters
from pneu_ros.fem.elastic import ELEMENTS
from pneu_ros.mesh import TetMesh


def test_lame_parameters_paper_and_standard() -> None:
    mu, lam = lame_parameters(1.0e6, 0.45, "paper")
    assert mu == pytest.approx(1e6 / 2.9)
    assert lam == pytest.approx(1e6 / (3 * 0.1))
    _, lam_standard = lame_parameters(1.0e6, 0.45, "standard")
    assert lam_standard == pytest.approx(1e6 * 0.45 / (1.45 * 0.1))
    with pytest.raises(InputError, match="lame"):
        lame_parameters(1.0, 0.3, "other")


@pytest.mark.parametrize("element", ELEMENTS)
def test_energy_matches_the_paper_formula_on_one_tet(element: str) -> None:
    # One tet is its own vertex patch four times over, so both elements give eq. 1 exactly.
    mesh = TetMesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]) * 1e-2, np.array([[0, 1, 2, 3]]))
    model = ElasticModel(mesh, 2.0e5, 0.3, element=element)
    f = np.array([[1.1, 0.2, 0.0], [0.05, 0.9, 0.1], [0.0, -0.1, 1.2]])
    x = mesh.vertices @ f.T
    c = f.T @ f
    mu, lam = 2.0e5 / 2.6, 2.0e5 / (3 * 0.4)
    psi = mu / 2 * (np.trace(c) - np.log(np.linalg.det(c)) - 3) + lam / 8 * np.log(np.linalg.det(c)) ** 2
    assert model.energy(x) == pytest.approx(psi * 1e-6 / 6, rel=1e-12)


@pytest.mark.parametrize("element", ELEMENTS)
@pytest.mark.parametrize("lame", ["paper", "standard"])
def test_gradient_and_hessian_match_finite_differences(ball: TetMesh, lame: str, element: str) -> None:
    rng = np.random.default_rng(1)
    youngs = rng.uniform(1e5, 1e6, ball.n_tets)
    model = ElasticModel(ball, youngs, rng.uniform(0.3, 0.49, ball.n_tets), lame=lame, element=element)
    x = random_deformation(ball, 0.1).ravel()
    energy, gradient, hessian = model.energy_gradient_hessian(x)
    direction = rng.normal(size=x.size) * 1e-3
    h = 1e-4
    fd_energy = (model.energy(x + h * direction) - model.energy(x - h * direction)) / (2 * h)
    assert fd_energy == pytest.approx(gradient @ direction, rel=1e-7)
    fd_gradient = (model.gradient(x + h * direction) - model.gradient(x - h * direction)) / (2 * h)
    np.testing.assert_allclose(fd_gradient, hessian @ direction, atol=1e-7 * np.abs(hessian @ direction).max())
    assert abs(hessian - hessian.T).max() <= 1e-12 * abs(hessian).max()
    assert energy == pytest.approx(model.energy(x))
    assert model.energy_per_tet(x).sum() == pytest.approx(energy, rel=1e-12)


def test_the_nodal_pressure_hessian_couples_each_vertex_star(ball: TetMesh) -> None:
    # Two vertices that share no tet but share a neighbour are coupled (two-ring); the linear
    # element couples only vertices of one tet.
    nodal = ElasticModel(ball, 1e6, 0.49, element="nodal_pressure_star").hessian(random_deformation(ball, 0.05))
    linear = ElasticModel(ball, 1e6, 0.49, element="linear").hessian(random_deformation(ball, 0.05))
    assert linear.nnz < nodal.nnz
    one_ring = sp.csr_matrix((np.ones(16 * ball.n_tets), (np.repeat(ball.tets, 4, axis=1).ravel(),
                                                          np.tile(ball.tets, (1, 4)).ravel())))
    two_ring = (one_ring @ one_ring).nnz
    assert nodal.nnz == 9 * two_ring


@pytest.mark.parametrize("element", ELEMENTS)
def test_material_derivatives_match_finite_differences(ball: TetMesh, element: str) -> None:
    rng = np.random.default_rng(2)
    youngs = rng.uniform(1e5, 1e6, ball.n_tets)
    poisson = rng.uniform(0.35, 0.49, ball.n_tets)
    model = ElasticModel(ball, youngs, poisson, element=element)
    x = random_deformation(ball, 0.1, seed=3)
    groups = rng.integers(0, 3, ball.n_tets)
    indicator = sp.csc_matrix((np.ones(ball.n_tets), (np.arange(ball.n_tets), groups)), shape=(ball.n_tets, 3))
    d_modulus = indicator @ sp.diags([2e4, -1e4, 3e4])
    d_poisson = indicator @ sp.diags([1e-3, 2e-3, -1e-3])
    force, energy = model.material_derivatives(x, d_modulus, d_poisson)
    assert force.shape == (3 * ball.n_vertices, 3) and energy.shape == (3,)
    h = 1e-3
    for g in range(3):
        plus = model.with_material(youngs + h * d_modulus[:, g].toarray().ravel(),
                                   poisson + h * d_poisson[:, g].toarray().ravel())
        minus = model.with_material(youngs - h * d_modulus[:, g].toarray().ravel(),
                                    poisson - h * d_poisson[:, g].toarray().ravel())
        assert (plus.energy(x) - minus.energy(x)) / (2 * h) == pytest.approx(energy[g], rel=1e-6)
        fd = (plus.gradient(x) - minus.gradient(x)) / (2 * h)
        column = force[:, g].toarray().ravel()
        np.testing.assert_allclose(column, fd, atol=1e-6 * np.abs(fd).max())
    # The modulus alone, at fixed ν: the energy is linear in E, so dE/dθ = Σ_t E_t-weighted.
    only_e, energy_e = model.material_derivatives(x, sp.csc_matrix(youngs[:, None]))
    assert energy_e[0] == pytest.approx(model.energy(x), rel=1e-10)
    gradient = model.gradient(x)
    np.testing.assert_allclose(only_e.toarray().ravel(), gradient, atol=1e-10 * np.abs(gradient).max())


def test_with_youngs_modulus_shares_the_pattern(ball: TetMesh) -> None:
    model = ElasticModel(ball, 1e5, 0.45)
    pattern = model.pattern
    other = model.with_youngs_modulus(2e5)
    assert other.pattern is pattern
    x = random_deformation(ball, 0.05)
    assert other.energy(x) == pytest.approx(2 * model.energy(x), rel=1e-12)


@pytest.mark.parametrize("element", ELEMENTS)
def test_rigid_motions_give_zero_energy_and_force(ball: TetMesh, element: str) -> None:
    model = ElasticModel(ball, 1e6, 0.45, element=element)
    rng = np.random.default_rng(4)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rotation = q * np.sign(np.linalg.det(q))
    x = ball.vertices @ rotation.T + np.array([0.3, -0.2, 0.1])
    assert abs(model.energy(x)) <= 1e-9 * model.energy(random_deformation(ball, 0.05))
    scale = np.abs(model.gradient(random_deformation(ball, 0.05))).max()
    assert np.abs(model.gradient(x)).max() <= 1e-9 * scale
    # Zero energy at rest and a positive semidefinite Hessian whose null space holds the rigid modes.
    hessian = model.hessian(ball.vertices)
    translation = np.tile([1.0, 0.0, 0.0], ball.n_vertices)
    assert np.abs(hessian @ translation).max() <= 1e-9 * abs(hessian).max()


@pytest.mark.parametrize("element", ELEMENTS)
def test_patch_test_affine_deformation_has_zero_interior_force(ball: TetMesh, element: str) -> None:
    model = ElasticModel(ball, 1e6, 0.45, element=element)
    f = np.array([[1.2, 0.1, 0.0], [0.0, 0.9, 0.2], [0.1, 0.0, 1.1]])
    x = ball.vertices @ f.T + 0.01
    gradient = model.gradient(x).reshape(-1, 3)
    interior = ~ball.boundary_vertex_mask
    assert interior.sum() > 0
    assert np.abs(gradient[interior]).max() <= 1e-9 * np.abs(gradient).max()
    # Every tet has the same F, so the energy is Ψ(F) times the total volume.
    np.testing.assert_allclose(model.deformation_gradients(x), np.broadcast_to(f, (ball.n_tets, 3, 3)), atol=1e-12)
    per_volume = model.energy_per_tet(x) / ball.volumes
    np.testing.assert_allclose(per_volume, per_volume[0], rtol=1e-10)


@pytest.mark.parametrize("element", ELEMENTS)
def test_projected_hessian_is_positive_semidefinite(ball: TetMesh, element: str) -> None:
    model = ElasticModel(ball, 1e6, 0.45, element=element)
    x = random_deformation(ball, 0.4, seed=5)
    assert np.all(model.det_f(x) > 0)
    exact = model.hessian(x).toarray()
    assert np.linalg.eigvalsh(exact).min() < 0  # the deformation is large enough to matter
    full = model.hessian(x, projection="project").toarray()
    assert np.linalg.eigvalsh(full).min() >= -1e-9 * np.abs(full).max()


def test_inverted_tets_are_refused_and_cost_infinite_energy(ball: TetMesh) -> None:
    model = ElasticModel(ball, 1e6, 0.45)
    x = ball.vertices * np.array([1.0, 1.0, -1.0])
    assert model.energy(x) == np.inf
    with pytest.raises(InputError, match="inverted"):
        model.gradient(x)
    with pytest.raises(InputError, match="positions"):
        model.energy(np.zeros(5))


def test_material_errors(ball: TetMesh) -> None:
    with pytest.raises(InputError, match="youngs_modulus"):
        ElasticModel(ball, 0.0, 0.45)
    with pytest.raises(InputError, match="youngs_modulus"):
        ElasticModel(ball, np.full(ball.n_tets, -1.0), 0.45)
    with pytest.raises(InputError, match="poisson_ratio"):
        ElasticModel(ball, 1e6, 0.5)
    with pytest.raises(InputError, match="poisson_ratio"):
        ElasticModel(ball, 1e6, -1.0)


def test_unknown_element_and_nodal_lambda_errors(ball: TetMesh) -> None:
    with pytest.raises(InputError, match="fem.element"):
        ElasticModel(ball, 1e6, 0.45, element="quadratic")
    with pytest.raises(InputError, match="lambda"):
        ElasticModel(ball, 1e6, -0.2, lame="standard")
