"""Writing a :class:`~pneu_ros.fabricate.pipeline.FabricationResult` into a directory.

Layout (lengths in mm in every mesh file)::

    parts/<k>_<material>.stl     one closed surface per printed material (k: palette index)
    object.3mf                   the same parts, one object each, materials assigned
    print_mesh.vtu               the tet mesh: material, E (continuous, printed), kind, group, and
                                 channel (the chamber whose channel passes through the tet, or -1)
    split/piece_<i>.3mf          each piece after the cuts, and split/piece_<i>/<material>.stl
    materials.png, error_map.png, split_plan.png
    fabrication.json             every figure of the report, machine-readable
    report.md                    the summary page
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_directory, write_text_atomic
from ..mesh import write_tet_mesh
from . import report
from .export import write_3mf, write_stl


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if np.isfinite(value) else None
    return value


def _write_into(directory: Path, result: Any, design: Any, dpi: int, pictures: bool) -> list[str]:
    palette = result.palette
    files: list[str] = []
    part_names = {k: f"{k}_{palette.materials[k].name}" for k in result.parts}
    for k, surface in sorted(result.parts.items()):
        name = f"parts/{part_names[k]}.stl"
        write_stl(directory / name, surface.vertices, surface.faces)
        files.append(name)
    materials_used = sorted(result.parts)
    write_3mf(directory / "object.3mf",
              [(part_names[k], result.parts[k].vertices, result.parts[k].faces) for k in materials_used],
              [(palette.materials[k].name, palette.materials[k].color) for k in materials_used],
              list(range(len(materials_used))))
    files.append("object.3mf")

    channel_of_tet = np.full(design.mesh.n_tets, -1, dtype=np.int64)
    for channel in result.channels:
        channel_of_tet[channel.tets] = channel.chamber
    write_tet_mesh(directory / "print_mesh.vtu", design.mesh, cell_data={
        "material": result.label, "E_continuous": np.asarray(design.youngs_modulus, dtype=np.float64),
        "E_printed": np.where(result.label >= 0, palette.youngs_moduli[np.maximum(result.label, 0)], 0.0),
        "kind": np.asarray(design.tet_kind, dtype=np.int64), "group": np.asarray(design.tet_group, dtype=np.int64),
        "channel": channel_of_tet})
    files.append("print_mesh.vtu")

    for index, (_key, piece) in enumerate(result.pieces.items()):
        materials = sorted(piece)
        for k in materials:
            name = f"split/piece_{index}/{part_names[k]}.stl"
            write_stl(directory / name, *piece[k])
            files.append(name)
        write_3mf(directory / f"split/piece_{index}.3mf", [(part_names[k], *piece[k]) for k in materials],
                  [(palette.materials[k].name, palette.materials[k].color) for k in materials],
                  list(range(len(materials))))
        files.append(f"split/piece_{index}.3mf")

    if pictures:
        report.draw_materials(directory / "materials.png", result, design, dpi)
        files.append("materials.png")
        if result.hausdorff_quantized is not None:
            report.draw_error_map(directory / "error_map.png", result, design, dpi)
            files.append("error_map.png")
        report.draw_split_plan(directory / "split_plan.png", result, design, dpi)
        files.append("split_plan.png")
        if result.strength is not None:
            from ..optimize.strength import draw_strength

            draw_strength(directory / "strength.png", result.strength, dpi)
            files.append("strength.png")

    summary = {
        "name": design.name,
        "mesh": {"n_vertices": design.mesh.n_vertices, "n_tets": design.mesh.n_tets},
        "palette": [{"name": m.name, "youngs_modulus": m.youngs_modulus, "poisson_ratio": m.poisson_ratio,
                     "shore": m.shore, "note": m.note} for m in palette.materials],
        "groups": {"continuous_E": result.quantization.group_continuous,
                   "material": result.quantization.group_material,
                   "printed_E": np.where(result.quantization.group_material >= 0,
                                         palette.youngs_moduli[np.maximum(result.quantization.group_material, 0)],
                                         np.nan)},
        "parts": {palette.materials[k].name: {"file": f"parts/{part_names[k]}.stl", "faces": len(s.faces),
                                               "volume_m3": s.volume, "split_vertices": s.n_split_vertices}
                  for k, s in sorted(result.parts.items())},
        "reassigned_tets": result.reassigned_tets,
        "channels": [{"chamber": design.chamber_names[c.chamber], "port_m": c.port, "length_m": c.length,
                      "radius_m": c.radius, "removed_volume_m3": c.removed_volume, "cost_m": c.cost,
                      "n_tets": len(c.tets), "frame_tets_removed": c.frame_tets_removed,
                      "centerline_m": c.centerline} for c in result.channels],
        "cut_planes": [{"normal": p.normal, "offset_m": p.offset, "score": p.score,
                        "chamber_area_m2": p.chamber_area, "material_area_m2": p.material_area,
                        "opens": [design.chamber_names[c] for c in p.opens_chambers]} for p in result.planes],
        "pieces": len(result.pieces),
        "hausdorff": {"target_names": list(design.target_names), "continuous": result.hausdorff_continuous,
                      "quantized": result.hausdorff_quantized, "printed": result.hausdorff_printed,
                      "optimizer_reported": design.continuous_hausdorff,
                      "continuous_optimum": design.continuous_optimum_hausdorff},
        "headlines": report.headlines(result, design),
        "strength": None if result.strength is None else result.strength.to_json(),
        "supply": supply_summary(design),
        "base_materials_Pa": result.base_materials, "volumes_m3": result.volumes, "checks": result.checks,
        "all_checks_pass": result.all_checks_pass,
        "timings_s": result.timings,
    }
    files += ["fabrication.json", "report.md"]
    summary["files"] = files
    write_text_atomic(directory / "fabrication.json", json.dumps(_jsonable(summary), indent=1) + "\n")
    write_text_atomic(directory / "report.md", report.summary_markdown(result, design, files))
    return files


def supply_summary(design: Any) -> dict[str, Any]:
    """Whether every designed pressure is within the supply the design was bounded by."""
    highest = max((float(np.max(p, initial=0.0)) for p in design.pressures), default=0.0)
    bound = design.supply_pressure
    return {"supply_pressure_Pa": bound, "highest_pressure_Pa": highest,
            "within": None if bound is None else bool(highest <= bound * (1 + 1e-9))}


def check_output_directory(directory: str | Path) -> None:
    """Refuse an output path that is a file, or a non-empty directory this stage did not write.

    The output replaces ``directory`` as a whole, so anything else there would be lost.
    """
    from ..atomic import check_creatable
    from ..errors import InputError

    d = Path(directory)
    check_creatable(d, "output")
    if d.exists() and not d.is_dir():
        raise InputError(f"{d}: exists and is not a directory (refusing to replace it with the fabrication output)")
    if d.is_dir() and any(d.iterdir()) and not (d / "fabrication.json").is_file():
        raise InputError(f"{d}: a non-empty directory without fabrication.json (not an earlier fabrication "
                         f"output); refusing to replace it")


def write_fabrication(directory: str | Path, result: Any, design: Any, dpi: int = 110,
                      pictures: bool = True) -> list[str]:
    """Write all outputs into ``directory`` as a whole (atomically); return the file names written.

    Raises:
        InputError: :func:`check_output_directory` refuses ``directory``.
    """
    check_output_directory(directory)
    with atomic_directory(directory) as staging:
        # A fresh directory: files of an earlier run (say, more pieces) must not linger.
        for child in staging.iterdir():
            shutil.rmtree(child) if child.is_dir() else child.unlink()
        return _write_into(staging, result, design, dpi, pictures)
