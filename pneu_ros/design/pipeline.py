"""The staged ``pneu design`` pipeline: chambers → frame and design mesh → optimization.

Layout of the output directory DIR:

- ``pipeline.json``: per finished stage, the hash of its inputs and configuration, and its time;
- ``chambers/``: the chamber layout (:meth:`ChamberLayout.save`);
- ``frame/``: ``frame.obj`` and the design mesh (:meth:`DesignMesh.save`);
- the design bundle at the top level (:mod:`pneu_ros.optimize.bundle`): ``design.json``,
  ``design_mesh.vtu``, ``simulated_<target>.obj``, ``error_heatmap.png``, ...

Each stage's hash covers the input arrays, the configuration sections it reads and the hash
of the stage before it. A run finds the stages already in DIR whose hash matches and loads
them instead of recomputing (resume): changing ``optimize.alpha`` reruns only the
optimization, changing a frame parameter reruns frame and optimization.

The whole run works in a staging copy of DIR (:func:`pneu_ros.atomic.atomic_directory`): DIR is
replaced only when every stage has finished, so an error leaves DIR as it was.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_directory, recover_before_reading, write_text_atomic
from ..config import design_config
from ..errors import InputError
from ..progress import reporter

PIPELINE_JSON = "pipeline.json"
STAGES = ("chambers", "frame", "optimize")
PIPELINE_VERSION = 2


def _hash(*parts: Any) -> str:
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            digest.update(str(part.dtype).encode() + str(part.shape).encode())
            digest.update(np.ascontiguousarray(part).tobytes())
        else:
            digest.update(json.dumps(part, sort_keys=True, default=str).encode())
        digest.update(b"|")
    return digest.hexdigest()


def stage_hashes(rest_vertices: NDArray[np.float64], faces: NDArray[np.int64],
                 targets: Sequence[NDArray[np.float64]], target_names: Sequence[str],
                 config: dict[str, Any], max_volume: float | None, mode: str,
                 palette: Any = None) -> dict[str, str]:
    """The input hash of every stage (each includes the one before it)."""
    chambers = _hash("chambers", PIPELINE_VERSION, np.asarray(rest_vertices, dtype=np.float64),
                     np.asarray(faces, dtype=np.int64), *[np.asarray(t, dtype=np.float64) for t in targets],
                     list(target_names), config.get("fem", {}), config.get("surface", {}), config.get("chambers", {}))
    frame = _hash("frame", chambers, config.get("frame", {}), max_volume)
    materials = None if palette is None else [dataclasses.asdict(m) for m in palette.materials]
    optimize = _hash("optimize", frame, config.get("optimize", {}), config.get("fem", {}), mode, materials)
    return {"chambers": chambers, "frame": frame, "optimize": optimize}


def _read_record(directory: Path) -> dict[str, Any]:
    path = directory / PIPELINE_JSON
    if not path.is_file():
        return {"stages": {}}
    try:
        record = json.loads(path.read_text())
    except ValueError:
        return {"stages": {}}
    return record if isinstance(record.get("stages"), dict) else {"stages": {}}


def check_output_directory(directory: str | os.PathLike[str]) -> None:
    """Refuse an existing non-empty DIR that is not a ``pneu design`` directory (never clobber it),
    and a DIR that cannot be created."""
    from ..atomic import check_creatable

    d = Path(directory)
    check_creatable(d)
    if d.exists() and not d.is_dir():
        raise InputError(f"-o {d}: exists and is not a directory")
    if d.is_dir() and any(d.iterdir()) and not (d / PIPELINE_JSON).is_file():
        raise InputError(f"-o {d}: directory exists, is not empty and holds no {PIPELINE_JSON} "
                         f"(not a pneu design directory); choose another")


def target_names_from_paths(paths: Sequence[str | os.PathLike[str]]) -> list[str]:
    """One name per target file: its stem without a ``target_`` prefix, made unique (``_2``, ...)."""
    names: list[str] = []
    for path in paths:
        stem = Path(path).stem
        stem = stem[len("target_"):] if stem.startswith("target_") and len(stem) > 7 else stem
        name, k = stem, 2
        while name in names:
            name, k = f"{stem}_{k}", k + 1
        names.append(name)
    return names


def read_design_inputs(rest_path: str | os.PathLike[str], target_paths: Sequence[str | os.PathLike[str]],
                       units: str = "mm", log: Callable[[str], object] | None = None
                       ) -> tuple[NDArray[np.float64], NDArray[np.int64], list[NDArray[np.float64]], list[str]]:
    """Read, clean and check the rest and target surfaces of ``pneu design``.

    Seam duplicates are welded and unused vertices dropped, in the rest surface and every
    target alike (:func:`~pneu_ros.mesh.hygiene.clean_design_surfaces`); ``log`` gets one line
    saying what was done, when anything was.

    Returns ``(rest_vertices (n, 3) m, faces (f, 3) int64, targets: K arrays (n, 3) m,
    target_names: K str)``. Raises InputError naming the file when a file cannot be read,
    when a target's vertex count or faces differ from the rest surface's (targets must
    share its connectivity), or when the sizes say a file is in other units.
    """
    from ..mesh import read_surface
    from ..mesh.hygiene import check_design_scale, clean_design_surfaces
    from .chambers import validate_inputs

    if not target_paths:
        raise InputError("design: needs at least one TARGET file")
    rest_v, rest_f = read_surface(rest_path, units=units)
    targets = []
    for path in target_paths:
        v, f = read_surface(path, units=units)
        if v.shape != rest_v.shape:
            raise InputError(f"{path}: has {len(v)} vertices, but {rest_path} has {len(rest_v)}")
        if f.shape != rest_f.shape:
            raise InputError(f"{path}: has {len(f)} faces, but {rest_path} has {len(rest_f)} (targets must "
                             f"share its connectivity)")
        if (f != rest_f).any():
            first = int(np.flatnonzero((f != rest_f).any(axis=1))[0])
            raise InputError(f"{path}: face {first} is {f[first].tolist()}, in {rest_path} {rest_f[first].tolist()} "
                             f"(targets must share its connectivity)")
        targets.append(v)
    names = target_names_from_paths(target_paths)
    rest_v, rest_f, targets, cleaning = clean_design_surfaces(rest_v, rest_f, targets)
    if cleaning.changed:
        reporter(__name__, log)(cleaning.summary(f"{rest_path} and its targets" if targets else str(rest_path)))
    target_files = [str(p) for p in target_paths]
    check_design_scale(rest_v, targets, str(rest_path), target_files, units)
    # Checked here too, so that a refusal names the file rather than the target's name.
    validate_inputs(rest_v, rest_f, targets, rest_name=str(rest_path), target_names=target_files)
    return rest_v, rest_f, targets, names


# progress(stage, iteration, objective, largest Hausdorff): see run_design_pipeline.
Progress = Callable[[str, int, float, float], None]


def run_design_pipeline(rest_vertices: NDArray[np.float64], faces: NDArray[np.int64],
                        targets: Sequence[NDArray[np.float64]], target_names: Sequence[str],
                        output: str | os.PathLike[str], config: dict[str, Any], *,
                        max_volume: float | None = None, mode: str = "frame", quiet: bool = False,
                        log: Any = None, progress: Progress | None = None, palette: Any = None) -> dict[str, Any]:
    """Run (or resume) chambers → frame → optimization into ``output``; returns design.json's content.

    Args:
        rest_vertices: ``(n, 3)`` m rest surface; ``faces`` ``(f, 3)``.
        targets: K ``(n, 3)`` m target surfaces with the rest's connectivity.
        target_names: K names (file names of the simulated surfaces).
        output: the directory DIR.
        config: the design configuration (sections ``fem``, ``chambers``, ``frame``, ``optimize``).
        max_volume: TetGen volume bound for the design mesh, m^3 (None: quality only).
        mode: ``"frame"``, ``"homogeneous"`` or ``"full-space"`` (see
            :func:`pneu_ros.optimize.design_problem`).
        log: a callable taking one line of progress text, or None.
        palette: the printer's materials (:class:`pneu_ros.optimize.palette.Palette`; default
            ``config/materials.yaml``): the palette stage snaps onto it, the strength report
            takes its limits.
        progress: ``progress(stage, iteration, objective, hausdorff)``, called when each stage
            starts (iteration 0, NaN values) and after every optimizer iteration (objective Φ,
            the largest Hausdorff over the targets). If it raises (e.g. a cancel), the run
            stops, DIR is left as it was (no partial bundle) and the exception propagates.
    """
    from ..errors import ConvergenceError
    from ..mesh.remesh import working_surface
    from ..optimize import design_problem, optimize_problem, write_design_bundle
    from ..optimize.bundle import strength_limit_line
    from ..optimize.palette import load_palette
    from ..optimize.snapping import optimize_on_palette
    from ..optimize.strength import design_strength, stretch_limit
    from .chambers import ChamberLayout, build_chamber_layout, validate_inputs
    from .design_mesh import DesignMesh, build_design_mesh
    from .frame import build_frame_from_layout

    say = reporter(__name__, log)
    report = progress or (lambda stage, iteration, objective, hausdorff: None)
    nan = math.nan
    rest = np.asarray(rest_vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    targets = tuple(np.asarray(t, dtype=np.float64) for t in targets)
    names = tuple(target_names)
    # Everything that can be refused for bad input is checked before DIR is touched.
    params = design_config(config)
    fem_params, chamber_params, frame_params = params.fem, params.chambers, params.frame
    optimize_params, surface_params = params.optimize, params.surface
    palette = load_palette() if palette is None else palette
    validate_inputs(rest, faces, targets, target_names=names)
    check_output_directory(output)
    hashes = stage_hashes(rest, faces, targets, names, config, max_volume, mode, palette)
    # The stages run on the working surface (the input itself unless it is too fine or too
    # uneven); the hashes above are of the user's input.
    working = working_surface(rest, faces, targets, surface_params)
    say(working.summary(len(rest)))
    if working.remeshed:
        rest, faces, targets = working.vertices, working.faces, working.targets
        validate_inputs(rest, faces, targets, rest_name="the working surface",
                        target_names=[f"{name} (on the working surface)" for name in names])
    # A run killed between its renames left the last result in .DIR.old: back in place first, or
    # its finished stages would not be found and every stage would run again.
    recover_before_reading(output)
    previous = _read_record(Path(output))["stages"]

    def finished(stage: str, staging: Path) -> bool:
        entry = previous.get(stage, {})
        return entry.get("hash") == hashes[stage] and (staging / stage if stage != "optimize" else staging).is_dir()

    with atomic_directory(output) as staging:
        record: dict[str, Any] = {"version": PIPELINE_VERSION, "stages": {}, "working_surface": {
            "remeshed": working.remeshed, "reason": working.reason, "n_input_vertices": len(rest_vertices),
            "n_vertices": len(rest), "edge_length_m": None if not working.remeshed else working.edge_length,
            "deviation_m": working.deviation}}
        timings: dict[str, float] = {}
        report("chambers", 0, nan, nan)
        if finished("chambers", staging):
            layout = ChamberLayout.load(staging / "chambers")
            record["stages"]["chambers"] = previous["chambers"] | {"resumed": True}
            say("chambers: resumed")
        else:
            start = time.perf_counter()
            layout = build_chamber_layout(rest, faces, targets, chamber_params, target_names=names, quiet=quiet)
            stage_dir = staging / "chambers"
            _clear(stage_dir)
            stage_dir.mkdir(parents=True)
            layout.save(stage_dir)
            record["stages"]["chambers"] = {"hash": hashes["chambers"], "seconds": time.perf_counter() - start}
            say(f"chambers: {layout.n_chambers} chamber(s) in {record['stages']['chambers']['seconds']:.1f} s")
        timings["chambers"] = float(record["stages"]["chambers"]["seconds"])

        report("frame", 0, nan, nan)
        frame_fresh = not finished("frame", staging) or record["stages"]["chambers"].get("resumed") is not True
        if not frame_fresh:
            design = DesignMesh.load(staging / "frame")
            record["stages"]["frame"] = previous["frame"] | {"resumed": True}
            say("frame: resumed")
        else:
            start = time.perf_counter()
            frame = build_frame_from_layout(layout, frame_params)
            design = build_design_mesh(layout, frame, frame_params, max_volume=max_volume)
            stage_dir = staging / "frame"
            _clear(stage_dir)
            stage_dir.mkdir(parents=True)
            frame.write_obj(stage_dir / "frame.obj")
            design.save(stage_dir)
            record["stages"]["frame"] = {"hash": hashes["frame"], "seconds": time.perf_counter() - start}
            say(f"frame: {design.n_groups} groups, {design.mesh.n_tets} tets in "
                f"{record['stages']['frame']['seconds']:.1f} s")
            if design.n_groups == 0:
                say(f"frame: no frame: no chamber wall that carries one (away from the other chambers and the "
                    f"always-rigid material) holds a quad edge of frame.edge_length = "
                    f"{frame_params.edge_length * 1e3:g} mm, so the design varies the pressures only; a smaller "
                    f"frame.edge_length may fit one")
        timings["frame"] = float(record["stages"]["frame"]["seconds"])

        report("optimize", 0, nan, nan)
        optimize_fresh = frame_fresh or not finished("optimize", staging) or not (staging / "design.json").is_file()
        if not optimize_fresh:
            content = json.loads((staging / "design.json").read_text())
            record["stages"]["optimize"] = previous["optimize"] | {"resumed": True}
            say("optimize: resumed")
        else:
            # Everything made from the previous design goes: print files, V(p) curves and the
            # simulated surfaces would otherwise describe a design that no longer exists.
            _remove_design_outputs(staging)
            start = time.perf_counter()
            fixed = np.asarray(layout.fixed, dtype=bool)
            limit = stretch_limit(palette, optimize_params.safety_factor) if optimize_params.strength_limit else None
            problem = design_problem(design, optimize_params, mode, fixed=fixed, stretch_limit=limit)

            def on_iteration(entry: dict[str, Any]) -> None:
                if "iteration" in entry:  # accepted iterations only, not trial steps
                    report("optimize", int(entry["iteration"]), float(entry["objective"]),
                           float(max(entry["hausdorff"])))

            result = optimize_problem(problem, optimize_params, fem_params, quiet=quiet, callback=on_iteration)
            say(f"optimize: {result.iterations} iterations, Hausdorff "
                f"{', '.join(f'{h:.2e}' for h in result.hausdorff)} in {result.seconds:.1f} s")
            extra: dict[str, Any] = {"mode": mode, "stage_hashes": hashes}
            tet_material = None
            # A frame of no group (a chamber too small for one quad edge) has nothing to snap.
            if optimize_params.palette_aware and mode == "frame" and design.n_groups:
                report("palette", 0, nan, nan)
                try:
                    on_palette = optimize_on_palette(
                        problem, result, palette, optimize_params, fem_params, quiet=quiet, log=say,
                        callback=lambda entry: report("palette", int(entry["iteration"]), float(entry["objective"]),
                                                      float(max(entry["hausdorff"]))) if "iteration" in entry else None)
                except ConvergenceError as exc:
                    # Said, and recorded: fabrication then takes each group's nearest entry.
                    say(f"palette stage stopped ({exc}); the continuous design goes to fabrication, which takes "
                        "each group's nearest palette entry")
                    extra["palette_failed"] = str(exc)
                else:
                    result = on_palette.result
                    extra["palette"] = on_palette.to_json(palette)
                    timings["palette"] = on_palette.seconds
                    tet_material = on_palette.tet_material(problem.materials, palette)
            timings["optimize"] = result.seconds
            strength = design_strength(problem, result, palette, optimize_params.safety_factor, fem_params,
                                       tet_material)
            extra["strength"] = strength.to_json()
            content = write_design_bundle(staging, problem, result, optimize_params, fem_params.lame,
                                          tet_kind=design.tet_kind, timings=timings, extra=extra,
                                          element=fem_params.element, strength=strength)
            record["stages"]["optimize"] = {"hash": hashes["optimize"], "seconds": time.perf_counter() - start}
            say(f"design: Hausdorff {', '.join(f'{h:.2e}' for h in result.hausdorff)}"
                + (" on the palette" if "palette" in extra else " (continuous; fabrication takes the nearest palette "
                   "materials)") + f", {result.seconds:.1f} s in all")
            say(strength.headline())
            held_back = strength_limit_line(content)
            if held_back:
                say(held_back)
        write_text_atomic(staging / PIPELINE_JSON, json.dumps(record, indent=2) + "\n")
    return content


def _remove_design_outputs(bundle: Path) -> None:
    """Remove what was made from a bundle's design: ``fabrication/``, ``volume_curves.json``, the
    simulated surfaces, the bundle files themselves (written anew)."""
    from ..fabricate.bundle import FABRICATION_DIR
    from ..optimize.bundle import STRENGTH_PNG, VOLUME_CURVES_JSON

    _clear(bundle / FABRICATION_DIR)
    # What a killed `pneu fabricate` left beside it (.fabrication.old, .fabrication.atom-*) describes
    # the old design as well: the next fabricate's recovery would move it back.
    for leftover in bundle.glob(f".{FABRICATION_DIR}.*"):
        _clear(leftover)
    for path in [bundle / VOLUME_CURVES_JSON, bundle / STRENGTH_PNG, *bundle.glob("simulated_*.obj")]:
        path.unlink(missing_ok=True)


def _clear(directory: Path) -> None:
    import shutil

    if directory.exists():
        shutil.rmtree(directory)
