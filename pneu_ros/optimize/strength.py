"""Will it hold? The largest stretch and stress per target and material, against the palette's limits.

For every target shape and every printed material, the tet with the largest principal stretch
and the tet with the largest principal Cauchy stress, and the safety factors they leave:

* stretch: (elongation at break) / (λ_max - 1), the strain the material takes to break over
  the strain it sees (λ_max <= 1, nothing stretched: infinite);
* stress: (true stress at break) / σ_max (σ_max <= 0, nothing in tension: infinite), the true
  stress at break being the data sheet's nominal tensile strength times the stretch at break
  (:attr:`pneu_ros.optimize.palette.Material.true_stress_at_break`): Cauchy stress against
  Cauchy stress.

A material passes when both factors reach the required safety factor (``optimize.safety_factor``,
2 by default). The limits are the palette's approximate data-sheet figures
(``config/materials.yaml``); a limit of 0 is unknown and not checked.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..fem.stress import largest_stretch_and_stress
from .palette import Palette


@dataclasses.dataclass(frozen=True)
class MaterialStrength:
    """The worst tets of one material in one target shape.

    Attributes:
        target, material: names.
        n_tets: tets of this material.
        stretch: the largest principal stretch (1: unstretched); ``stretch_tet`` its tet and
            ``stretch_position`` that tet's rest centroid, m.
        stress: the largest principal Cauchy stress, Pa; ``stress_tet``, ``stress_position`` likewise.
        elongation_at_break, tensile_strength: the material's data-sheet limits (0: unknown);
            ``true_stress_at_break`` the Cauchy stress at break the stress factor divides.
        stretch_factor, stress_factor: the safety factors left (inf: unloaded or limit unknown).
        bulk_stretch, bulk_stress: the values all but ``BULK_SHARE`` (0.1 %) of the material's
            volume stay below: at a stiff-soft corner the largest values are a stress
            singularity that grows as the mesh is refined, these are not. The verdict uses
            the largest values (it errs on the safe side); the bulk ones say whether a failure
            is a local peak.
    """

    target: str
    material: str
    n_tets: int
    stretch: float
    stretch_tet: int
    stretch_position: tuple[float, float, float]
    stress: float
    stress_tet: int
    stress_position: tuple[float, float, float]
    elongation_at_break: float
    tensile_strength: float
    stretch_factor: float
    stress_factor: float
    bulk_stretch: float = float("nan")
    bulk_stress: float = float("nan")
    true_stress_at_break: float = 0.0

    @property
    def factor(self) -> float:
        """The smaller of the two safety factors."""
        return min(self.stretch_factor, self.stress_factor)


@dataclasses.dataclass(frozen=True)
class StrengthReport:
    """Every target's and material's worst tets, and the safety factor they must keep."""

    safety_factor: float
    entries: tuple[MaterialStrength, ...]

    @property
    def ok(self) -> bool:
        """True when every material in every target keeps the required safety factor."""
        return all(e.factor >= self.safety_factor for e in self.entries)

    @property
    def smallest_factor(self) -> float:
        return min((e.factor for e in self.entries), default=float("inf"))

    def failing(self) -> tuple[MaterialStrength, ...]:
        return tuple(e for e in self.entries if e.factor < self.safety_factor)

    def headline(self) -> str:
        """One line: does the design keep the safety factor, and where not."""
        if self.ok:
            factor = self.smallest_factor
            # An unloaded design (every pressure 0) has no stress to speak of: no 1e13 factors.
            shown = f"{factor:.2f}" if factor < 1e3 else "above 1000"
            return f"strength: every target keeps the safety factor {self.safety_factor:g} (smallest {shown})"
        worst = min(self.failing(), key=lambda e: e.factor)
        which = "stress" if worst.stress_factor <= worst.stretch_factor else "stretch"
        position = worst.stress_position if which == "stress" else worst.stretch_position
        return (f"strength: {len(self.failing())} target/material pair(s) below the safety factor "
                f"{self.safety_factor:g}; worst {worst.material} in {worst.target}: factor {worst.factor:.2f} "
                f"({which} {_describe(worst, which)}, at ({', '.join(f'{1e3 * c:.1f}' for c in position)}) mm)")

    def to_json(self) -> dict[str, Any]:
        def finite(value: float) -> float | None:
            return value if np.isfinite(value) else None

        return {"safety_factor": self.safety_factor, "ok": self.ok,
                "smallest_factor": finite(self.smallest_factor),
                "entries": [{**dataclasses.asdict(e), "stretch_factor": finite(e.stretch_factor),
                             "stress_factor": finite(e.stress_factor), "factor": finite(e.factor),
                             "units": {"stress": "Pa (Cauchy)", "tensile_strength": "Pa", "positions": "m"}}
                            for e in self.entries]}

    def markdown_table(self) -> list[str]:
        lines = ["| target | material | largest stretch | largest stress (kPa) | safety factor | | "
                 f"stretch, stress (kPa) of all but {100 * BULK_SHARE:g} % of its volume |",
                 "|---|---|---|---|---|---|---|"]
        for e in self.entries:
            mark = "ok" if e.factor >= self.safety_factor else f"**below {self.safety_factor:g}**"
            lines.append(f"| {e.target} | {e.material} | {e.stretch:.3f} | {e.stress / 1e3:.0f} | "
                         f"{_factor_text(e.factor)} | {mark} | {e.bulk_stretch:.3f}, {e.bulk_stress / 1e3:.0f} |")
        return lines


def _factor_text(value: float) -> str:
    return "∞" if not np.isfinite(value) else f"{value:.2f}"


def _describe(entry: MaterialStrength, which: str) -> str:
    if which == "stress":
        return f"{entry.stress / 1e3:.0f} kPa of {entry.true_stress_at_break / 1e3:.0f} kPa at break"
    return f"{100 * (entry.stretch - 1):.0f} % of {100 * entry.elongation_at_break:.0f} %"


# Share of a material's volume allowed above its "bulk" stretch and stress (see MaterialStrength).
BULK_SHARE = 1e-3


def _bulk(values: NDArray[np.float64], volumes: NDArray[np.float64]) -> float:
    """The value all but BULK_SHARE of the volume stays at or below."""
    order = np.argsort(values)
    share = np.cumsum(volumes[order]) / volumes.sum()
    return float(values[order][min(int(np.searchsorted(share, 1.0 - BULK_SHARE)), len(values) - 1)])


def _point(xyz: NDArray[np.float64]) -> tuple[float, float, float]:
    return float(xyz[0]), float(xyz[1]), float(xyz[2])


def _check_safety_factor(safety_factor: float) -> None:
    if not safety_factor > 0:
        raise InputError(f"optimize.safety_factor: must be > 0, got {safety_factor}")


def _safety(limit: float, load: float) -> float:
    return limit / load if limit > 0 and load > 0 else float("inf")


def assess_strength(model: Any, positions: Sequence[ArrayLike], target_names: Sequence[str],
                    tet_material: ArrayLike, palette: Palette, safety_factor: float = 2.0) -> StrengthReport:
    """Check every target's simulated state against the palette's limits.

    Args:
        model: the :class:`pneu_ros.fem.ElasticModel` the states were solved with.
        positions: per target, ``(n, 3)`` m, the equilibrium of the whole tet mesh.
        target_names: per target, a name.
        tet_material: ``(m,)`` palette index per tet.
        palette: the printer's materials, with their limits.
        safety_factor: the required factor (> 0).
    """
    _check_safety_factor(safety_factor)
    material = np.asarray(tet_material, dtype=np.int64)
    mesh = model.mesh
    if material.shape != (mesh.n_tets,):
        raise InputError(f"strength: tet_material has shape {material.shape}, expected ({mesh.n_tets},)")
    centroids = mesh.vertices[mesh.tets].mean(axis=1)
    volumes = mesh.volumes
    entries = []
    for name, x in zip(target_names, positions, strict=True):
        stretch, stress = largest_stretch_and_stress(model, x)
        for k in np.unique(material):
            tets = np.flatnonzero(material == k)
            entry = palette.materials[int(k)]
            i_stretch = int(tets[np.argmax(stretch[tets])])
            i_stress = int(tets[np.argmax(stress[tets])])
            entries.append(MaterialStrength(
                target=str(name), material=entry.name, n_tets=len(tets),
                stretch=float(stretch[i_stretch]), stretch_tet=i_stretch,
                stretch_position=_point(centroids[i_stretch]),
                stress=float(stress[i_stress]), stress_tet=i_stress,
                stress_position=_point(centroids[i_stress]),
                elongation_at_break=entry.elongation_at_break, tensile_strength=entry.tensile_strength,
                true_stress_at_break=entry.true_stress_at_break,
                stretch_factor=_safety(entry.elongation_at_break, float(stretch[i_stretch]) - 1.0),
                stress_factor=_safety(entry.true_stress_at_break, float(stress[i_stress])),
                bulk_stretch=_bulk(stretch[tets], volumes[tets]), bulk_stress=_bulk(stress[tets], volumes[tets])))
    return StrengthReport(safety_factor=float(safety_factor), entries=tuple(entries))


def draw_strength(path: str | Path, report: StrengthReport, dpi: int = 110) -> None:
    """A bar chart: per target and material, the share of its limit used (1 / safety factor),
    with the line the required safety factor allows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..atomic import atomic_path

    targets = list(dict.fromkeys(e.target for e in report.entries))
    materials = list(dict.fromkeys(e.material for e in report.entries))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 + 0.9 * len(targets) * max(1, len(materials)) / 2), 3.4))
    width = 0.8 / max(1, len(materials))
    for m, material in enumerate(materials):
        for t, target in enumerate(targets):
            entry = next((e for e in report.entries if e.target == target and e.material == material), None)
            if entry is None:
                continue
            used = 0.0 if not np.isfinite(entry.factor) else 1.0 / entry.factor
            ax.bar(t + (m - (len(materials) - 1) / 2) * width, used, width,
                   color=f"C{m % 10}", label=material if t == 0 else None)
    ax.axhline(1.0 / report.safety_factor, color="k", linestyle="--", linewidth=1,
               label=f"allowed (safety factor {report.safety_factor:g})")
    ax.axhline(1.0, color="r", linewidth=1, label="break")
    ax.set_xticks(range(len(targets)), targets)
    ax.set_ylabel("share of the limit used")
    ax.set_title("largest stretch or stress per material, against its limit")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)


def design_strength(problem: Any, result: Any, palette: Palette, safety_factor: float, fem_params: Any,
                    tet_material: ArrayLike | None = None) -> StrengthReport:
    """The strength report of an optimized design (a :class:`pneu_ros.optimize.DesignResult` of
    ``problem``) at its equilibria. ``tet_material`` (default: each tet's nearest palette entry
    in log E, what fabrication's quantization gives) names the material whose limits apply."""
    from ..fem.elastic import ElasticModel

    poisson = result.tet_poisson if result.tet_poisson is not None else problem.materials.poisson_of(result.tet_modulus)
    model = ElasticModel(problem.mesh, result.tet_modulus, poisson, fem_params.lame, fem_params.element)
    material = palette.nearest(result.tet_modulus) if tet_material is None else tet_material
    names = list(problem.target_names) or [f"target_{j}" for j in range(len(problem.targets))]
    return assess_strength(model, result.equilibrium_positions, names, material, palette, safety_factor)


# --- the limit the optimizer keeps ---------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class StretchLimit:
    """Each tet's allowed largest principal stretch, as a smooth function of its Young's modulus.

    The optimizer (``optimize.strength_limit``) keeps one measure per tet, the largest principal
    stretch λ, below an allowed stretch that folds both data-sheet limits of the material, each
    divided by the safety factor s:

    * elongation at break ε: λ_ε = 1 + ε / s;
    * true stress at break S (the data sheet's strength times the stretch at break): λ_σ, where a
      uniaxial pull of the incompressible neo-Hookean solid reaches the Cauchy stress S / s:
      μ (λ² - 1/λ) = S / s with μ = E / 3. (TangoPlus at E 1.01 MPa reaches its 3 MPa at λ = 2.99,
      its data sheet's 200 %: the model's two limits agree at break.)

    λ_allow = min(λ_ε, λ_σ). A group's E lies between palette entries while the design is
    continuous: log ε and log S are interpolated piecewise linearly in log E over the palette
    entries whose limit is known (beyond the ends, the end's value), so λ_allow has a derivative
    in E. The strength report (:func:`assess_strength`) still checks the simulated Cauchy stress
    itself; the equivalent stretch is what the optimizer can differentiate cheaply.

    Attributes:
        safety_factor: s (> 0).
        elongation_moduli, log_elongation: ``(k,)`` log E (Pa) and log ε of the entries with a
            known elongation at break, E ascending (empty: not limited).
        strength_moduli, log_strength: the same for the true stress at break (Pa).
    """

    safety_factor: float
    elongation_moduli: NDArray[np.float64]
    log_elongation: NDArray[np.float64]
    strength_moduli: NDArray[np.float64]
    log_strength: NDArray[np.float64]

    def allowed(self, youngs_modulus: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(λ_allow (m,), dλ_allow/d(log E) (m,))`` for moduli ``(m,)`` Pa (inf, 0 where unlimited)."""
        log_modulus = np.log(np.asarray(youngs_modulus, dtype=np.float64))
        limit = np.full(log_modulus.shape, np.inf)
        slope = np.zeros(log_modulus.shape)
        if len(self.elongation_moduli):
            log_e, d_log_e = _interpolate(self.elongation_moduli, self.log_elongation, log_modulus)
            strain = np.exp(log_e) / self.safety_factor
            limit, slope = 1.0 + strain, strain * d_log_e
        if len(self.strength_moduli):
            log_s, d_log_s = _interpolate(self.strength_moduli, self.log_strength, log_modulus)
            # a = σ_allow / μ; λ³ - a λ - 1 = 0 has one root above 1. Newton from 1 + a/3, where the
            # cubic is positive (a³/27) and convex, falls monotonically onto it.
            a = 3.0 * np.exp(log_s - log_modulus) / self.safety_factor
            root = 1.0 + a / 3.0
            for _ in range(60):
                change = (root**3 - a * root - 1.0) / (3.0 * root**2 - a)
                root = root - change
                if float(np.max(np.abs(change), initial=0.0)) < 1e-14:
                    break
            d_root = root / (3.0 * root**2 - a) * a * (d_log_s - 1.0)
            smaller = root < limit
            limit = np.where(smaller, root, limit)
            slope = np.where(smaller, d_root, slope)
        return limit, slope


def _interpolate(knots: NDArray[np.float64], values: NDArray[np.float64], at: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Piecewise-linear interpolation of ``values`` over ascending ``knots`` at ``at``, held
    constant beyond the ends, and its slope."""
    if len(knots) == 1:
        return np.full(at.shape, values[0]), np.zeros(at.shape)
    segment = np.clip(np.searchsorted(knots, at) - 1, 0, len(knots) - 2)
    slopes = np.diff(values) / np.diff(knots)
    inside = (at > knots[0]) & (at < knots[-1])
    return np.interp(at, knots, values), np.where(inside, slopes[segment], 0.0)


def stretch_limit(palette: Palette, safety_factor: float) -> StretchLimit:
    """The :class:`StretchLimit` of a palette's data-sheet limits at ``safety_factor``."""
    _check_safety_factor(safety_factor)
    entries = sorted(palette.materials, key=lambda m: m.youngs_modulus)

    def known(attribute: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        rows = [(np.log(m.youngs_modulus), np.log(getattr(m, attribute))) for m in entries
                if getattr(m, attribute) > 0]
        # Two entries of one modulus would make a zero-length segment: keep the weaker.
        unique: dict[float, float] = {}
        for log_modulus, log_value in rows:
            unique[log_modulus] = min(log_value, unique.get(log_modulus, np.inf))
        knots = np.array(sorted(unique), dtype=np.float64)
        return knots, np.array([unique[k] for k in knots], dtype=np.float64)

    elongation_moduli, log_elongation = known("elongation_at_break")
    strength_moduli, log_strength = known("true_stress_at_break")
    return StretchLimit(float(safety_factor), elongation_moduli, log_elongation, strength_moduli, log_strength)
