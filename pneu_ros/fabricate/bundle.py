"""Fabrication of a ``pneu design`` output directory (the design bundle).

Reads the bundle (:func:`pneu_ros.optimize.bundle.load_design_bundle`: mesh, E per tet, ν,
chamber and outer faces, pressures, names), the tet kinds and groups from its
``simulation.npz``, and the targets: from the bundle itself when it carries them (a
``targets`` field, or ``targets_<j>`` arrays in ``simulation.npz``), else from the design mesh
in ``DIR/frame/``. Simulates with :func:`pneu_ros.optimize.bundle.solve_bundle_shapes`, the same
solver set-up the optimizer used.
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..atomic import recover_before_reading
from ..errors import ConvergenceError, InputError
from ..progress import reporter
from .output import check_output_directory, write_fabrication
from ..optimize.palette import Palette, load_palette
from .pipeline import FabricateParams, FabricationInput, FabricationResult, ShapeSolver, fabricate

FABRICATION_DIR = "fabrication"


def _bundle_targets(directory: Path, bundle: Any, data: Any, n_outer: int) -> tuple[NDArray[np.float64], ...] | None:
    """Targets stored in the bundle itself (outer vertices, m), or None if it has none."""
    stored = getattr(bundle, "targets", None)
    if stored is None or len(stored) == 0:
        keys = sorted((k for k in data.files if k.startswith("targets_") and k[8:].isdigit()), key=lambda k: int(k[8:]))
        stored = [data[k] for k in keys] if keys else None
    if stored is None or len(stored) == 0:
        return None
    targets = []
    for j, t in enumerate(stored):
        t = np.asarray(t, dtype=np.float64)
        if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] < n_outer or not np.all(np.isfinite(t)):
            raise InputError(f"{directory}: target {j} has shape {t.shape}, expected ({n_outer}, 3) finite positions")
        targets.append(t[:n_outer])
    return tuple(targets)


def load_fabrication_input(directory: str | os.PathLike[str], need_targets: bool = True
                           ) -> tuple[FabricationInput, Any]:
    """A :class:`FabricationInput` and the loaded bundle from a design directory.

    With ``need_targets`` a bundle without targets (none stored in it and no ``frame/``
    design mesh) is an :class:`InputError`; without it the targets are left out.
    """
    from ..design.design_mesh import DesignMesh
    from ..optimize.bundle import SIMULATION_NPZ, load_design_bundle

    d = Path(directory)
    recover_before_reading(d)
    if not d.is_dir():
        raise InputError(f"{d}: no such directory")
    try:
        bundle = load_design_bundle(d)
        data = np.load(d / SIMULATION_NPZ)
        kind = np.asarray(data["tet_kind"], dtype=np.int64).reshape(-1)
        group = np.asarray(data["tet_group"], dtype=np.int64).reshape(-1)
        stored_targets = _bundle_targets(d, bundle, data, int(bundle.n_outer)) if need_targets else None
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{d / SIMULATION_NPZ}: unreadable or without tet kinds and groups "
                         f"({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    targets: tuple[NDArray[np.float64], ...] = ()
    frame_dir = d / "frame"
    if need_targets and stored_targets is not None:
        targets = stored_targets
    elif need_targets:
        if not (frame_dir / "design_mesh.npz").is_file():
            raise InputError(f"{frame_dir}: no design mesh with the targets (needed to compare the quantized "
                             f"design's Hausdorff); use --no-simulate to skip")
        design_mesh = DesignMesh.load(frame_dir)
        if design_mesh.mesh.n_tets != bundle.mesh.n_tets or design_mesh.mesh.n_vertices != bundle.mesh.n_vertices:
            raise InputError(f"{frame_dir}: its design mesh ({design_mesh.mesh.n_tets} tets) is not the bundle's "
                             f"({bundle.mesh.n_tets} tets)")
        targets = tuple(np.asarray(t, dtype=np.float64) for t in design_mesh.targets)
    if targets and len(targets) != len(bundle.pressures):
        raise InputError(f"{d}: {len(targets)} targets, but {len(bundle.pressures)} pressure lists in design.json")
    hausdorff = bundle.design.get("table1", {}).get("hausdorff")
    optimum = bundle.design.get("palette", {}).get("continuous_hausdorff")
    safety = bundle.design.get("strength", {}).get("safety_factor", 2.0)
    bound = bundle.design.get("optimization", {}).get("max_pressure")
    design = FabricationInput(
        mesh=bundle.mesh, youngs_modulus=bundle.youngs_modulus, tet_kind=kind, tet_group=group,
        chamber_faces=tuple(bundle.chamber_faces), outer_faces=bundle.outer_faces,
        poisson_ratio=bundle.poisson_ratio,
        pressures=tuple(np.asarray(p, dtype=np.float64) for p in bundle.pressures) if targets else (),
        targets=targets, target_names=tuple(bundle.target_names) if targets else (),
        chamber_names=tuple(bundle.chamber_names), fixed=bundle.fixed if bundle.fixed.any() else None,
        lame=bundle.lame, element=bundle.element,
        continuous_hausdorff=tuple(float(h) for h in hausdorff) if hausdorff else None,
        continuous_optimum_hausdorff=tuple(float(h) for h in optimum) if optimum else None,
        safety_factor=float(safety), supply_pressure=float(bound) if bound else None, name=d.resolve().name)
    return design, bundle


def _fabricate_settings(config: FabricateParams | Mapping[str, Any] | None) -> FabricateParams:
    """Settings from a :class:`FabricateParams`, a design configuration mapping (its
    ``fabricate`` section), or None (``config/design.yaml``): :func:`pneu_ros.config.design_config`."""
    from ..config import design_config

    if isinstance(config, FabricateParams):
        return config
    if config is not None and not isinstance(config, Mapping):
        raise InputError(f"fabricate config: expected FabricateParams or a mapping, got {type(config).__name__}")
    return design_config(config).fabricate

def bundle_shape_solver(bundle: Any, design: FabricationInput) -> ShapeSolver:
    """Simulate a modulus field on the bundle's set-up at each target's pressures (every vertex, m)."""
    from ..optimize.bundle import solve_bundle_shapes

    def simulate(youngs_modulus: NDArray[np.float64], poisson_ratio: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        variant = dataclasses.replace(bundle, youngs_modulus=np.asarray(youngs_modulus, dtype=np.float64),
                                      poisson_ratio=np.asarray(poisson_ratio, dtype=np.float64))
        out = []
        for name, pressures in zip(design.target_names, design.pressures, strict=True):
            outer, _, converged = solve_bundle_shapes(variant, pressures, whole_mesh=True)
            if not converged:
                raise ConvergenceError(f"simulate: {name}: equilibrium did not converge")
            out.append(outer)
        return out

    return simulate


def fabricate_bundle(bundle_dir: str | os.PathLike[str], output_dir: str | os.PathLike[str] | None = None,
                     config: FabricateParams | Mapping[str, Any] | None = None,
                     progress: Callable[[str], None] | None = None, *,
                     palette: Palette | str | os.PathLike[str] | None = None,
                     ports: Mapping[int, Any] | Mapping[str, Any] | Mapping[int | str, Any] | None = None,
                     pictures: bool = True) -> FabricationResult:
    """Fabricate a ``pneu design`` directory into ``output_dir`` (default ``bundle_dir/fabrication``).

    The output directory is written as a whole (atomically) and replaces an earlier one.

    Args:
        bundle_dir: the design bundle directory.
        output_dir: where to write (default ``bundle_dir/fabrication``).
        config: :class:`FabricateParams`, a design configuration mapping (section
            ``fabricate``), or None for ``config/design.yaml``.
        progress: called with each step's name as it starts.
        palette: a :class:`Palette` or a palette YAML (default ``config/materials.yaml``).
        ports: ``{chamber index or name: (3,) m}`` channel exit points (default: automatic).
        pictures: write the PNGs.

    Returns:
        The result with ``directory``, ``files``, ``report`` and ``summary_line()`` set.

    Raises:
        InputError: bad bundle, configuration, palette or port, or an output path that is a
            file or a non-empty directory other than an earlier fabrication output (nothing
            is written).
        RefusedError: the design cannot be made printable (no channel path, ...).
    """
    params = _fabricate_settings(config)
    out = Path(output_dir) if output_dir is not None else Path(bundle_dir) / FABRICATION_DIR
    check_output_directory(out)
    if not isinstance(palette, Palette):
        palette = load_palette(palette)
    design, bundle = load_fabrication_input(bundle_dir, need_targets=params.simulate)
    index_ports: dict[int, Any] = {}
    for key, point in (ports or {}).items():
        if isinstance(key, str) and key in design.chamber_names:
            index_ports[design.chamber_names.index(key)] = point
        elif isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            index_ports[int(key)] = point
        else:
            raise InputError(f"--port: {key!r} is not a chamber index or one of {', '.join(design.chamber_names)}")
    result = fabricate(design, params, palette, index_ports, bundle_shape_solver(bundle, design), progress)
    reporter(__name__, progress)("write files")
    files = write_fabrication(out, result, design, params.picture_dpi, pictures)
    return dataclasses.replace(result, directory=out, files=tuple(files))
