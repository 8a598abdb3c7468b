"""Pictures (PNG, matplotlib Agg) and the Markdown summary page of the fabrication stage.

- ``materials.png``: like Fig. 1(c): the printed materials in 3D (soft material see-through,
  frame and rigid material opaque, channels in red) beside an exact section of the printed
  parts through the first channel, coloured by material.
- ``error_map.png``: like Fig. 5 (right): per target, the simulated outer surface of the
  continuous and of the quantized design, coloured by the distance to the target (mm).
- ``split_plan.png``: the pieces after the cuts, pulled apart along the cut normals.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_path

_LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
_MAX_FACES_PER_SURFACE = 12000


def _shade(vertices: NDArray[np.float64], faces: NDArray[np.int64], rgb: Sequence[float] | NDArray[np.float64],
           alpha: float = 1.0) -> NDArray[np.float64]:
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    light = 0.45 + 0.55 * np.abs(normal @ _LIGHT)
    base = np.broadcast_to(np.asarray(rgb, dtype=np.float64)[..., :3], (len(faces), 3))
    return np.column_stack([np.clip(base * light[:, None], 0, 1), np.full(len(faces), alpha)])


def _thin(faces: NDArray[np.int64], limit: int = _MAX_FACES_PER_SURFACE) -> NDArray[np.int64]:
    """Every k-th face when a surface is too large to draw quickly (pictures only)."""
    if len(faces) <= limit:
        return np.arange(len(faces))
    return np.arange(0, len(faces), int(np.ceil(len(faces) / limit)))


def _axes_equal(ax: Any, points: NDArray[np.float64]) -> None:
    low, high = points.min(axis=0), points.max(axis=0)
    center, half = (low + high) / 2, max(float(np.max(high - low)) / 2, 1e-9)
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    ax.set_box_aspect((1, 1, 1), zoom=1.25)
    ax.set_axis_off()


def _draw_surface(ax: Any, vertices_mm: NDArray[np.float64], faces: NDArray[np.int64], colors: NDArray[np.float64],
                  edge: bool = False) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    keep = _thin(faces)
    collection = Poly3DCollection(vertices_mm[faces[keep]], facecolors=colors[keep],
                                  edgecolors=(0, 0, 0, 0.15) if edge else "none", linewidths=0.2)
    ax.add_collection3d(collection)


def _upright_basis(normal: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """In-plane axes (u, w) with w as close to +z as the plane allows, so sections stand upright."""
    from .split import plane_basis

    up = np.array([0.0, 0.0, 1.0]) - normal * normal[2]
    if np.linalg.norm(up) < 1e-6:
        return plane_basis(normal)
    w = up / np.linalg.norm(up)
    return np.cross(w, normal), w


def _section_plane(result: Any, design: Any) -> tuple[NDArray[np.float64], float, str]:
    """The picture's section: through the first channel (containing the straight line from its
    chamber to its port and, as far as possible, the vertical), else the first cut plane."""
    if result.channels:
        line = result.channels[0].centerline
        direction = line[-1] - line[0]
        normal = np.cross(direction, [0.0, 0.0, 1.0])
        if np.linalg.norm(normal) < 1e-9 * max(float(np.linalg.norm(direction)), 1e-300):
            normal = np.cross(direction, [1.0, 0.0, 0.0])
        normal /= np.linalg.norm(normal)
        channel_chamber = design.chamber_names[result.channels[0].chamber]
        return normal, float(normal @ line[0]), f"through the channel of {channel_chamber}"
    if result.planes:
        return np.array(result.planes[0].normal), float(result.planes[0].offset), "through cut plane 1"
    return np.array([0.0, 0.0, 1.0]), float(np.mean(design.mesh.vertices[:, 2])), "at mid height"


def _section_patches(vertices: NDArray[np.float64], faces: NDArray[np.int64], u: NDArray[np.float64],
                     w: NDArray[np.float64], normal: NDArray[np.float64], offset: float,
                     color: Sequence[float]) -> list[Any]:
    """Filled section (mm, in-plane axes u, w) of a closed part by the plane ``normal . x = offset``.

    Exact: manifold3d slices the part after a rotation taking the plane to z = offset; the
    contours (holes wound the other way) form one compound path, filled by the nonzero rule.
    """
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    from .csg import SCALE, to_manifold

    rotation = np.zeros((3, 4))
    rotation[:, :3] = np.stack([u, w, normal])
    contours = to_manifold(vertices, faces, "picture").transform(rotation).slice(offset * SCALE).to_polygons()
    patches = []
    points, codes = [], []
    for contour in contours:
        c = np.asarray(contour, dtype=np.float64)
        if len(c) < 3:
            continue
        points += [*c, c[0]]
        codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(c) - 1) + [MplPath.CLOSEPOLY]
    if points:
        patches.append(PathPatch(MplPath(np.array(points), codes), facecolor=color, edgecolor=color, linewidth=0.3))
    return patches


def draw_materials(path: Path, result: Any, design: Any, dpi: int) -> None:
    """``materials.png``: 3D materials and channels, and an exact section of the parts through
    the first channel (or the first cut plane)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    palette = result.palette
    figure = plt.figure(figsize=(11, 5.2))
    ax = figure.add_subplot(1, 2, 1, projection="3d")
    all_points = design.mesh.vertices[: design.n_outer_vertices] * 1e3
    for material, surface in sorted(result.parts.items()):
        soft = material == palette.soft_index
        colors = _shade(surface.vertices, surface.faces, palette.materials[material].color, 0.10 if soft else 1.0)
        _draw_surface(ax, surface.vertices * 1e3, surface.faces, colors)
    for channel in result.channels:
        line = channel.centerline * 1e3
        ax.plot(line[:, 0], line[:, 1], line[:, 2], color=(0.85, 0.05, 0.05), linewidth=3)
    _axes_equal(ax, all_points)
    ax.view_init(elev=18, azim=-60)
    ax.set_title("printed materials (soft see-through);\nair channels red", fontsize=10)

    ax2 = figure.add_subplot(1, 2, 2)
    normal, offset, what = _section_plane(result, design)
    u, w = _upright_basis(normal)
    for material, surface in sorted(result.parts.items()):
        color = palette.materials[material].color
        for patch in _section_patches(surface.vertices, surface.faces, u, w, normal, offset, color):
            ax2.add_patch(patch)
    ax2.autoscale()
    ax2.set_aspect("equal")
    ax2.set_xlabel("mm")
    ax2.set_ylabel("mm")
    n_text = ", ".join(f"{c:+.2f}" for c in normal)
    ax2.set_title(f"section {what} (normal {n_text});\nwhite: chambers and channels", fontsize=10)
    used = sorted(set(int(k) for k in result.label if k >= 0))
    handles = [Patch(facecolor=palette.materials[k].color, edgecolor="k",
                     label=f"{palette.materials[k].name} ({palette.materials[k].youngs_modulus / 1e6:.3g} MPa)")
               for k in used]
    ax2.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    figure.tight_layout()
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=dpi)
    plt.close(figure)


def draw_error_map(path: Path, result: Any, design: Any, dpi: int) -> None:
    """``error_map.png``: per target, continuous, quantized (and printed) simulations coloured by error (mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors as mcolors

    from ..optimize.metrics import vertex_errors

    n_outer = design.n_outer_vertices
    faces = np.asarray(design.outer_faces, dtype=np.int64)
    rows = len(design.targets)
    printed = printed_differs(result)
    columns = 4 if printed else 3
    series = [("continuous design", result.simulated_continuous, result.hausdorff_continuous),
              ("quantized frame", result.simulated_quantized, result.hausdorff_quantized)]
    if printed:
        series.append(("printed (palette moduli)", result.simulated_printed, result.hausdorff_printed))
    errors = [[vertex_errors(sim[j][:n_outer], np.asarray(target)[:n_outer], faces) * 1e3 for _, sim, _ in series]
              for j, target in enumerate(design.targets)]
    vmax = max(float(max(e.max() for e in row)) for row in errors) or 1e-6
    norm = mcolors.Normalize(0.0, vmax)
    colormap = plt.get_cmap("jet")
    figure = plt.figure(figsize=(3.4 * columns, 3.4 * rows))
    for j, target in enumerate(design.targets):
        t_mm = np.asarray(target)[:n_outer] * 1e3
        panels = [("target", t_mm, None)] + [(title, sim[j][:n_outer] * 1e3, errors[j][k])
                                             for k, (title, sim, _) in enumerate(series)]
        hausdorff = [None] + [h[j] for _, _, h in series]
        for k, (title, vertices, error) in enumerate(panels):
            ax = figure.add_subplot(rows, columns, columns * j + k + 1, projection="3d")
            if error is None:
                colors = _shade(vertices, faces, (0.75, 0.75, 0.78))
            else:
                face_error = error[faces].mean(axis=1)
                colors = _shade(vertices, faces, colormap(norm(face_error))[:, :3])
            _draw_surface(ax, vertices, faces, colors)
            _axes_equal(ax, np.vstack([t_mm, vertices]))
            ax.view_init(elev=18, azim=-60)
            subtitle = f"\nHausdorff {hausdorff[k]:.2e} of diagonal" if hausdorff[k] is not None else ""
            ax.set_title(f"{design.target_names[j]}: {title}{subtitle}", fontsize=9)
    figure.subplots_adjust(left=0.0, right=0.86, bottom=0.02, top=0.9, wspace=0.0, hspace=0.15)
    mappable = cm.ScalarMappable(norm=norm, cmap=colormap)
    figure.colorbar(mappable, cax=figure.add_axes((0.89, 0.15, 0.02, 0.7)), label="distance to target (mm)")
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=dpi)
    plt.close(figure)


def printed_differs(result: Any) -> bool:
    """Was the printed design simulated apart from the quantized one (its moduli differ)?"""
    if result.hausdorff_printed is None or not result.simulated_printed:
        return False
    return any(not np.array_equal(a, b)
               for a, b in zip(result.simulated_printed, result.simulated_quantized, strict=True))


def draw_split_plan(path: Path, result: Any, design: Any, dpi: int) -> None:
    """``split_plan.png``: pieces pulled apart along the cut normals, coloured by material."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    palette = result.palette
    figure = plt.figure(figsize=(6.5, 6))
    ax = figure.add_subplot(1, 1, 1, projection="3d")
    diagonal = float(np.linalg.norm(np.ptp(design.mesh.vertices, axis=0))) * 1e3
    points = []
    for key, piece in result.pieces.items():
        shift = sum(0.18 * diagonal * sign * np.array(plane.normal)
                    for sign, plane in zip(key, result.planes, strict=True))
        for material, (vertices, faces) in piece.items():
            v = vertices * 1e3 + shift
            soft = material == palette.soft_index
            _draw_surface(ax, v, faces, _shade(v, faces, palette.materials[material].color, 0.35 if soft else 1.0))
            points.append(v)
    if points:
        _axes_equal(ax, np.vstack(points))
    ax.view_init(elev=18, azim=-60)
    ax.set_title(f"split plan: {len(result.planes)} cut plane(s), {len(result.pieces)} pieces", fontsize=10)
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=dpi)
    plt.close(figure)


def headlines(result: Any, design: Any) -> list[str]:
    """The report's first lines: the supply, the strength, and what printing costs in shape."""
    from .output import supply_summary

    lines = []
    supply = supply_summary(design)
    if supply["supply_pressure_Pa"] is None:
        lines.append("supply: the design had no pressure bound; it asks up to "
                     f"{supply['highest_pressure_Pa'] / 1e3:.1f} kPa gauge (check your regulator)")
    else:
        verdict = "within" if supply["within"] else "ABOVE"
        lines.append(f"supply: every pressure {verdict} the supply {supply['supply_pressure_Pa'] / 1e3:.1f} kPa gauge "
                     f"(highest {supply['highest_pressure_Pa'] / 1e3:.1f} kPa)")
    if result.strength is not None:
        lines.append(result.strength.headline())
    optimum = design.continuous_optimum_hausdorff or design.continuous_hausdorff
    printed = result.hausdorff_printed or result.hausdorff_quantized
    if optimum and printed:
        # The optimizer's record in design.json may list fewer targets (as in the table below).
        ratio = max(p / max(o, 1e-300) for p, o in zip(printed, optimum, strict=False))
        lines.append(f"printed Hausdorff {', '.join(f'{h:.2e}' for h in printed)}: "
                     f"{ratio:.2f}x the continuous optimum's "
                     f"{', '.join(f'{h:.2e}' for h in optimum)} (target 1.25x)")
    return lines


def summary_markdown(result: Any, design: Any, files: Sequence[str]) -> str:
    """The short report page (Markdown)."""
    palette = result.palette
    q = result.quantization
    lines = [f"# Fabrication report: {design.name}", ""]
    status = "all checks pass" if result.all_checks_pass else "SOME CHECKS FAIL"
    lines += [f"Tet mesh: {design.mesh.n_vertices} vertices, {design.mesh.n_tets} tets; "
              f"{len(design.chamber_faces)} chamber(s), {len(design.targets)} target(s). **{status}.**", ""]
    lines += [f"- {line}" for line in headlines(result, design)] + [""]
    lines += ["![materials](materials.png)", ""]
    lines += ["## Materials printed", "", "| material | Shore | E (MPa) | ν | tets | volume (mm³) |",
              "|---|---|---|---|---|---|"]
    volumes = np.bincount(np.maximum(result.label, 0), weights=np.where(result.label >= 0, design.mesh.volumes, 0.0),
                          minlength=len(palette.materials))
    counts = np.bincount(np.maximum(result.label, 0), weights=(result.label >= 0).astype(float),
                         minlength=len(palette.materials))
    for k, m in enumerate(palette.materials):
        if counts[k]:
            lines.append(f"| {m.name} | {m.shore} | {m.youngs_modulus / 1e6:.3g} | {m.poisson_ratio:g} | "
                         f"{int(counts[k])} | {volumes[k] * 1e9:.1f} |")
    lines += ["", "Sources of the figures: see `config/materials.yaml` (approximate values, each with its note).", ""]
    for name, pair in result.base_materials.items():
        ratio = pair["palette_Pa"] / pair["design_Pa"]
        if not 0.9 <= ratio <= 1.1:
            lines += [f"Note: the design used {pair['design_Pa'] / 1e6:.3g} MPa for the tets printed in {name}, "
                      f"whose palette modulus is {pair['palette_Pa'] / 1e6:.3g} MPa ({ratio:.2f}×).", ""]
    used = q.group_material >= 0
    if np.any(used):
        ratio = np.abs(np.log(palette.youngs_moduli[q.group_material[used]] / q.group_continuous[used]))
        lines += [f"Frame groups: {int(used.sum())}, quantized to the nearest palette entry in log E; "
                  f"largest change factor {float(np.exp(ratio.max())):.2f}×, "
                  f"median {float(np.exp(np.median(ratio))):.2f}×.", ""]
    if result.reassigned_tets:
        lines += [f"{result.reassigned_tets} tet(s) changed material so that every part is a 2-manifold.", ""]
    lines += ["## Shape error (Hausdorff distance / target bounding-box diagonal)", ""]
    if result.hausdorff_quantized is None:
        lines += ["Not simulated (no targets, or `fabricate.simulate: false`).", ""]
    else:
        printed = result.hausdorff_printed
        lines += ["| target | continuous design | quantized design | printed design | optimizer's report |",
                  "|---|---|---|---|---|"]
        for j, name in enumerate(design.target_names):
            reported = (f"{design.continuous_hausdorff[j]:.3e}" if design.continuous_hausdorff is not None
                        and j < len(design.continuous_hausdorff) else "–")
            printed_cell = f"{printed[j]:.3e}" if printed is not None else "–"
            lines.append(f"| {name} | {result.hausdorff_continuous[j]:.3e} | {result.hausdorff_quantized[j]:.3e} | "
                         f"{printed_cell} | {reported} |")
        lines += ["", "Continuous: the optimized moduli. Quantized: every frame group at its nearest palette "
                  "material (log E), soft and always-rigid tets at the design's moduli, so the column shows "
                  "what quantizing alone does. Printed: every tet at its palette modulus "
                  + ("(the same as quantized: the design's base moduli are the palette's)."
                     if not printed_differs(result)
                     else "(differs because the design's base moduli are not the palette's; see the notes above)."),
                  "Same pressures in all three; channels are not simulated.", "",
                  "![error map](error_map.png)", ""]
    if result.strength is not None:
        lines += ["## Strength", "",
                  f"Per target and printed material, the largest principal stretch and Cauchy stress "
                  f"of the printed design's simulation, and the safety factor they leave to the material's "
                  f"approximate data-sheet limits (`config/materials.yaml`); "
                  f"required: {result.strength.safety_factor:g}.",
                  ""] + result.strength.markdown_table() + ["", "![strength](strength.png)", ""]
    lines += ["## Air channels", "",
              f"Radius {1e3 * result.channels[0].radius:g} mm, routed automatically (shortest path "
              "through stiff material, avoiding the frame and other chambers) and cut exactly from every "
              "part: the channel is every point within the radius of its centre line.", "",
              "| chamber | port (mm) | length (mm) | material removed (mm³) | frame tets crossed "
              "| open (centre line in air) |",
              "|---|---|---|---|---|---|"]
    connects = result.checks["channels_connect"]["chambers"]
    for ch in result.channels:
        name = design.chamber_names[ch.chamber]
        port = ", ".join(f"{c * 1e3:.1f}" for c in ch.port)
        lines.append(f"| {name} | {port} | {ch.length * 1e3:.1f} | {ch.removed_volume * 1e9:.1f} | "
                     f"{ch.frame_tets_removed} | {'yes' if connects[name] else 'NO'} |")
    lines += ["", "## Checks", "", "| check | result | value |", "|---|---|---|"]
    for name, check in result.checks.items():
        value = {k: v for k, v in check.items() if k not in ("pass", "walls_m", "details")}
        lines.append(f"| {name} | {'pass' if check['pass'] else 'FAIL'} | {_short(value)} |")
    lines += ["", "## Split plan", "",
              f"{len(result.planes)} cut plane(s), {len(result.pieces)} pieces (each piece one STL per material "
              "and a 3MF, in `split/`). Score = share of the cut area through chambers or stiff material.", "",
              "| plane | normal | offset (mm) | score | chambers opened |", "|---|---|---|---|---|"]
    for k, plane in enumerate(result.planes):
        normal = ", ".join(f"{c:+.3f}" for c in plane.normal)
        opened = ", ".join(design.chamber_names[c] for c in plane.opens_chambers)
        lines.append(f"| {k + 1} | {normal} | {plane.offset * 1e3:.2f} | {plane.score:.2f} | {opened} |")
    lines += ["", "![split plan](split_plan.png)", "", "## Timings", "",
              "| step | s |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in result.timings.items()]
    lines += ["", "## Files", ""] + [f"- `{f}`" for f in files] + [""]
    return "\n".join(lines)


def _short(value: dict[str, Any]) -> str:
    parts = []
    for k, v in value.items():
        if isinstance(v, float):
            parts.append(f"{k} {v:.3g}")
        elif isinstance(v, dict):
            entries = ", ".join(f"{name} {'yes' if ok else 'no'}" if isinstance(ok, bool) else f"{name} {ok}"
                                for name, ok in v.items())
            parts.append(f"{k}: " + entries)
        elif isinstance(v, list):
            parts.append(f"{k} " + ", ".join(f"{x:.3g}" for x in v))
        else:
            parts.append(f"{k} {v}")
    return "; ".join(parts)
