r"""Material parametrization: β = sigmoid(t) per group and the interpolation of Young's modulus.

Linear (the paper, Sec. 5.1): :math:`E = (1-\beta)E_\text{soft} + \beta E_\text{stiff}`, so
:math:`\partial E/\partial t = (E_\text{stiff}-E_\text{soft})\,\beta(1-\beta)`.
Log-linear (option): :math:`E = E_\text{soft}^{1-\beta}E_\text{stiff}^{\beta}`, so
:math:`\partial E/\partial t = E \log(E_\text{stiff}/E_\text{soft})\,\beta(1-\beta)`; it spreads
the useful range of β evenly over the orders of magnitude between the two materials.

Poisson's ratio follows the same blend (not in the paper, which uses one ν): a tet whose E
lies a fraction :math:`w = (E - E_\text{soft})/(E_\text{stiff} - E_\text{soft})` of the way to the
stiff material gets :math:`\nu = \nu_\text{soft} + w\,(\nu_\text{stiff} - \nu_\text{soft})`, so
:math:`\partial\nu/\partial t = (\nu_\text{stiff}-\nu_\text{soft})/(E_\text{stiff}-E_\text{soft})
\,\partial E/\partial t`.
With the linear law w = β; equal ν at both ends gives the paper's single ν.

Tets outside every group keep a fixed modulus: always-rigid tets E_stiff, the rest E_soft
(and the ν of that end).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from scipy import special
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError


def sigmoid(t: ArrayLike) -> NDArray[np.float64]:
    """β = 1 / (1 + exp(-t)) (scipy's expit: no overflow at large |t|)."""
    return np.asarray(special.expit(np.asarray(t, dtype=np.float64)), dtype=np.float64)


def logit(beta: ArrayLike) -> NDArray[np.float64]:
    """t with sigmoid(t) = β, β in (0, 1); InputError outside."""
    b = np.asarray(beta, dtype=np.float64)
    if np.any((b <= 0) | (b >= 1)):
        raise InputError("beta: must lie strictly inside (0, 1)")
    return np.asarray(special.logit(b), dtype=np.float64)


def interpolate_modulus(beta: ArrayLike, soft: float, stiff: float, interpolation: str = "linear"
                        ) -> NDArray[np.float64]:
    """E (Pa) for β in [0, 1] between ``soft`` and ``stiff`` (Pa)."""
    b = np.asarray(beta, dtype=np.float64)
    if interpolation == "linear":
        return (1.0 - b) * soft + b * stiff
    if interpolation == "log-linear":
        return soft * (stiff / soft) ** b
    raise InputError(f"interpolation: {interpolation!r} is not one of linear, log-linear")


def modulus_derivative(beta: ArrayLike, soft: float, stiff: float, interpolation: str = "linear"
                       ) -> NDArray[np.float64]:
    """dE/dt (Pa) at β = sigmoid(t)."""
    b = np.asarray(beta, dtype=np.float64)
    slope = b * (1.0 - b)
    if interpolation == "linear":
        return (stiff - soft) * slope
    return interpolate_modulus(b, soft, stiff, interpolation) * np.log(stiff / soft) * slope


@dataclasses.dataclass(frozen=True, eq=False)
class MaterialMap:
    """Which tets each material variable controls.

    Attributes:
        base_modulus: ``(m,) float64`` Pa, the modulus of tets outside every group.
        group: ``(m,) int64`` group of each tet, -1 outside every group.
        n_groups: G.
        soft, stiff: E_soft, E_stiff, Pa.
        interpolation: ``"linear"`` or ``"log-linear"``.
        soft_poisson, stiff_poisson: ν of the two ends (the palette's base materials).
        base_poisson: ``(m,) float64`` ν of the tets outside every group (None: the soft-stiff
            line at their modulus). The palette stage fixes snapped groups at a palette
            material's own E and ν.
    """

    base_modulus: NDArray[np.float64]
    group: NDArray[np.int64]
    n_groups: int
    soft: float
    stiff: float
    interpolation: str = "linear"
    soft_poisson: float = 0.49
    stiff_poisson: float = 0.40
    base_poisson: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        group = np.asarray(self.group, dtype=np.int64)
        if len(group) != len(self.base_modulus):
            raise InputError(f"material map: len(group) = {len(group)}, but {len(self.base_modulus)} tets")
        if self.base_poisson is not None and np.shape(self.base_poisson) != (len(group),):
            raise InputError(f"material map: base_poisson has shape {np.shape(self.base_poisson)}, "
                             f"expected ({len(group)},)")
        if len(group) and (group.min() < -1 or group.max() >= self.n_groups):
            raise InputError(f"material map: groups must lie in [-1, {self.n_groups}), got "
                             f"[{group.min()}, {group.max()}]")
        counts = np.bincount(group[group >= 0], minlength=self.n_groups)
        if self.n_groups and counts.min() == 0:
            raise InputError(f"material map: group {int(np.argmin(counts))} has no tets")
        object.__setattr__(self, "group", group)

    @property
    def indicator(self) -> sp.csc_matrix:
        """``(m, G)`` sparse 0/1 matrix, column g marks the tets of group g."""
        rows = np.flatnonzero(self.group >= 0)
        return sp.csc_matrix((np.ones(len(rows)), (rows, self.group[rows])),
                             shape=(len(self.group), self.n_groups))

    def group_modulus(self, t: ArrayLike) -> NDArray[np.float64]:
        """``(G,)`` E per group, Pa, at logits ``t (G,)``."""
        return interpolate_modulus(sigmoid(t), self.soft, self.stiff, self.interpolation)

    def beta_of(self, modulus: ArrayLike) -> NDArray[np.float64]:
        """β in [0, 1] whose interpolated E is ``modulus`` (Pa): the inverse of the interpolation law."""
        e = np.asarray(modulus, dtype=np.float64)
        if self.interpolation == "log-linear":
            beta = np.log(e / self.soft) / np.log(self.stiff / self.soft)
        else:
            beta = (e - self.soft) / (self.stiff - self.soft)
        return np.clip(beta, 0.0, 1.0)

    def tet_modulus(self, t: ArrayLike) -> NDArray[np.float64]:
        """``(m,)`` E per tet, Pa, at logits ``t (G,)``."""
        t = np.asarray(t, dtype=np.float64)
        if t.shape != (self.n_groups,):
            raise InputError(f"logits: expected shape ({self.n_groups},), got {t.shape}")
        e = self.base_modulus.copy()
        inside = self.group >= 0
        e[inside] = self.group_modulus(t)[self.group[inside]]
        return e

    def modulus_derivative(self, t: ArrayLike) -> NDArray[np.float64]:
        """``(G,)`` dE_g/dt_g, Pa."""
        return modulus_derivative(sigmoid(t), self.soft, self.stiff, self.interpolation)

    @property
    def _poisson_slope(self) -> float:
        return (self.stiff_poisson - self.soft_poisson) / (self.stiff - self.soft)

    def poisson_of(self, modulus: ArrayLike) -> NDArray[np.float64]:
        """ν of a blend with Young's modulus ``modulus`` (Pa), along the soft-stiff line."""
        return self.soft_poisson + self._poisson_slope * (np.asarray(modulus, dtype=np.float64) - self.soft)

    def tet_poisson(self, t: ArrayLike) -> NDArray[np.float64]:
        """``(m,)`` ν per tet at logits ``t (G,)``."""
        nu = self.poisson_of(self.tet_modulus(t))
        if self.base_poisson is not None:
            outside = self.group < 0
            nu[outside] = self.base_poisson[outside]
        return nu

    def tet_derivatives(self, t: ArrayLike) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        """``(dE_tet/dt (m, G) Pa, dν_tet/dt (m, G))``, sparse: column g is nonzero on group g."""
        d_modulus = self.indicator @ sp.diags(self.modulus_derivative(t))
        return sp.csc_matrix(d_modulus), sp.csc_matrix(d_modulus * self._poisson_slope)


def kmeans_groups(points: NDArray[np.float64], n_groups: int, seed: int = 0, iterations: int = 30
                  ) -> NDArray[np.int64]:
    """Cluster ``points (m, 3)`` into ``n_groups`` k-means clusters (seeded k-means++ start).

    Returns ``(m,) int64`` labels 0..k-1 with every label used (empty clusters are dropped and
    the labels renumbered), so k <= n_groups.
    """
    from scipy.cluster.vq import kmeans2

    pts = np.asarray(points, dtype=np.float64)
    k = int(min(n_groups, len(pts)))
    if k < 1:
        raise InputError("full-space groups: need at least one tet")
    _, labels = kmeans2(pts, k, iter=iterations, minit="++", seed=np.random.default_rng(seed))
    _, labels = np.unique(labels, return_inverse=True)
    return labels.astype(np.int64).ravel()
