"""Independent reference: a pressurised thick-walled sphere as a 1D radial problem.

Radial map r(R) on [A, B]; stretches a = r', b = r/R (twice). The energy
4π ∫ R² Ψ(a, b, b) dR - p (4π/3) r(A)^3 is minimized with P1 elements in R (3-point Gauss)
and Newton on the tridiagonal Hessian. Shares no code with pneu_ros.fem.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

GAUSS_POINTS = (0.5 - np.sqrt(15) / 10, 0.5, 0.5 + np.sqrt(15) / 10)
GAUSS_WEIGHTS = (5 / 18, 8 / 18, 5 / 18)


def _phi(a, b, mu, lam):
    log_j = np.log(a * b * b)
    energy = 0.5 * mu * (a * a + 2 * b * b - 3) - mu * log_j + 0.5 * lam * log_j**2
    phi_a = mu * a - mu / a + lam * log_j / a
    phi_b = 2 * (mu * b - mu / b + lam * log_j / b)
    phi_aa = mu + mu / a**2 + lam * (1 - log_j) / a**2
    phi_ab = 2 * lam / (a * b)
    phi_bb = 2 * (mu + mu / b**2 + lam * (2 - log_j) / b**2)
    return energy, phi_a, phi_b, phi_aa, phi_ab, phi_bb


def inflate_sphere(inner_radius: float, outer_radius: float, pressure: float, mu: float, lam: float,
                   n_elements: int = 800) -> float:
    """Deformed inner radius r(A) of the sphere under gauge ``pressure`` in the cavity."""
    nodes = np.linspace(inner_radius, outer_radius, n_elements + 1)
    length = np.diff(nodes)
    r = nodes.copy()

    def assemble(r):
        energy = 0.0
        grad = np.zeros_like(r)
        diag = np.zeros_like(r)
        off = np.zeros(len(r) - 1)
        a = (r[1:] - r[:-1]) / length
        if np.any(a <= 0):
            return np.inf, None, None
        for xi, w in zip(GAUSS_POINTS, GAUSS_WEIGHTS, strict=True):
            radius = nodes[:-1] * (1 - xi) + nodes[1:] * xi
            b = (r[:-1] * (1 - xi) + r[1:] * xi) / radius
            if np.any(b <= 0):
                return np.inf, None, None
            e, pa, pb, paa, pab, pbb = _phi(a, b, mu, lam)
            weight = 4 * np.pi * w * length * radius**2
            energy += np.sum(weight * e)
            d0 = np.stack([-1 / length, (1 - xi) / radius])  # d(a, b)/d r0
            d1 = np.stack([1 / length, xi / radius])  # d(a, b)/d r1
            g0 = weight * (pa * d0[0] + pb * d0[1])
            g1 = weight * (pa * d1[0] + pb * d1[1])
            grad[:-1] += g0
            grad[1:] += g1

            def quad(u, v, weight=weight, paa=paa, pab=pab, pbb=pbb):
                return weight * (paa * u[0] * v[0] + pab * (u[0] * v[1] + u[1] * v[0]) + pbb * u[1] * v[1])

            diag[:-1] += quad(d0, d0)
            diag[1:] += quad(d1, d1)
            off += quad(d0, d1)
        energy -= pressure * 4 / 3 * np.pi * r[0] ** 3
        grad[0] -= pressure * 4 * np.pi * r[0] ** 2
        diag[0] -= pressure * 8 * np.pi * r[0]
        hess = sp.diags([off, diag, off], [-1, 0, 1], format="csc")
        return energy, grad, hess

    energy, grad, hess = assemble(r)
    for _ in range(100):
        step = -spsolve(hess, grad)
        if np.abs(step).max() <= 1e-14 * outer_radius or -(grad @ step) <= 1e-15 * abs(energy):
            break  # converged to round-off
        t = 1.0
        while True:
            trial = r + t * step
            trial_energy, trial_grad, trial_hess = assemble(trial)
            if trial_energy <= energy + 1e-4 * t * (grad @ step) or t < 1e-12:
                break
            t *= 0.5
        r, energy, grad, hess = trial, trial_energy, trial_grad, trial_hess
    return float(r[0])
