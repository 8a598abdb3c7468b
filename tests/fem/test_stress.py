"""Principal stretch and Cauchy stress against a hand-computed uniaxial tension (issue 17)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from pneu_ros.fem import ElasticModel, lame_parameters
from pneu_ros.fem.stress import largest_stretch_and_stress, largest_stretch_gradient, principal_stretches
from pneu_ros.mesh import cylinder_surface, tetrahedralize
from pneu_ros.mesh.tetmesh import edge_matrices, tet_deformation_gradients

E, NU, STRETCH = 1.0e6, 0.49, 1.5


def uniaxial_state(lame: str) -> tuple[float, float, float]:
    """``(lateral stretch, σ_11 Pa, σ_22 Pa)`` of the paper's Neo-Hookean energy stretched by
    STRETCH along x with the lateral stress zero, from σ = (μ(FFᵀ - I) + λ log J I) / J."""
    mu, lam = (float(v) for v in lame_parameters(E, NU, lame))

    def lateral_stress(t: float) -> float:
        return mu * (t * t - 1.0) + lam * np.log(STRETCH * t * t)

    t = brentq(lateral_stress, 0.3, 1.0)
    j = STRETCH * t * t
    return t, (mu * (STRETCH**2 - 1.0) + lam * np.log(j)) / j, lateral_stress(t) / j


@pytest.mark.parametrize("element", ["linear", "nodal_pressure"])
def test_uniaxial_tension_matches_the_hand_computed_stress(element: str) -> None:
    mesh = tetrahedralize(*cylinder_surface(0.005, 0.02, 0.004))
    t, sigma_11, sigma_22 = uniaxial_state("paper")
    assert abs(sigma_22) < 1e-6 * sigma_11
    x = mesh.vertices * np.array([STRETCH, t, t])
    model = ElasticModel(mesh, E, NU, element=element)
    stress = model.cauchy_stress(x)
    np.testing.assert_allclose(stress[:, 0, 0], sigma_11, rtol=1e-9)
    np.testing.assert_allclose(stress[:, 1, 1], 0.0, atol=1e-9 * sigma_11)
    np.testing.assert_allclose(principal_stretches(model.deformation_gradients(x))[:, -1], STRETCH, rtol=1e-12)
    stretch, largest = largest_stretch_and_stress(model, x)
    np.testing.assert_allclose(stretch, STRETCH, rtol=1e-12)
    np.testing.assert_allclose(largest, sigma_11, rtol=1e-9)


def test_the_largest_stretchs_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    rest = rng.normal(size=(8, 3))
    tets = np.array([[0, 1, 2, 3], [4, 5, 6, 7]])
    rest[tets[:, 1:]] += 2.0 * np.eye(3)  # well-shaped, positively oriented tets
    inverse = np.linalg.inv(edge_matrices(rest, tets))
    x = rest @ np.array([[1.3, 0.2, 0.0], [0.0, 0.9, 0.1], [0.1, 0.0, 1.1]]) + 0.05 * rng.normal(size=rest.shape)
    stretch, gradient = largest_stretch_gradient(tet_deformation_gradients(rest, x, tets, inverse), inverse)
    assert np.allclose(stretch, principal_stretches(tet_deformation_gradients(rest, x, tets, inverse))[:, -1])
    h = 1e-7
    for t, tet in enumerate(tets):
        for corner in range(4):
            for axis in range(3):
                plus, minus = x.copy(), x.copy()
                plus[tet[corner], axis] += h
                minus[tet[corner], axis] -= h
                numeric = (largest_stretch_gradient(tet_deformation_gradients(rest, plus, tets, inverse), inverse)[0][t]
                           - largest_stretch_gradient(tet_deformation_gradients(rest, minus, tets, inverse),
                                                      inverse)[0][t]) / (2 * h)
                assert numeric == pytest.approx(gradient[t, corner, axis], rel=1e-6, abs=1e-9)
