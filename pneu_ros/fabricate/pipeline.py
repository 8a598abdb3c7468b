"""The fabrication stage: a designed object in, printable files and a report out (Sec. 6).

:func:`fabricate` works on explicit arrays (:class:`FabricationInput`) and returns a
:class:`FabricationResult`; :func:`write_fabrication` writes it into a directory atomically.
:func:`fabricate_bundle` does both for a design bundle written by ``pneu design``.

Order of work: quantize the frame groups onto the palette; route the air channels through
the printed (quantized) materials; extract one 2-manifold surface per material from the tets
(repairing pinches); cut the channels out of every surface exactly (:mod:`.csg`); check them;
plan the cuts and cut the pieces; simulate the continuous, quantized and printed designs
under the design's pressures and compare them with the targets.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..progress import reporter
from ..mesh import TetMesh
from .channels import (Channel, ChannelParams, channel_is_open, point_segment_distances, resample_polyline,
                       route_channels)
from .csg import SCALE, channel_solid, from_manifold, object_solid, to_manifold
from ..optimize.palette import Palette, Quantization, load_palette, quantize_design
from .parts import PartSurface, make_parts_manifold
from .split import CutPlane, split_surface, suggest_cut_planes

# Print pieces after the cuts: {side signs: {palette index: (V (k, 3) m, F (g, 3))}}.
Pieces = dict[tuple[int, ...], dict[int, tuple[NDArray[np.float64], NDArray[np.int64]]]]

# Simulates a design: Young's modulus per tet (m,) Pa -> deformed tet-mesh vertices (n, 3) m per target.
ShapeSolver = Callable[[NDArray[np.float64], NDArray[np.float64]], Sequence[NDArray[np.float64]]]


@dataclasses.dataclass(frozen=True)
class FabricateParams:
    """Fabrication settings; ``config/design.yaml`` section ``fabricate`` holds the same defaults.

    Attributes:
        channel_radius: m (paper: 2 mm).
        min_wall_thickness: m, least material between two cavities, and between a cavity and
            the outside away from its own port.
        channel_soft_cost: channel routing cost per metre in the softest material (1 in the stiffest).
        channel_frame_cost: routing cost per metre through the frame.
        port_radius: m, outer triangles this close to a given port point are channel exits.
        channel_smoothing_iterations: smoothing passes over each channel's centre line.
        channel_segments: edges around each polyhedral sphere of the channel solid.
        split_vertex_separation: m, how far split copies of a pinched vertex are moved apart.
        max_cut_planes: at most this many cut planes; 0 means one per chamber at most.
        hausdorff_samples: points sampled per surface for the Hausdorff distance.
        seed: random seed of the Hausdorff sampling.
        simulate: simulate the continuous and quantized designs (False: report no Hausdorff).
        simulate_printed: also simulate the printed design, every tet at its palette modulus
            (soft and always-rigid tets too). The quantized simulation keeps those at the
            design's moduli, so that it shows what quantizing the frame alone does; when the
            design's base moduli are not the palette's, the printed one differs.
        picture_dpi: resolution of the report's PNGs.
    """

    channel_radius: float = 2.0e-3
    min_wall_thickness: float = 1.0e-3
    channel_soft_cost: float = 4.0
    channel_frame_cost: float = 40.0
    port_radius: float = 3.0e-3
    channel_smoothing_iterations: int = 10
    channel_segments: int = 24
    split_vertex_separation: float = 2.0e-6
    max_cut_planes: int = 0
    hausdorff_samples: int = 20000
    seed: int = 0
    simulate: bool = True
    simulate_printed: bool = True
    picture_dpi: int = 110

    def __post_init__(self) -> None:
        if not self.split_vertex_separation > 0:
            raise InputError(f"fabricate.split_vertex_separation: must be > 0 m, got {self.split_vertex_separation}")
        if self.channel_segments < 8:
            raise InputError(f"fabricate.channel_segments: must be >= 8, got {self.channel_segments}")
        if self.max_cut_planes < 0:
            raise InputError(f"fabricate.max_cut_planes: must be >= 0, got {self.max_cut_planes}")
        if self.hausdorff_samples < 1:
            raise InputError(f"fabricate.hausdorff_samples: must be >= 1, got {self.hausdorff_samples}")
        if not 30 <= self.picture_dpi <= 600:
            raise InputError(f"fabricate.picture_dpi: must lie in [30, 600], got {self.picture_dpi}")
        self.channel_params()

    def channel_params(self) -> ChannelParams:
        return ChannelParams(radius=self.channel_radius, min_wall_thickness=self.min_wall_thickness,
                             soft_cost=self.channel_soft_cost, frame_cost=self.channel_frame_cost,
                             port_radius=self.port_radius, smoothing_iterations=self.channel_smoothing_iterations)


@dataclasses.dataclass(frozen=True, eq=False)
class FabricationInput:
    """A designed object.

    Attributes:
        mesh: design tet mesh, m; ``mesh.vertices[:n_outer]`` are the outer surface's vertices.
        youngs_modulus: ``(m,) float64`` Pa per tet, the optimized (continuous) design.
        tet_kind: ``(m,)`` 0 soft, 1 always-rigid, 2 frame.
        tet_group: ``(m,)`` frame group or -1.
        chamber_faces: per chamber, ``(f, 3)`` wall triangles (mesh vertex indices).
        outer_faces: ``(f, 3)`` outer surface triangles.
        poisson_ratio: ``(m,)`` ν per tet used by the design's simulation (or one value).
        pressures: per target, ``(c,)`` Pa gauge chamber pressures.
        targets: per target, ``(n_outer, 3)`` m outer-vertex positions.
        target_names, chamber_names: labels (defaults ``target 0``..., ``chamber 0``...).
        fixed: ``(n,) bool`` vertices held in place by the design's simulation, or None.
        lame: the FEM core's Lamé convention (``paper`` or ``standard``).
        element: the FEM core's tet element (``nodal_pressure`` or ``linear``).
        continuous_hausdorff: the optimizer's Hausdorff per target (relative), if known: the
            design as handed over (on the palette when the palette stage ran).
        continuous_optimum_hausdorff: the continuous optimum's, before the palette stage (None:
            no palette stage, or not known).
        safety_factor: the strength report's required factor (the design's).
        supply_pressure: the pressure bound the design was made for, Pa gauge (None: none).
        name: what the object is called in the report.
    """

    mesh: TetMesh
    youngs_modulus: NDArray[np.float64]
    tet_kind: NDArray[np.int64]
    tet_group: NDArray[np.int64]
    chamber_faces: tuple[NDArray[np.int64], ...]
    outer_faces: NDArray[np.int64]
    poisson_ratio: float | NDArray[np.float64] = 0.49
    pressures: tuple[NDArray[np.float64], ...] = ()
    targets: tuple[NDArray[np.float64], ...] = ()
    target_names: tuple[str, ...] = ()
    chamber_names: tuple[str, ...] = ()
    fixed: NDArray[np.bool_] | None = None
    lame: str = "paper"
    element: str = "nodal_pressure"
    continuous_hausdorff: tuple[float, ...] | None = None
    continuous_optimum_hausdorff: tuple[float, ...] | None = None
    safety_factor: float = 2.0
    supply_pressure: float | None = None
    name: str = "design"

    def __post_init__(self) -> None:
        m = self.mesh.n_tets
        for field_name in ("youngs_modulus", "tet_kind", "tet_group"):
            values = np.asarray(getattr(self, field_name)).reshape(-1)
            if len(values) != m:
                raise InputError(f"{field_name}: len = {len(values)}, but the mesh has {m} tets")
        if not self.chamber_faces:
            raise InputError("chamber_faces: the design has no chambers")
        if len(self.pressures) != len(self.targets):
            raise InputError(f"pressures: {len(self.pressures)} lists, but {len(self.targets)} targets")
        n_outer = int(np.asarray(self.outer_faces).max()) + 1
        for j, (p, t) in enumerate(zip(self.pressures, self.targets, strict=True)):
            if np.asarray(p).reshape(-1).shape != (len(self.chamber_faces),):
                raise InputError(f"pressures[{j}]: expected {len(self.chamber_faces)} values (one per chamber), "
                                 f"got {np.asarray(p).size}")
            if np.asarray(t).shape[0] < n_outer or np.asarray(t).ndim != 2:
                raise InputError(f"targets[{j}]: expected ({n_outer}, 3) outer-vertex positions, "
                                 f"got {np.asarray(t).shape}")
        if not self.target_names:
            object.__setattr__(self, "target_names", tuple(f"target {j}" for j in range(len(self.targets))))
        if not self.chamber_names:
            object.__setattr__(self, "chamber_names", tuple(f"chamber {c}" for c in range(len(self.chamber_faces))))

    @property
    def n_outer_vertices(self) -> int:
        return int(np.asarray(self.outer_faces).max()) + 1


@dataclasses.dataclass(frozen=True, eq=False)
class FabricationResult:
    """Everything :func:`write_fabrication` writes.

    Attributes:
        palette, quantization: the materials and the per-tet assignment.
        channels: one per chamber.
        label: ``(m,) int64`` printed material per tet after the pinch repair (the channels are
            cut from the surfaces, not from the tets).
        reassigned_tets: tets whose material was changed to make a surface manifold.
        parts: ``{palette index: surface}``, one closed 2-manifold per printed material, the
            channels cut out (``source_vertex`` and ``face_tet`` are -1 after the cut).
        planes: suggested cut planes.
        pieces: ``{side signs: {palette index: (V m, F)}}`` after the cuts.
        checks: named pass/fail checks with their measured values.
        volumes: m^3 figures: object (outer minus chambers), channels, parts.
        hausdorff_continuous, hausdorff_quantized, hausdorff_printed: per target, relative to
            the target's bounding-box diagonal (None if not simulated; printed is None also when
            not asked for, and equals quantized when the design's bases are the palette's).
        simulated_continuous, simulated_quantized, simulated_printed: per target, deformed
            vertices (n, 3) m.
        min_wall: m, the thinnest wall found between cavities (and cavities and the outside).
        base_materials: per base material, its palette modulus and the design's (median), Pa.
        strength: the printed design's :class:`pneu_ros.optimize.strength.StrengthReport` at its
            simulated states (None if not simulated).
        timings: seconds per step.
        directory: where :func:`write_fabrication` wrote the files (None until written;
            :func:`~pneu_ros.fabricate.bundle.fabricate_bundle` fills it in).
        files: the files written, relative to ``directory``.
    """

    palette: Palette
    quantization: Quantization
    channels: tuple[Channel, ...]
    label: NDArray[np.int64]
    reassigned_tets: int
    parts: dict[int, PartSurface]
    planes: tuple[CutPlane, ...]
    pieces: Pieces
    checks: dict[str, dict[str, Any]]
    volumes: dict[str, float]
    hausdorff_continuous: tuple[float, ...] | None
    hausdorff_quantized: tuple[float, ...] | None
    simulated_continuous: tuple[NDArray[np.float64], ...]
    simulated_quantized: tuple[NDArray[np.float64], ...]
    min_wall: float
    base_materials: dict[str, dict[str, float]]
    timings: dict[str, float]
    hausdorff_printed: tuple[float, ...] | None = None
    simulated_printed: tuple[NDArray[np.float64], ...] = ()
    strength: Any = None
    directory: Path | None = None
    files: tuple[str, ...] = ()

    @property
    def all_checks_pass(self) -> bool:
        return all(bool(c["pass"]) for c in self.checks.values())

    @property
    def failed_checks(self) -> tuple[str, ...]:
        return tuple(name for name, check in self.checks.items() if not check["pass"])

    @property
    def report(self) -> Path | None:
        """The summary page ``report.md`` (None until written)."""
        return self.directory / "report.md" if self.directory is not None else None

    def summary_line(self) -> str:
        """One line: parts and materials, channels, split, both Hausdorffs, checks."""
        names = ", ".join(self.palette.materials[k].name for k in sorted(self.parts))
        radius = f" of {self.channels[0].radius * 1e3:g} mm" if self.channels else ""
        line = (f"{len(self.parts)} material part(s) ({names}), {len(self.channels)} air channel(s){radius}, "
                f"{len(self.planes)} cut plane(s) -> {len(self.pieces)} piece(s)")
        if self.hausdorff_quantized is not None and self.hausdorff_continuous is not None:
            line += (f", Hausdorff continuous {', '.join(f'{h:.2e}' for h in self.hausdorff_continuous)}"
                     f" / quantized {', '.join(f'{h:.2e}' for h in self.hausdorff_quantized)}")
            if self.hausdorff_printed is not None:
                line += f" / printed {', '.join(f'{h:.2e}' for h in self.hausdorff_printed)}"
            line += " of the diagonal"
        else:
            line += ", not simulated"
        failed = self.failed_checks
        line += f", checks: {'all ' + str(len(self.checks)) + ' pass' if not failed else 'FAILED ' + ', '.join(failed)}"
        return line


def fem_shape_solver(design: FabricationInput, fem_params: Any = None) -> ShapeSolver:
    """A :data:`ShapeSolver` that runs the FEM core under the design's pressures, one solve per target."""
    from ..errors import ConvergenceError
    from ..fem import ElasticModel
    from ..fem.equilibrium import solve_equilibrium
    from ..fem.params import FemParams

    params = fem_params if fem_params is not None else FemParams(lame=design.lame, element=design.element)

    def simulate(youngs_modulus: NDArray[np.float64], poisson_ratio: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        model = ElasticModel(design.mesh, youngs_modulus, poisson_ratio, lame=params.lame, element=params.element)
        out = []
        for j, pressures in enumerate(design.pressures):
            result = solve_equilibrium(model, list(design.chamber_faces), np.asarray(pressures, dtype=np.float64),
                                       fixed=design.fixed, params=params)
            if not result.converged:
                raise ConvergenceError(f"simulate: {design.target_names[j]}: equilibrium did not converge "
                                       f"(relative residual {result.residual:.2e})")
            out.append(np.asarray(result.x))
        return out

    return simulate


def _hausdorff(design: FabricationInput, simulated: Sequence[NDArray[np.float64]], params: FabricateParams
               ) -> tuple[float, ...]:
    from ..optimize.metrics import bbox_diagonal, hausdorff_distance

    n_outer = design.n_outer_vertices
    faces = np.asarray(design.outer_faces, dtype=np.int64)
    return tuple(hausdorff_distance(x[:n_outer], faces, np.asarray(t)[:n_outer], faces,
                                    n_samples=params.hausdorff_samples, seed=params.seed,
                                    relative_to=bbox_diagonal(np.asarray(t)[:n_outer]))
                 for x, t in zip(simulated, design.targets, strict=True))


def _wall_thickness(design: FabricationInput, channels: Sequence[Channel]) -> tuple[float, dict[str, float]]:
    """Thinnest walls, m: chamber-outside, chamber-chamber, channel-other chamber, channel-channel.

    A channel is the set of points within its radius of its centre line, so its distance to a
    surface is the centre line's (sampled every radius / 4) minus the radius: exact up to
    the sampling.
    """
    from ..mesh import point_surface_distance

    v = design.mesh.vertices
    outer = np.asarray(design.outer_faces, dtype=np.int64)
    walls: dict[str, float] = {}
    chambers = [np.asarray(f, dtype=np.int64) for f in design.chamber_faces]
    for c, faces in enumerate(chambers):
        points = v[np.unique(faces)]
        walls[f"{design.chamber_names[c]} to outside"] = float(point_surface_distance(points, v, outer).min())
        for d in range(c + 1, len(chambers)):
            walls[f"{design.chamber_names[c]} to {design.chamber_names[d]}"] = float(
                point_surface_distance(points, v, chambers[d]).min())
    for channel in channels:
        samples = resample_polyline(channel.centerline, channel.radius / 4)
        name = f"channel of {design.chamber_names[channel.chamber]}"
        for d, faces in enumerate(chambers):
            if d != channel.chamber:
                walls[f"{name} to {design.chamber_names[d]}"] = float(
                    point_surface_distance(samples, v, faces).min() - channel.radius)
        for other in channels:
            if other.chamber > channel.chamber:
                walls[f"{name} to channel of {design.chamber_names[other.chamber]}"] = float(
                    point_segment_distances(samples, other.centerline).min() - channel.radius - other.radius)
    return (min(walls.values()) if walls else float("inf")), walls


@dataclasses.dataclass(frozen=True, eq=False)
class _TetMaterials:
    """Per tet ``(m,)``: the printed material and the moduli (Pa) and ν of the three simulations.

    The quantized simulation isolates what quantizing the frame does: tets still printed in
    their base material keep the design's modulus and ν; the printed one takes the palette's.
    """

    label: NDArray[np.int64]
    design_modulus: NDArray[np.float64]
    design_poisson: NDArray[np.float64]
    quantized_modulus: NDArray[np.float64]
    quantized_poisson: NDArray[np.float64]
    printed_modulus: NDArray[np.float64]
    printed_poisson: NDArray[np.float64]


def _tet_materials(design: FabricationInput, palette: Palette, quantization: Quantization, kind: NDArray[np.int64],
                   label: NDArray[np.int64]) -> _TetMaterials:
    design_modulus = np.asarray(design.youngs_modulus, dtype=np.float64).reshape(-1)
    design_poisson = np.broadcast_to(np.asarray(design.poisson_ratio, dtype=np.float64), (design.mesh.n_tets,))
    keeps_base = (kind != 2) & (label == quantization.material)
    printed_modulus, printed_poisson = palette.youngs_moduli[label], palette.poisson_ratios[label]
    return _TetMaterials(label=label, design_modulus=design_modulus, design_poisson=design_poisson,
                         quantized_modulus=np.where(keeps_base, design_modulus, printed_modulus),
                         quantized_poisson=np.where(keeps_base, design_poisson, printed_poisson),
                         printed_modulus=printed_modulus, printed_poisson=printed_poisson)


def _print_surfaces(design: FabricationInput, params: FabricateParams, palette: Palette, material: NDArray[np.int64],
                    channels: tuple[Channel, ...]
                    ) -> tuple[dict[int, PartSurface], NDArray[np.int64], int, tuple[Channel, ...], float]:
    """One 2-manifold surface per printed material with the channels cut out exactly.

    Returns the parts by palette index, the printed material per tet after the pinch repair,
    how many tets the repair reassigned, the channels with the volume each removes (m³), and
    the volume all channels remove together (m³).
    """
    mesh = design.mesh
    tet_parts, label, reassigned = make_parts_manifold(mesh.vertices, mesh.tets, material,
                                                       params.split_vertex_separation)
    # The channels are exact capsule chains cut from every part (module csg), not tets.
    tube = channel_solid([c.centerline for c in channels], params.channel_radius, params.channel_segments)
    parts: dict[int, PartSurface] = {}
    for index, surface in tet_parts.items():
        cut = to_manifold(surface.vertices, surface.faces, f"print surface {palette.materials[index].name}") - tube
        if cut.is_empty():
            continue
        v, f = from_manifold(cut)
        parts[index] = PartSurface(v, f, np.full(len(v), -1, dtype=np.int64), np.full(len(f), -1, dtype=np.int64),
                                   surface.n_split_vertices)
    solid = object_solid(mesh.vertices, design.outer_faces, design.chamber_faces)
    channels = tuple(dataclasses.replace(c, removed_volume=float(
        (solid ^ channel_solid([c.centerline], c.radius, params.channel_segments)).volume()) / SCALE ** 3)
        for c in channels)
    return parts, label, reassigned, channels, float((solid ^ tube).volume()) / SCALE ** 3


def _check_print(design: FabricationInput, params: FabricateParams, palette: Palette, parts: dict[int, PartSurface],
                 channels: tuple[Channel, ...], channel_volume: float
                 ) -> tuple[dict[str, dict[str, Any]], dict[str, float], float]:
    """The print checks (watertight, no self-intersection, no overlap between materials, volume,
    open channels, wall thickness); returns them, the volumes (m³) and the thinnest wall (m)."""
    import manifold3d

    from ..mesh import signed_volume
    from .export import surface_is_watertight, surface_self_intersects

    mesh = design.mesh
    checks: dict[str, dict[str, Any]] = {}
    watertight = {palette.materials[k].name: surface_is_watertight(s.vertices, s.faces) for k, s in parts.items()}
    checks["watertight"] = {"pass": all(watertight.values()), "watertight": watertight}
    intersecting = {palette.materials[k].name: surface_self_intersects(s.vertices, s.faces) for k, s in parts.items()}
    checks["no_self_intersection"] = {"pass": not any(intersecting.values()), "intersecting": intersecting}
    # Overlap between materials: what the parts' volumes add up to beyond their exact union.
    # Split copies at saddle vertices move up to split_vertex_separation into a neighbour
    # (module parts), so the check bounds the overlap's mean depth over the parts' surfaces.
    solids = [to_manifold(s.vertices, s.faces, f"print surface {palette.materials[k].name}") for k, s in parts.items()]
    total = float(sum(solid.volume() for solid in solids))
    union = float(manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add).volume()) if solids else 0.0
    overlap = max(0.0, total - union) / SCALE ** 3
    area = float(sum(solid.surface_area() for solid in solids)) / SCALE ** 2
    depth = overlap / area if area > 0 else 0.0
    checks["material_overlap"] = {"pass": depth <= 0.01 * params.split_vertex_separation, "overlap_m3": overlap,
                                  "mean_depth_m": depth, "limit_m": 0.01 * params.split_vertex_separation}
    # From the input surfaces, not the tets: what the parts must add up to.
    chambers_volume = float(sum(abs(signed_volume(mesh.vertices, f)) for f in design.chamber_faces))
    object_volume = signed_volume(mesh.vertices, design.outer_faces) - chambers_volume
    parts_volume = float(sum(s.volume for s in parts.values()))
    expected = object_volume - channel_volume
    volume_error = abs(parts_volume - expected) / expected
    checks["volume"] = {"pass": volume_error <= 0.01, "relative_error": volume_error}
    openings = {design.chamber_names[ch.chamber]: channel_is_open(
        ch, [(s.vertices, s.faces) for s in parts.values()], mesh.vertices, design.chamber_faces, design.outer_faces)
        for ch in channels}
    checks["channels_connect"] = {"pass": all(o["open"] for o in openings.values()),
                                  "chambers": {name: bool(o["open"]) for name, o in openings.items()},
                                  "details": openings}
    min_wall, walls = _wall_thickness(design, channels)
    checks["min_wall_thickness"] = {"pass": min_wall >= params.min_wall_thickness, "min_m": min_wall,
                                    "required_m": params.min_wall_thickness, "walls_m": walls}
    volumes = {"object": object_volume, "channels": channel_volume, "parts": parts_volume, "chambers": chambers_volume}
    return checks, volumes, min_wall


def _split_plan(design: FabricationInput, params: FabricateParams, palette: Palette, parts: dict[int, PartSurface],
                printed_modulus: NDArray[np.float64]
                ) -> tuple[tuple[CutPlane, ...], Pieces, bool]:
    """Cut planes through chambers and stiff material, the pieces they cut, and whether every
    piece is watertight."""
    from .export import surface_is_watertight

    moduli = palette.youngs_moduli
    stiffness = np.clip((np.log(printed_modulus) - np.log(moduli[0]))
                        / (np.log(moduli[-1]) - np.log(moduli[0])), 0.0, 1.0)
    planes = suggest_cut_planes(design.mesh, stiffness, design.chamber_faces, design.n_outer_vertices,
                                params.max_cut_planes or None)
    pieces: Pieces = {}
    for material, surface in parts.items():
        for key, piece in split_surface(surface.vertices, surface.faces, planes).items():
            pieces.setdefault(key, {})[material] = piece
    pieces = dict(sorted(pieces.items()))
    watertight = all(surface_is_watertight(v, f) for piece in pieces.values() for v, f in piece.values())
    return planes, pieces, watertight


@dataclasses.dataclass(frozen=True, eq=False)
class _Simulations:
    """The continuous, quantized and printed designs simulated under the design's pressures."""

    continuous: tuple[NDArray[np.float64], ...] = ()
    quantized: tuple[NDArray[np.float64], ...] = ()
    printed: tuple[NDArray[np.float64], ...] = ()
    hausdorff_continuous: Any = None
    hausdorff_quantized: Any = None
    hausdorff_printed: Any = None
    strength: Any = None


def _simulate(design: FabricationInput, params: FabricateParams, palette: Palette, shape_solver: ShapeSolver | None,
              materials: _TetMaterials) -> _Simulations:
    """Simulate the three designs (channels left out: the paper finds a 2 mm channel has little
    effect), their Hausdorff distances to the targets, and the printed design's strength."""
    simulate = shape_solver if shape_solver is not None else fem_shape_solver(design)
    continuous = tuple(simulate(materials.design_modulus, materials.design_poisson))
    quantized = tuple(simulate(materials.quantized_modulus, materials.quantized_poisson))
    hausdorff_quantized = _hausdorff(design, quantized, params)
    printed: tuple[NDArray[np.float64], ...] = ()
    hausdorff_printed = strength = None
    if params.simulate_printed:
        if (np.allclose(materials.printed_modulus, materials.quantized_modulus, rtol=1e-12, atol=0.0)
                and np.allclose(materials.printed_poisson, materials.quantized_poisson, rtol=1e-12, atol=0.0)):
            printed, hausdorff_printed = quantized, hausdorff_quantized
        else:
            printed = tuple(simulate(materials.printed_modulus, materials.printed_poisson))
            hausdorff_printed = _hausdorff(design, printed, params)
        if all(np.shape(x) == (design.mesh.n_vertices, 3) for x in printed):
            from ..fem import ElasticModel
            from ..optimize.strength import assess_strength

            model = ElasticModel(design.mesh, materials.printed_modulus, materials.printed_poisson, lame=design.lame,
                                 element=design.element)
            names = design.target_names or tuple(f"target {j}" for j in range(len(design.targets)))
            strength = assess_strength(model, printed, names, materials.label, palette, design.safety_factor)
    return _Simulations(continuous=continuous, quantized=quantized, printed=printed,
                        hausdorff_continuous=_hausdorff(design, continuous, params),
                        hausdorff_quantized=hausdorff_quantized, hausdorff_printed=hausdorff_printed,
                        strength=strength)


def fabricate(design: FabricationInput, params: FabricateParams = FabricateParams(),
              palette: Palette | None = None, ports: Mapping[int, Any] | None = None,
              shape_solver: ShapeSolver | None = None, progress: Callable[[str], None] | None = None
              ) -> FabricationResult:
    """Quantize, route channels, build and check the print surfaces, plan cuts, and simulate.

    Args:
        design: the designed object.
        params: fabrication settings.
        palette: the printer's materials (default ``config/materials.yaml``).
        ports: optional ``{chamber index: (3,) m}`` channel exit points.
        shape_solver: the deformed shapes of a modulus field (default :func:`fem_shape_solver`); used only
            when ``params.simulate`` and the design has targets.
        progress: called with the name of each step as it starts.
    """
    say = reporter(__name__, progress)
    palette = palette if palette is not None else load_palette()
    timings: dict[str, float] = {}
    kind = np.asarray(design.tet_kind, dtype=np.int64).reshape(-1)
    moduli = palette.youngs_moduli

    def step(name: str, key: str) -> None:
        say(name)
        timings[key] = time.perf_counter()

    def done(key: str) -> None:
        timings[key] = time.perf_counter() - timings[key]

    step("quantize", "quantize")
    quantization = quantize_design(palette, design.youngs_modulus, kind, design.tet_group)
    done("quantize")
    step("channels", "channels")
    channels = route_channels(design.mesh, quantization.youngs_modulus, kind, design.chamber_faces,
                              design.outer_faces, params.channel_params(), ports,
                              modulus_range=(float(moduli[0]), float(moduli[-1])))
    done("channels")
    step("print surfaces", "print_surfaces")
    parts, label, reassigned, channels, channel_volume = _print_surfaces(design, params, palette,
                                                                        quantization.material, channels)
    materials = _tet_materials(design, palette, quantization, kind, label)
    done("print_surfaces")
    step("checks", "checks")
    checks, volumes, min_wall = _check_print(design, params, palette, parts, channels, channel_volume)
    done("checks")
    step("split plan", "split")
    planes, pieces, pieces_watertight = _split_plan(design, params, palette, parts, materials.printed_modulus)
    checks["pieces_watertight"] = {"pass": pieces_watertight, "n_pieces": len(pieces)}
    done("split")
    simulations = _Simulations()
    if params.simulate and design.targets:
        step("simulate", "simulate")
        simulations = _simulate(design, params, palette, shape_solver, materials)
        values = list(simulations.hausdorff_quantized) + list(simulations.hausdorff_printed or ())
        checks["quantized_hausdorff_finite"] = {"pass": all(np.isfinite(h) for h in values),
                                                "values": list(simulations.hausdorff_quantized)}
        done("simulate")

    base_mismatch = {}
    for role_kind, index in ((0, palette.soft_index), (1, palette.rigid_index)):
        values = materials.design_modulus[kind == role_kind]
        if len(values):
            base_mismatch[palette.materials[index].name] = {
                "palette_Pa": float(moduli[index]), "design_Pa": float(np.median(values))}

    return FabricationResult(
        palette=palette, quantization=quantization, channels=channels, label=label, reassigned_tets=reassigned,
        parts=parts, planes=planes, pieces=pieces, checks=checks, volumes=volumes,
        hausdorff_continuous=simulations.hausdorff_continuous, hausdorff_quantized=simulations.hausdorff_quantized,
        simulated_continuous=simulations.continuous, simulated_quantized=simulations.quantized,
        min_wall=min_wall, base_materials=base_mismatch, timings=timings,
        hausdorff_printed=simulations.hausdorff_printed, simulated_printed=simulations.printed,
        strength=simulations.strength)
