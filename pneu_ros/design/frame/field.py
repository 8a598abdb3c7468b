"""Principal Green strain directions on a chamber surface, smoothed as a cross field.

Paper Sec. 4.3: the frame follows the principal Green strain directions of the chamber
boundary. Per triangle the strain tensor is projected onto the triangle's plane; its two
eigenvectors form a cross (4-RoSy). Where the strain is nearly isotropic the eigenvectors are
meaningless, so the field is obtained from a smoothing problem (Knöppel-style soft
constraints): with ``z_f = exp(4 i theta_f)`` in a per-face tangent basis,

    min_z  sum_{f~g} |z_f - r_fg z_g|^2  +  mu * sum_f a_f w_f |z_f - u_f|^2

where ``r_fg`` is the discrete Levi-Civita transport across the shared edge, ``u_f`` the data
cross and ``w_f`` in [0, 1] the strain anisotropy (0 when isotropic, where the data does not
pull). A second solve of the same form with power 2 on the *major* eigenvector decides which
branch of the cross is the major direction, so that the two line families of the quad layout
(along major, along minor) can be told apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ...errors import InputError
from ...mesh.surface_strain import face_frames


@dataclass(frozen=True)
class SurfaceField:
    """A smoothed principal-direction field on one triangle surface.

    Attributes:
        major: (f, 3) float64, unit tangent vectors along the major principal direction (smoothed).
        minor: (f, 3) float64, ``normal x major``.
        raw_major: (f, 3) float64, unsmoothed major principal direction (data).
        eigenvalues: (f, 2) float64, tangent Green strain eigenvalues (major, minor), dimensionless.
        anisotropy: (f,) float64 in [0, 1], the data weight (0 = isotropic strain).
        face_normals: (f, 3) float64.
    """

    major: np.ndarray
    minor: np.ndarray
    raw_major: np.ndarray
    eigenvalues: np.ndarray
    anisotropy: np.ndarray
    face_normals: np.ndarray


def _face_adjacency(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of faces sharing an edge, and the shared edge's (v0, v1) vertex ids."""
    half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    owner = np.tile(np.arange(len(faces)), 3)
    key = np.sort(half, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key_sorted = key[order]
    same = np.all(key_sorted[1:] == key_sorted[:-1], axis=1)
    first = order[:-1][same]
    second = order[1:][same]
    return owner[first], owner[second], half[first]


def _transport_system(vertices: np.ndarray, faces: np.ndarray, b1: np.ndarray, b2: np.ndarray,
                      power: int) -> sp.csr_matrix:
    """Hermitian connection Laplacian for ``power``-RoSy fields (complex, (f, f))."""
    f_a, f_b, edge = _face_adjacency(faces)
    e = vertices[edge[:, 1]] - vertices[edge[:, 0]]
    angle_a = np.arctan2(np.einsum("ij,ij->i", e, b2[f_a]), np.einsum("ij,ij->i", e, b1[f_a]))
    angle_b = np.arctan2(np.einsum("ij,ij->i", e, b2[f_b]), np.einsum("ij,ij->i", e, b1[f_b]))
    # A direction at angle t in face b is at t - angle_b + angle_a in face a.
    r_ab = np.exp(1j * power * (angle_a - angle_b))
    n = len(faces)
    rows = np.concatenate([f_a, f_b, f_a, f_b])
    cols = np.concatenate([f_a, f_b, f_b, f_a])
    vals = np.concatenate([np.ones(len(f_a)), np.ones(len(f_a)), -r_ab, -np.conj(r_ab)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def _smooth_rosy(vertices: np.ndarray, faces: np.ndarray, b1: np.ndarray, b2: np.ndarray, angle: np.ndarray,
                 weight: np.ndarray, area: np.ndarray, power: int, fidelity: float) -> np.ndarray:
    """Solve the soft-constrained smoothing problem; returns the field angle per face (rad)."""
    laplacian = _transport_system(vertices, faces, b1, b2, power)
    data_weight = fidelity * weight * area / area.mean()
    target = np.exp(1j * power * angle)
    # A tiny uniform pull towards the data keeps the system definite when all weights vanish.
    diagonal = data_weight + 1e-8
    system = (laplacian + sp.diags(diagonal)).tocsc()
    z = spla.spsolve(system, diagonal * target)
    if not np.all(np.isfinite(z)):
        raise InputError("chamber surface: cross-field smoothing failed (disconnected or degenerate surface)")
    return np.angle(z) / power


def smooth_principal_field(vertices: np.ndarray, faces: np.ndarray, major: np.ndarray, eigenvalues: np.ndarray,
                           isotropy_threshold: float, fidelity: float) -> SurfaceField:
    """Smooth the principal strain directions of one chamber surface as a cross field.

    Args:
        vertices: (n, 3) float64, m. faces: (f, 3) int64.
        major: (f, 3) float64, major principal strain direction per face (any tangent vector;
            the sign is irrelevant).
        eigenvalues: (f, 2) float64, (largest, smallest) tangent Green strain eigenvalues.
        isotropy_threshold: anisotropy ``|l1 - l2| / (|l1| + |l2|)`` below which the data weight
            falls to zero (quadratically).
        fidelity: weight of the data term relative to smoothness.
    """
    normal, b1, b2, area = face_frames(vertices, faces)
    tangent = major - np.einsum("ij,ij->i", major, normal)[:, None] * normal
    length = np.linalg.norm(tangent, axis=1)
    theta = np.arctan2(np.einsum("ij,ij->i", tangent, b2), np.einsum("ij,ij->i", tangent, b1))
    spread = np.abs(eigenvalues[:, 0] - eigenvalues[:, 1])
    scale = np.abs(eigenvalues[:, 0]) + np.abs(eigenvalues[:, 1]) + 1e-12
    anisotropy = np.clip(spread / scale, 0.0, 1.0)
    weight = np.clip(anisotropy / isotropy_threshold, 0.0, 1.0) ** 2
    weight[length < 1e-12] = 0.0
    if not np.any(weight > 0):
        # No direction is defined anywhere: the strain is isotropic on the whole chamber.
        raise InputError("chamber surface: principal strain is isotropic everywhere; no frame direction is defined")
    cross_angle = _smooth_rosy(vertices, faces, b1, b2, theta, weight, area, 4, fidelity)
    line_angle = _smooth_rosy(vertices, faces, b1, b2, theta, weight, area, 2, fidelity)
    # Pick the cross branch nearest (mod pi) to the smoothed major line field.
    candidates = cross_angle[:, None] + np.arange(4)[None, :] * (np.pi / 2)
    gap = np.abs(((candidates - line_angle[:, None]) + np.pi / 2) % np.pi - np.pi / 2)
    chosen = candidates[np.arange(len(faces)), np.argmin(gap, axis=1)]
    smooth_major = np.cos(chosen)[:, None] * b1 + np.sin(chosen)[:, None] * b2
    smooth_minor = np.cross(normal, smooth_major)
    raw = np.cos(theta)[:, None] * b1 + np.sin(theta)[:, None] * b2
    return SurfaceField(major=smooth_major, minor=smooth_minor, raw_major=raw, eigenvalues=eigenvalues,
                        anisotropy=anisotropy, face_normals=normal)
