"""The design bundle: what ``pneu design`` leaves for fabrication, the ROS nodes and people.

Files in the bundle directory:

- ``design.json``: ``pressures`` (Pa gauge, one list per target, one value per chamber),
  ``chamber_names``, ``target_names``, ``beta`` and ``youngs_modulus`` per group (Pa),
  ``materials``, ``timings`` (s), ``table1`` (n_vert, n_tet, n_bvert, n_target, n_chamber,
  n_var_mat, n_iteration, seconds, hausdorff per target), ``optimization`` (stop reason,
  objective), ``units``;
- ``design_mesh.vtu``: the design tet mesh in mm with ``youngs_modulus`` (Pa), ``kind`` and
  ``group`` per tet;
- ``simulated_<target>.obj``: the simulated outer surface for each target, mm;
- ``error_heatmap.png``: distance of the simulated surfaces to the targets (like Fig. 5 right);
- ``optimization_log.json``: one entry per iteration (objective, Hausdorff, step, ...);
- ``simulation.npz``: everything needed to simulate the design at any pressure, SI units
  (vertices m, tets, E per tet Pa, ν, Lamé option, chamber faces, outer faces, anchors), and
  the target surfaces ``targets_{j}`` (``(n_outer, 3)`` m, one per target) and the optimized
  equilibria ``equilibrium_{j}`` (``(n, 3)`` m), from which re-simulations warm-start;
- ``volume_curves.json`` (written later, by the first V(p) sweep that asks for it, see
  :mod:`pneu_ros.optimize.predict`): each chamber's V(p), in the valve driver's
  ``volume_curves`` format, with the sweep's settings and the checksum of the two files above.

:func:`load_design_bundle` reads it back as a frozen :class:`DesignBundle`;
:func:`solve_bundle_shapes` and :func:`volume_pressure_curve` run the FEM on it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..atomic import atomic_path, recover_before_reading, write_text_atomic
from ..errors import InputError
from ..mesh.tetmesh import TetMesh
from .optimizer import DesignResult
from .params import OptimizeParams
from .problem import DesignProblem

if TYPE_CHECKING:
    from ..fem.equilibrium import EquilibriumSolver

DESIGN_JSON = "design.json"
SIMULATION_NPZ = "simulation.npz"
LOG_JSON = "optimization_log.json"
HEATMAP_PNG = "error_heatmap.png"
STRENGTH_PNG = "strength.png"
MESH_VTU = "design_mesh.vtu"
VOLUME_CURVES_JSON = "volume_curves.json"


def safe_name(name: str) -> str:
    """A file-name-safe version of a target or chamber name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "unnamed"


def simulated_surface_name(target_name: str) -> str:
    return f"simulated_{safe_name(target_name)}.obj"


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def table1_row(problem: DesignProblem, result: DesignResult) -> dict[str, Any]:
    """Table 1's columns for one optimized design."""
    return {
        "n_vert": problem.mesh.n_vertices, "n_tet": problem.mesh.n_tets, "n_bvert": problem.n_outer,
        "n_target": len(problem.targets), "n_chamber": len(problem.chamber_faces),
        "n_var_mat": problem.materials.n_groups, "n_iteration": result.iterations,
        "seconds": result.seconds, "hausdorff": list(result.hausdorff),
    }


def write_design_bundle(directory: str | os.PathLike[str], problem: DesignProblem, result: DesignResult,
                        params: OptimizeParams, lame: str = "paper", tet_kind: ArrayLike | None = None,
                        timings: dict[str, float] | None = None, extra: dict[str, Any] | None = None,
                        picture: bool = True, element: str = "nodal_pressure", strength: Any = None) -> dict[str, Any]:
    """Write the bundle files into ``directory`` (each file atomically); returns design.json's content.

    ``directory`` is normally the staging directory of :func:`pneu_ros.atomic.atomic_directory`,
    so that the bundle as a whole appears at once.
    """
    from ..mesh import write_surface, write_tet_mesh

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    mesh = problem.mesh
    kind = np.zeros(mesh.n_tets, dtype=np.int64) if tet_kind is None else np.asarray(tet_kind, dtype=np.int64)
    fixed = np.zeros(mesh.n_vertices, dtype=bool) if problem.fixed is None else np.asarray(problem.fixed, dtype=bool)
    arrays: dict[str, NDArray[Any]] = {
        "vertices": mesh.vertices, "tets": mesh.tets, "region": mesh.region,
        "youngs_modulus": result.tet_modulus,
        "poisson_ratio": (problem.materials.poisson_of(result.tet_modulus) if result.tet_poisson is None
                          else result.tet_poisson),
        "lame": np.array(lame), "element": np.array(element), "outer_faces": problem.outer_faces,
        "n_outer": np.array(problem.n_outer),
        "fixed": fixed, "tet_kind": kind, "tet_group": problem.materials.group,
        "n_chambers": np.array(len(problem.chamber_faces)), "pressures": result.pressures,
    }
    for i, faces in enumerate(problem.chamber_faces):
        arrays[f"chamber_faces_{i}"] = faces
    for j, motion in enumerate(result.rigid_motions):
        arrays[f"rigid_motion_{j}"] = motion
    for j, target in enumerate(problem.targets):
        arrays[f"targets_{j}"] = np.asarray(target, dtype=np.float64)
    for j, x in enumerate(result.equilibrium_positions):
        arrays[f"equilibrium_{j}"] = np.asarray(x, dtype=np.float64)
    with atomic_path(d / SIMULATION_NPZ) as tmp:
        with open(tmp, "wb") as handle:
            # mypy checks the ** values against allow_pickle: bool too (no key here is allow_pickle).
            np.savez_compressed(handle, **arrays)  # type: ignore[arg-type]
    write_tet_mesh(d / MESH_VTU, mesh, cell_data={"youngs_modulus": result.tet_modulus, "kind": kind,
                                                  "group": problem.materials.group})
    names = list(problem.target_names) or [f"target_{j}" for j in range(len(problem.targets))]
    chamber_names = list(problem.chamber_names) or [f"chamber_{i}" for i in range(len(problem.chamber_faces))]
    for name, outer in zip(names, result.outer_positions, strict=True):
        write_surface(d / simulated_surface_name(name), outer, problem.outer_faces, units="mm")
    write_text_atomic(d / LOG_JSON, json.dumps(_jsonable(list(result.log)), indent=1) + "\n")
    if picture:
        from .heatmap import write_error_heatmap

        write_error_heatmap(d / HEATMAP_PNG, result.outer_positions, problem.targets, problem.outer_faces, names)
        if strength is not None:
            from .strength import draw_strength

            draw_strength(d / STRENGTH_PNG, strength)
    content = {
        "format": "pneu_ros design bundle 1",
        "units": {"pressures": "Pa (gauge)", "youngs_modulus": "Pa", "lengths": "m (files: mm)", "time": "s"},
        "chamber_names": chamber_names,
        "target_names": names,
        "pressures": result.pressures.tolist(),
        "beta": result.beta.tolist(),
        "youngs_modulus": result.group_modulus.tolist(),
        "materials": {"youngs_modulus_soft": params.youngs_modulus_soft,
                      "youngs_modulus_stiff": params.youngs_modulus_stiff,
                      "poisson_ratio_soft": params.poisson_ratio_soft,
                      "poisson_ratio_stiff": params.poisson_ratio_stiff,
                      "interpolation": params.interpolation, "lame": lame, "element": element},
        "optimization": {"stop_reason": result.stop_reason, "objective": result.objective,
                         "match_term": result.match_term, "energy_term": result.energy_term,
                         "strength_term": result.strength_term,
                         "strength_limit": params.strength_limit, "strength_weight": params.strength_weight,
                         "alpha": params.alpha, "n_unknowns": result.n_unknowns,
                         "max_pressure": params.max_pressure or None,
                         "indefinite_factorizations": result.indefinite_factorizations},
        "timings": dict(timings or {}, optimization=result.seconds, optimization_cpu=result.cpu_seconds),
        "table1": table1_row(problem, result),
        "files": {"mesh": MESH_VTU, "simulation": SIMULATION_NPZ, "log": LOG_JSON,
                  "heatmap": HEATMAP_PNG if picture else None,
                  "strength": STRENGTH_PNG if picture and strength is not None else None,
                  "simulated": [simulated_surface_name(n) for n in names]},
    }
    if extra:
        content.update(extra)
    content = _jsonable(content)
    write_text_atomic(d / DESIGN_JSON, json.dumps(content, indent=2) + "\n")
    return content


def strength_share(content: dict[str, Any]) -> float:
    """The strength penalty's share of the final objective (from design.json's content); 0 without one."""
    optimization = content.get("optimization", {})
    penalty, objective = optimization.get("strength_term") or 0.0, optimization.get("objective") or 0.0
    return penalty / objective if objective > 0 else 0.0


def strength_limit_line(content: dict[str, Any]) -> str | None:
    """The line saying that the strength limit held the design back (from design.json's content),
    or None when it did not (or was off)."""
    share = strength_share(content)
    if not (content.get("optimization", {}).get("strength_limit") and share >= STRENGTH_HOLDS_BACK):
        return None
    return (f"strength: the limit holds the design back ({100 * share:.0f} % of the objective is "
            "stretch beyond the allowed): its shape is the closest the optimizer found within the limits; "
            "optimize.strength_limit=false designs without them")


# The strength penalty's share of the final objective from which the summary says the limit
# held the design back (below it a few tets graze their limit and the shape is the unlimited one).
STRENGTH_HOLDS_BACK = 0.01


def design_headlines(content: dict[str, Any]) -> list[str]:
    """The lines a design's summary starts with (from design.json's content): whether it fits
    the supply and the strength limits, and what the palette stage cost in shape."""
    pressures = np.asarray(content.get("pressures", []), dtype=np.float64)
    rows = np.atleast_2d(pressures) if pressures.size else np.zeros((0, 0))  # (targets, chambers) Pa
    names = list(content.get("target_names") or [f"target {j}" for j in range(len(rows))])
    highest = float(pressures.max(initial=0.0))
    bound = content.get("optimization", {}).get("max_pressure")
    lines = [f"supply: highest pressure {highest / 1e3:.1f} kPa gauge, "
             + (f"within the supply {bound / 1e3:.1f} kPa" if bound and highest <= bound * (1 + 1e-9) else
                f"ABOVE the supply {bound / 1e3:.1f} kPa" if bound else "no supply bound (optimize.max_pressure 0)")]
    if bound:
        # A pressure on the bound is the supply holding the design back: say which targets.
        limited = [names[j] for j, row in enumerate(rows) if row.max() >= bound * (1 - 1e-3)]
        if limited:
            lines.append(f"supply: {', '.join(limited)} ask(s) for the whole supply; with more pressure the shape "
                         "could come closer (a higher calibration supply_pressure, or optimize.max_pressure)")
    idle = [names[j] for j, row in enumerate(rows) if row.max() <= 0]
    if idle:
        lines.append(f"pressure: {', '.join(idle)} kept every chamber at 0 Pa gauge, so it stays at the rest "
                     "shape: from the start no chamber's inflation brought it closer (the start's frame decides "
                     "which chambers help; optimize.initial_beta sets it, docs/optimize.md)")
    strength = content.get("strength")
    if strength:
        factor = strength.get("smallest_factor")
        text = "∞" if factor is None else f"{factor:.2f}"
        lines.append(f"strength: smallest safety factor {text}, " + (
            f"keeps the required {strength['safety_factor']:g}" if strength.get("ok") else
            f"BELOW the required {strength['safety_factor']:g} (see strength.png and design.json 'strength')"))
    held_back = strength_limit_line(content)
    if held_back:
        lines.append(held_back)
    palette = content.get("palette")
    if palette:
        lines.append("palette: continuous optimum " + ", ".join(f"{h:.2e}" for h in palette["continuous_hausdorff"])
                     + " -> on the palette " + ", ".join(f"{h:.2e}" for h in palette["hausdorff"]))
    return lines


@dataclasses.dataclass(frozen=True, eq=False)
class DesignBundle:
    """A design bundle read back for simulation (SI units).

    Attributes:
        path: the bundle directory.
        mesh: the design tet mesh, m.
        youngs_modulus: ``(m,)`` Pa per tet.
        poisson_ratio: ``(m,)`` ν per tet (a bundle from before per-tet ν holds one value).
        lame: Lamé option of the energy (``"paper"`` or ``"standard"``).
        element: the tet element it was designed with (bundles without one: ``"linear"``).
        chamber_faces: per chamber ``(f, 3) int64`` wall triangles.
        outer_faces: ``(f, 3) int64`` outer surface triangles (ids < n_outer).
        n_outer: number of outer surface vertices (the first ones of ``mesh``).
        fixed: ``(n,) bool`` anchored vertices (all False: the body floats).
        chamber_names, target_names: names.
        pressures: ``(K, C)`` Pa, the optimized pressure per target and chamber.
        design: the parsed design.json.
        targets: K arrays ``(n_outer, 3)`` m, the target positions of the outer vertices
            (``targets_{j}`` in simulation.npz).
    """

    path: Path
    mesh: TetMesh
    youngs_modulus: NDArray[np.float64]
    poisson_ratio: NDArray[np.float64]
    lame: str
    chamber_faces: tuple[NDArray[np.int64], ...]
    outer_faces: NDArray[np.int64]
    n_outer: int
    fixed: NDArray[np.bool_]
    chamber_names: tuple[str, ...]
    target_names: tuple[str, ...]
    pressures: NDArray[np.float64]
    design: dict[str, Any]
    targets: tuple[NDArray[np.float64], ...] = ()
    element: str = "linear"
    equilibria: tuple[NDArray[np.float64], ...] = ()


def load_design_bundle(directory: str | os.PathLike[str]) -> DesignBundle:
    """Read a bundle written by :func:`write_design_bundle`; a bad bundle is an InputError. A
    bundle whose writer was killed between its two renames is recovered first
    (:func:`pneu_ros.atomic.recover_directory`)."""
    d = Path(directory)
    recover_before_reading(d)
    json_path, npz_path = d / DESIGN_JSON, d / SIMULATION_NPZ
    for p in (json_path, npz_path):
        if not p.is_file():
            raise InputError(f"{p}: no such file (not a design bundle?)")
    try:
        design = json.loads(json_path.read_text())
        data = np.load(npz_path)
        mesh = TetMesh(data["vertices"], data["tets"], data["region"])
        n_chambers = int(data["n_chambers"])
        bundle = DesignBundle(
            path=d, mesh=mesh, youngs_modulus=np.asarray(data["youngs_modulus"], dtype=np.float64),
            poisson_ratio=np.broadcast_to(np.asarray(data["poisson_ratio"], dtype=np.float64), (mesh.n_tets,)).copy(),
            lame=str(data["lame"]), element=str(data["element"]) if "element" in data else "linear",
            chamber_faces=tuple(np.asarray(data[f"chamber_faces_{i}"], dtype=np.int64) for i in range(n_chambers)),
            outer_faces=np.asarray(data["outer_faces"], dtype=np.int64), n_outer=int(data["n_outer"]),
            fixed=np.asarray(data["fixed"], dtype=bool), chamber_names=tuple(design["chamber_names"]),
            target_names=tuple(design["target_names"]),
            pressures=np.asarray(design["pressures"], dtype=np.float64).reshape(-1, n_chambers),
            design=design,
            targets=tuple(np.asarray(data[f"targets_{j}"], dtype=np.float64)
                          for j in range(len(design["target_names"]))),
            equilibria=tuple(np.asarray(data[f"equilibrium_{j}"], dtype=np.float64)
                             for j in range(len(design["target_names"])) if f"equilibrium_{j}" in data))
    except (KeyError, ValueError, OSError, TypeError) as exc:  # TypeError: design.json is not a mapping
        raise InputError(f"{d}: unreadable design bundle ({type(exc).__name__}: {exc})") from None
    for j, target in enumerate(bundle.targets):
        if target.shape != (bundle.n_outer, 3):
            raise InputError(f"{npz_path}: targets_{j} has shape {target.shape}, expected ({bundle.n_outer}, 3)")
    if len(bundle.youngs_modulus) != mesh.n_tets:
        raise InputError(f"{npz_path}: {len(bundle.youngs_modulus)} moduli for {mesh.n_tets} tets")
    return bundle


def bundle_checksum(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a bundle's ``design.json`` and ``simulation.npz``: what every simulation
    of the design depends on, so a result saved beside them is valid while it matches."""
    digest = hashlib.sha256()
    for name in (DESIGN_JSON, SIMULATION_NPZ):
        digest.update((Path(path) / name).read_bytes())
    return digest.hexdigest()


def _bundle_solver(bundle: DesignBundle, element: str | None = None) -> EquilibriumSolver:
    from ..fem.equilibrium import EquilibriumSolver
    from ..fem.quadratic import elastic_model

    model = elastic_model(bundle.mesh, bundle.youngs_modulus, bundle.poisson_ratio, bundle.lame,
                          element or bundle.element)
    return EquilibriumSolver(model, bundle.chamber_faces, bundle.fixed if bundle.fixed.any() else None)


def solve_bundle_shapes(bundle: DesignBundle, pressures: ArrayLike, fem_params: Any = None,
                    x0: NDArray[np.float64] | None = None, whole_mesh: bool = False
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """Simulate the design at gauge ``pressures (C,)`` Pa with the bundle's tet element.

    Returns ``(outer surface vertices (n_outer, 3) m, chamber volumes (C,) m^3, converged)``;
    with ``whole_mesh`` every tet-mesh vertex ``(n, 3)`` instead of the outer surface's.
    A floating body is rigidly aligned to its rest shape.
    """
    from ..fem.params import FemParams

    p = np.asarray(pressures, dtype=np.float64).reshape(-1)
    if len(p) != len(bundle.chamber_faces):
        raise InputError(f"pressures: got {len(p)} values for {len(bundle.chamber_faces)} chambers")
    solver = _bundle_solver(bundle)
    if not np.any(p):
        rest = bundle.mesh.vertices
        rest_volumes = solver.chamber_volumes(solver.model.rest_vertices)
        return (rest if whole_mesh else rest[: bundle.n_outer]).copy(), rest_volumes, True
    params = fem_params or FemParams()
    if x0 is not None:
        result = solver.solve(p, x0, params)
    else:
        # Large designed pressures are reached by the optimizer through warm starts, and from
        # rest Newton may not get there (the demo's 724 kPa: 50 failing steps, 25 s; from the
        # stored equilibrium: none). Start from the known state nearest in pressure, the rest
        # shape or a target's optimized equilibrium, then try the others.
        known = [(float(np.linalg.norm(p)), None)] + [
            (float(np.linalg.norm(bundle.pressures[j] - p)), x) for j, x in enumerate(bundle.equilibria)]
        for _, start in sorted(known, key=lambda item: item[0]):
            result = solver.solve(p, start, params)
            if result.converged:
                break
    x = result.x if whole_mesh else result.x[: bundle.n_outer]
    return x.copy(), np.asarray(result.chamber_volumes), bool(result.converged)


def volume_pressure_curve(bundle: DesignBundle, chamber: int | str, pressures: Sequence[float],
                          fem_params: Any = None, substeps: Sequence[int] = (3,)) -> NDArray[np.float64]:
    """Volume ``(k,)`` m^3 of one chamber (index or name) at each gauge pressure (Pa), others at 0.

    Pressures are swept in the given order as a continuation: each solve starts from the last
    solved state moved along its tangent ``dx/dp`` (one factorization, against the tens of Newton
    steps a plain warm start takes on a long pressure step). A pressure whose solve does not
    converge is approached again from the last solved one in each of ``substeps`` equal steps in
    turn; if none gets there it is NaN, and so is every later pressure without a solve (each
    would start farther from a solved state, and a failing solve runs the whole Newton budget).
    """
    from ..fem.equilibrium import uninverted_prediction
    from ..fem.linear_solvers import NotPositiveDefiniteError
    from ..fem.params import FemParams

    if isinstance(chamber, str):
        if chamber not in bundle.chamber_names:
            raise InputError(f"chamber: {chamber!r} is not one of {', '.join(bundle.chamber_names)}")
        index = bundle.chamber_names.index(chamber)
    else:
        index = int(chamber)
        if not 0 <= index < len(bundle.chamber_faces):
            raise InputError(f"chamber: index {index} out of range [0, {len(bundle.chamber_faces)})")
    solver = _bundle_solver(bundle)
    params = fem_params or FemParams()
    unit = np.zeros(len(bundle.chamber_faces))
    unit[index] = 1.0

    def tangent_at(x: NDArray[np.float64], value: float) -> NDArray[np.float64] | None:
        try:
            return solver.pressure_tangent(x, value * unit, unit)
        except NotPositiveDefiniteError:  # past a limit point the tangent predicts nothing
            return None

    def solve(value: float, x: NDArray[np.float64], at: float, tangent: NDArray[np.float64] | None) -> Any:
        start = x if tangent is None else uninverted_prediction(solver.model, x, (value - at) * tangent)
        return solver.solve(value * unit, start, params)

    rest = bundle.mesh.vertices
    volumes = []
    x, solved_at, tangent = rest, 0.0, tangent_at(rest, 0.0)
    for value in map(float, pressures):
        if value == 0.0:
            x, solved_at, tangent = rest, 0.0, tangent_at(rest, 0.0)
            volumes.append(solver.chamber_volumes(rest)[index])
            continue
        result = solve(value, x, solved_at, tangent)
        for n in substeps:
            if result.converged:
                break
            path_x, path_at, path_tangent = x, solved_at, tangent
            for step in np.linspace(solved_at, value, n + 1)[1:]:
                result = solve(float(step), path_x, path_at, path_tangent)
                if not result.converged:
                    break
                path_x, path_at, path_tangent = result.x, float(step), tangent_at(result.x, float(step))
        if not result.converged:
            volumes += [float("nan")] * (len(pressures) - len(volumes))
            break
        x, solved_at = result.x, value
        tangent = tangent_at(x, value)
        volumes.append(float(result.chamber_volumes[index]))
    return np.asarray(volumes)
