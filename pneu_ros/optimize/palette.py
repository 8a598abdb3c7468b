"""The printer's material palette and the quantization of optimized moduli onto it (Sec. 6).

A Connex-class printer offers ten materials: two base materials and eight digital blends.
The optimizer gives every frame group a continuous Young's modulus; the printer can only
make the palette's. The paper "simply takes the one closest to the optimized material
property"; closeness is measured in log E here, because the palette is spread over three
orders of magnitude and stiffness acts multiplicatively on deformation.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import config_path, load_yaml
from ..errors import InputError
from ..mesh.labels import TetKind

ROLES = ("soft_base", "rigid_base", "blend")


@dataclasses.dataclass(frozen=True)
class Material:
    """One printable material.

    Attributes:
        name: the printer's name for it (also used in file names).
        youngs_modulus: Pa.
        poisson_ratio: dimensionless.
        role: ``soft_base``, ``rigid_base`` or ``blend``.
        color: RGB in [0, 1], for the 3MF and pictures.
        shore: hardness label, for people.
        note: where the figures come from.
        tensile_strength: stress at break in a tensile test, Pa (approximate; 0: unknown).
        elongation_at_break: strain at break in a tensile test, as a fraction (2.2 for 220 %;
            0: unknown).
        strength_note: where the strength figures come from.
    """

    name: str
    youngs_modulus: float
    poisson_ratio: float
    role: str
    color: tuple[float, float, float]
    shore: str = ""
    note: str = ""
    tensile_strength: float = 0.0
    elongation_at_break: float = 0.0
    strength_note: str = ""

    @property
    def true_stress_at_break(self) -> float:
        """The Cauchy (true) stress at break, Pa (0: unknown).

        A data sheet's tensile strength is nominal: force over the specimen's original section
        (ASTM D412, ISO 37). An elastomer pulled by λ keeps its volume, so its section shrinks by
        λ and the true stress at break is the strength times λ_break = 1 + elongation at break
        (TangoPlus: 1 MPa at 200 %, 3 MPa true). With the elongation unknown, the nominal figure
        stands in (smaller, so on the safe side).
        """
        return self.tensile_strength * (1.0 + self.elongation_at_break)


@dataclasses.dataclass(frozen=True)
class Palette:
    """Materials ordered softest first, with exactly one soft and one rigid base material."""

    materials: tuple[Material, ...]

    def __post_init__(self) -> None:
        if len(self.materials) < 2:
            raise InputError(f"materials: need at least 2 materials, got {len(self.materials)}")
        roles = [m.role for m in self.materials]
        if roles.count("soft_base") != 1 or roles.count("rigid_base") != 1:
            raise InputError("materials: need exactly one soft_base and one rigid_base material")
        names = [m.name for m in self.materials]
        if len(set(names)) != len(names):
            raise InputError(f"materials: duplicate material names in {names}")
        moduli = np.array([m.youngs_modulus for m in self.materials])
        if np.any(np.diff(moduli) <= 0):
            raise InputError("materials: youngs_modulus must increase strictly from the first material to the last")

    @property
    def youngs_moduli(self) -> NDArray[np.float64]:
        """``(k,) float64`` Pa."""
        return np.array([m.youngs_modulus for m in self.materials], dtype=np.float64)

    @property
    def poisson_ratios(self) -> NDArray[np.float64]:
        """``(k,) float64`` ν of each entry."""
        return np.array([m.poisson_ratio for m in self.materials], dtype=np.float64)

    @property
    def soft_index(self) -> int:
        return next(k for k, m in enumerate(self.materials) if m.role == "soft_base")

    @property
    def rigid_index(self) -> int:
        return next(k for k, m in enumerate(self.materials) if m.role == "rigid_base")

    def nearest(self, youngs_modulus: ArrayLike) -> NDArray[np.int64]:
        """Index of the palette entry nearest in log E to each modulus ``(...)`` Pa."""
        e = np.asarray(youngs_modulus, dtype=np.float64)
        if not np.all(np.isfinite(e)) or np.any(e <= 0):
            raise InputError("youngs_modulus: every value must be finite and > 0 Pa to quantize it")
        log_palette = np.log(self.youngs_moduli)
        return np.argmin(np.abs(np.log(e)[..., None] - log_palette), axis=-1).astype(np.int64)


def _material(entry: object, where: str) -> Material:
    if not isinstance(entry, dict):
        raise InputError(f"{where}: expected a mapping, got {type(entry).__name__}")
    known = {f.name for f in dataclasses.fields(Material)}
    unknown = sorted(set(entry) - known)
    if unknown:
        raise InputError(f"{where}: unknown key(s) {', '.join(unknown)}")
    for key in ("name", "youngs_modulus", "poisson_ratio", "role", "color"):
        if key not in entry:
            raise InputError(f"{where}: missing key {key!r}")
    name = entry["name"]
    if not isinstance(name, str) or not name or any(c in name for c in "/\\ "):
        raise InputError(f"{where}.name: must be a non-empty string without spaces or slashes, got {name!r}")
    try:
        modulus = float(entry["youngs_modulus"])
        poisson = float(entry["poisson_ratio"])
        color = tuple(float(c) for c in entry["color"])
        strength = float(entry.get("tensile_strength", 0.0))
        elongation = float(entry.get("elongation_at_break", 0.0))
    except (TypeError, ValueError):
        raise InputError(f"{where}: youngs_modulus, poisson_ratio, color, tensile_strength and "
                         "elongation_at_break must be numbers") from None
    for key, value in (("tensile_strength", strength), ("elongation_at_break", elongation)):
        if not (np.isfinite(value) and value >= 0):
            raise InputError(f"{where}.{key}: must be a number >= 0 (0: unknown), got {entry[key]!r}")
    if not (np.isfinite(modulus) and modulus > 0):
        raise InputError(f"{where}.youngs_modulus: must be > 0 Pa, got {entry['youngs_modulus']!r}")
    if not -1.0 < poisson < 0.5:
        raise InputError(f"{where}.poisson_ratio: must lie in (-1, 0.5), got {poisson}")
    if len(color) != 3 or not all(0.0 <= c <= 1.0 for c in color):
        raise InputError(f"{where}.color: expected 3 numbers in [0, 1], got {entry['color']!r}")
    if entry["role"] not in ROLES:
        raise InputError(f"{where}.role: {entry['role']!r} is not one of {', '.join(ROLES)}")
    return Material(name=name, youngs_modulus=modulus, poisson_ratio=poisson, role=entry["role"],
                    color=color, shore=str(entry.get("shore", "")), note=str(entry.get("note", "")),
                    tensile_strength=strength, elongation_at_break=elongation,
                    strength_note=str(entry.get("strength_note", "")))


def load_palette(path: str | os.PathLike[str] | None = None) -> Palette:
    """Read a palette YAML (default ``config/materials.yaml``): ``materials:`` list of entries."""
    p = Path(path) if path is not None else config_path("materials.yaml")
    data = load_yaml(p)
    entries = data.get("materials")
    if not isinstance(entries, list):
        raise InputError(f"{p}: expected a list under 'materials'")
    materials = tuple(_material(entry, f"{p}: materials[{k}]") for k, entry in enumerate(entries))
    try:
        return Palette(materials)
    except InputError as exc:
        raise InputError(f"{p}: {exc}") from None


@dataclasses.dataclass(frozen=True, eq=False)
class Quantization:
    """Per-tet palette assignment.

    Attributes:
        material: ``(m,) int64`` palette index per tet.
        youngs_modulus: ``(m,) float64`` Pa, the palette modulus per tet.
        group_material: ``(G,) int64`` palette index per frame group.
        group_continuous: ``(G,) float64`` Pa, the optimized modulus per group (mean over its tets).
    """

    material: NDArray[np.int64]
    youngs_modulus: NDArray[np.float64]
    group_material: NDArray[np.int64]
    group_continuous: NDArray[np.float64]


def quantize_design(palette: Palette, youngs_modulus: ArrayLike, tet_kind: ArrayLike,
                    tet_group: ArrayLike) -> Quantization:
    """Assign a palette material to every tet.

    Soft tets (kind 0) get the soft base and always-rigid tets (kind 1) the rigid base, as in
    the paper's material model; each frame group (kind 2) gets the entry nearest in log E to
    its optimized modulus, the same for all its tets.

    Args:
        palette: the printer's materials.
        youngs_modulus: ``(m,)`` Pa, the continuous design.
        tet_kind: ``(m,)`` 0 soft, 1 always-rigid, 2 frame.
        tet_group: ``(m,)`` frame group index, -1 outside the frame.
    """
    e = np.asarray(youngs_modulus, dtype=np.float64).reshape(-1)
    kind = np.asarray(tet_kind, dtype=np.int64).reshape(-1)
    group = np.asarray(tet_group, dtype=np.int64).reshape(-1)
    if not len(e) == len(kind) == len(group):
        raise InputError(f"quantize: len(youngs_modulus) = {len(e)}, len(tet_kind) = {len(kind)}, "
                         f"len(tet_group) = {len(group)} must be equal")
    if np.any((kind < 0) | (kind > 2)):
        raise InputError("tet_kind: values must be 0 (soft), 1 (rigid) or 2 (frame)")
    if np.any((kind == TetKind.FRAME) & (group < 0)):
        raise InputError("tet_group: every frame tet (kind 2) needs a group index >= 0")
    material = np.where(kind == TetKind.RIGID, palette.rigid_index, palette.soft_index).astype(np.int64)
    n_groups = int(group.max()) + 1 if np.any(group >= 0) else 0
    frame = kind == TetKind.FRAME
    counts = np.bincount(group[frame], minlength=n_groups)
    # Groups are optimized as one value; average in log E in case a caller blended per tet.
    log_sum = np.bincount(group[frame], weights=np.log(np.where(frame, e, 1.0)[frame]), minlength=n_groups)
    group_continuous = np.where(counts > 0, np.exp(log_sum / np.maximum(counts, 1)), np.nan)
    group_material = np.full(n_groups, -1, dtype=np.int64)
    used = counts > 0
    if np.any(used):
        group_material[used] = palette.nearest(group_continuous[used])
    material[frame] = group_material[group[frame]]
    return Quantization(material=material, youngs_modulus=palette.youngs_moduli[material],
                        group_material=group_material, group_continuous=group_continuous)
