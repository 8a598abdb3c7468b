"""The strength report against a hand-computed uniaxial case (issue 17.2)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fem"))
from test_stress import NU, STRETCH, E, uniaxial_state

from pneu_ros.errors import InputError
from pneu_ros.fem import ElasticModel
from pneu_ros.mesh import cylinder_surface, tetrahedralize
from pneu_ros.optimize.palette import load_palette
from pneu_ros.optimize.strength import assess_strength, draw_strength, stretch_limit


@pytest.fixture(scope="module")
def stretched() -> tuple[ElasticModel, np.ndarray, float]:
    mesh = tetrahedralize(*cylinder_surface(0.005, 0.02, 0.004))
    t, sigma_11, _ = uniaxial_state("paper")
    return ElasticModel(mesh, E, NU), mesh.vertices * np.array([STRETCH, t, t]), sigma_11


def test_uniaxial_factors_are_the_limits_over_the_hand_computed_stretch_and_stress(stretched) -> None:
    model, x, sigma_11 = stretched
    palette = load_palette()
    soft = palette.soft_index
    tango = palette.materials[soft]
    assert tango.tensile_strength == 1.0e6 and tango.elongation_at_break == 2.0
    material = np.full(model.mesh.n_tets, soft)
    material[: model.mesh.n_tets // 2] = palette.rigid_index  # two materials, the same state
    report = assess_strength(model, [x], ["pulled"], material, palette, safety_factor=2.0)
    assert {e.material for e in report.entries} == {"TangoPlus", "VeroBlackPlus"}
    entry = next(e for e in report.entries if e.material == "TangoPlus")
    assert entry.stretch == pytest.approx(STRETCH, rel=1e-12)
    assert entry.stress == pytest.approx(sigma_11, rel=1e-9)
    assert entry.stretch_factor == pytest.approx(2.0 / (STRETCH - 1.0), rel=1e-12)
    assert tango.true_stress_at_break == pytest.approx(3.0e6)  # 1 MPa nominal at a stretch of 3
    assert entry.stress_factor == pytest.approx(3.0e6 / sigma_11, rel=1e-9)
    assert entry.factor == min(entry.stretch_factor, entry.stress_factor)
    vero = next(e for e in report.entries if e.material == "VeroBlackPlus")
    assert vero.stretch_factor == pytest.approx(0.15 / 0.5)  # 50 % stretch: far beyond Vero's 15 %
    # Tango: stretch factor 4, stress factor 3 MPa / 532 kPa = 5.6: it passes; Vero does not.
    assert entry.factor == pytest.approx(entry.stretch_factor) and 3.9 < entry.factor < 4.1
    assert not report.ok and set(report.failing()) == {vero}
    assert "VeroBlackPlus in pulled: factor 0.30" in report.headline()
    stricter = assess_strength(model, [x], ["pulled"], np.full(model.mesh.n_tets, soft), palette, safety_factor=4.2)
    assert not stricter.ok and stricter.smallest_factor == pytest.approx(entry.factor)
    looser = assess_strength(model, [x], ["pulled"], np.full(model.mesh.n_tets, soft), palette, safety_factor=3.9)
    assert looser.ok


def test_an_unstressed_state_has_infinite_factors_and_a_picture(stretched, tmp_path) -> None:
    model, _, _ = stretched
    palette = load_palette()
    report = assess_strength(model, [model.mesh.vertices], ["rest"], np.zeros(model.mesh.n_tets, dtype=int), palette)
    assert report.ok and report.smallest_factor > 1e9  # round-off stress only
    assert report.headline() == "strength: every target keeps the safety factor 2 (smallest above 1000)"
    draw_strength(tmp_path / "strength.png", report)
    assert (tmp_path / "strength.png").read_bytes()[:4] == b"\x89PNG"


def test_unknown_limits_are_not_checked_and_a_bad_factor_is_refused(stretched) -> None:
    model, x, _ = stretched
    palette = load_palette()
    unknown = dataclasses.replace(palette, materials=tuple(
        dataclasses.replace(m, tensile_strength=0.0, elongation_at_break=0.0) for m in palette.materials))
    report = assess_strength(model, [x], ["pulled"], np.zeros(model.mesh.n_tets, dtype=int), unknown)
    assert report.ok and report.entries[0].factor == float("inf")
    with pytest.raises(InputError, match="safety_factor"):
        assess_strength(model, [x], ["pulled"], np.zeros(model.mesh.n_tets, dtype=int), palette, safety_factor=0.0)


def test_the_bulk_figures_leave_out_a_local_peak(stretched) -> None:
    from pneu_ros.optimize.strength import BULK_SHARE, _bulk

    values = np.ones(5000)
    values[17] = 9.0  # one tet of 5000 (0.02 % of the volume): a singular peak
    assert _bulk(values, np.ones(5000)) == 1.0
    volumes = np.ones(5000)
    volumes[17] = 2 * BULK_SHARE * 5000  # the same tet now holds 0.2 % of the volume: not a peak
    assert _bulk(values, volumes) == 9.0
    model, x, sigma_11 = stretched
    tet_material = np.zeros(model.mesh.n_tets, dtype=int)  # every tet the palette's first material
    entry = assess_strength(model, [x], ["pulled"], tet_material, load_palette()).entries[0]
    assert entry.bulk_stretch == pytest.approx(STRETCH, rel=1e-9)
    assert entry.bulk_stress == pytest.approx(sigma_11, rel=1e-9)


def test_the_allowed_stretch_is_the_hand_computed_uniaxial_limit_and_has_its_derivative() -> None:
    palette = load_palette()
    limit = stretch_limit(palette, 2.0)
    by_name = {m.name: m for m in palette.materials}
    moduli = np.array([m.youngs_modulus for m in palette.materials])
    allowed, _ = limit.allowed(moduli)
    for entry, stretch in zip(palette.materials, allowed, strict=True):
        by_elongation = 1.0 + entry.elongation_at_break / 2.0
        # The stretch at which an incompressible neo-Hookean pull reaches half the true stress at
        # break (Cauchy stress).
        stress = entry.youngs_modulus / 3.0 * (stretch**2 - 1.0 / stretch)
        half = entry.true_stress_at_break / 2.0
        assert stretch <= by_elongation + 1e-12 and stress <= half * (1 + 1e-9)
        assert stretch == pytest.approx(by_elongation, rel=1e-12) or stress == pytest.approx(half, rel=1e-9)
    # TangoPlus (1 MPa nominal, 3 MPa true, 200 %): its elongation binds, 1 + 2/2; the stress would
    # allow 2.21. VeroBlackPlus (50 MPa, 15 %) is held by its stress: 1.0115.
    tango = by_name["TangoPlus"]
    mu = tango.youngs_modulus / 3.0
    assert limit.allowed(np.array([tango.youngs_modulus]))[0][0] == pytest.approx(2.0, rel=1e-12)
    assert mu * (2.0**2 - 0.5) < tango.true_stress_at_break / 2.0
    vero = by_name["VeroBlackPlus"]
    assert limit.allowed(np.array([vero.youngs_modulus]))[0][0] == pytest.approx(1.0115, abs=1e-4)
    # Between the entries the limit moves smoothly with log E: its slope is the derivative.
    moduli = np.geomspace(0.8e6, 3e9, 60)
    _, slope = limit.allowed(moduli)
    h = 1e-6
    numeric = (limit.allowed(moduli * np.exp(h))[0] - limit.allowed(moduli * np.exp(-h))[0]) / (2 * h)
    assert np.max(np.abs(numeric - slope)) <= 1e-6 * max(1.0, float(np.max(np.abs(slope))))
    # Unknown limits (0) do not limit.
    unknown = dataclasses.replace(palette, materials=tuple(
        dataclasses.replace(m, tensile_strength=0.0, elongation_at_break=0.0) for m in palette.materials))
    assert np.all(np.isinf(stretch_limit(unknown, 2.0).allowed(moduli)[0]))
    with pytest.raises(InputError, match="safety_factor"):
        stretch_limit(palette, -1.0)
