"""Shape prediction for a finished design: what simulation_node serves, with no ROS in it.

:class:`ShapePredictor` wraps a :class:`~pneu_ros.optimize.bundle.DesignBundle`: it simulates
the design at commanded gauge pressures (started from the known state nearest in pressure, the
rest shape or a target's optimized equilibrium, see
:func:`~pneu_ros.optimize.bundle.solve_bundle_shapes`; and cached, since a pose sequence repeats
the same few pressure vectors), finds the
nearest target and its Hausdorff mismatch, and samples each chamber's V(p) curve for the
valve driver's inflation-time model. The curves take tens of seconds to sweep, so they are
saved in the bundle (``volume_curves.json``) and read back while the bundle and the sweep's
settings are unchanged.
"""

from __future__ import annotations

import dataclasses
import json
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..atomic import write_text_atomic
from ..errors import InputError
from ..fem.equilibrium import rigid_align
from .bundle import VOLUME_CURVES_JSON, DesignBundle, bundle_checksum, solve_bundle_shapes, volume_pressure_curve
from .metrics import bbox_diagonal, hausdorff_distance


#: The V(p) curves reach this multiple of the highest designed pressure: a pulse never aims
#: above a target, so this is the margin. The simulated rig's tank (``pneu graph --sim``, the
#: demo) is regulated at the same multiple, so its curves cover every pressure it can reach.
DESIGN_PRESSURE_MARGIN = 1.25


@dataclasses.dataclass(frozen=True)
class Prediction:
    """The simulated outer surface at ``pressures (C,)`` Pa: ``vertices (n_outer, 3)`` m (a
    floating body placed by the rigid motion that best fits the nearest target),
    ``chamber_volumes (C,)`` m^3, nearest target index (-1 when the bundle has no targets)
    and its Hausdorff distance relative to the bounding-box diagonal."""

    pressures: NDArray[np.float64]
    vertices: NDArray[np.float64]
    chamber_volumes: NDArray[np.float64]
    converged: bool
    nearest_target: int
    mismatch: float


class ShapePredictor:
    """Thread-safe: one solve at a time."""

    def __init__(self, bundle: DesignBundle, cache_size: int = 64, hausdorff_samples: int = 4000) -> None:
        self.bundle = bundle
        self.cache_size = cache_size
        self.hausdorff_samples = hausdorff_samples
        self._cache: dict[tuple[float, ...], Prediction] = {}
        self._lock = threading.Lock()
        self._diagonal = bbox_diagonal(bundle.mesh.vertices[: bundle.n_outer])
        self.curves_note = ""

    @property
    def n_chambers(self) -> int:
        return len(self.bundle.chamber_faces)

    def predict(self, pressures: ArrayLike) -> Prediction:
        p = np.asarray(pressures, dtype=np.float64).reshape(-1)
        if p.shape != (self.n_chambers,):
            raise InputError(f"pressures: {p.size} value(s) for {self.n_chambers} chamber(s)")
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            raise InputError(f"pressures: {p.tolist()} must be finite gauge pressures >= 0 Pa")
        key = tuple(np.round(p, 3))
        with self._lock:
            if key in self._cache:
                return self._cache[key]
            vertices, volumes, converged = solve_bundle_shapes(self.bundle, p)
            nearest, mismatch, vertices = self._nearest_target(vertices, at_rest=not np.any(p))
            prediction = Prediction(p, vertices, volumes, converged, nearest, mismatch)
            if len(self._cache) >= self.cache_size:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = prediction
            return prediction

    def _nearest_target(self, vertices: NDArray[np.float64], at_rest: bool
                        ) -> tuple[int, float, NDArray[np.float64]]:
        """``(nearest target, its Hausdorff, vertices)``. A floating body (no anchored vertex) has no
        preferred placement, so, as in the optimization, it is compared with each target after the
        rigid motion that fits it best, and returned in that placement (the rest pose stays put)."""
        targets = self.bundle.targets
        if not targets:
            return -1, float("nan"), vertices
        floating = not self.bundle.fixed.any() and not at_rest
        placed = [rigid_align(vertices, t) if floating else vertices for t in targets]
        # Vertex correspondence makes the mean vertex distance a cheap ranking; Hausdorff only for the winner.
        ranking = [float(np.linalg.norm(x - t, axis=1).mean()) for x, t in zip(placed, targets, strict=True)]
        nearest = int(np.argmin(ranking))
        faces = self.bundle.outer_faces
        mismatch = hausdorff_distance(placed[nearest], faces, targets[nearest], faces,
                                      n_samples=self.hausdorff_samples, relative_to=self._diagonal)
        return nearest, mismatch, placed[nearest]

    def volume_curves(self, samples: int = 9, max_pressure_factor: float = DESIGN_PRESSURE_MARGIN,
                      min_max_pressure: float = 10e3, cache: bool = True, processes: int | None = None
                      ) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Per chamber ``(pressures (k,) Pa from 0, volumes (k,) m^3)``.

        Each chamber is swept from 0 to ``max_pressure_factor`` times the highest pressure the
        design asks of it (at least ``min_max_pressure``); points whose equilibrium did not
        converge are dropped, so the curve only holds solved states. With ``cache`` the curves
        are read from the bundle's ``volume_curves.json`` when it holds this sweep of these
        bundle files, and otherwise saved there; a bundle directory that cannot be written only
        goes uncached. :attr:`curves_note` then says which happened.

        The chambers' sweeps are independent: with two or more chambers they run in up to
        ``processes`` worker processes (default: one per core, at most one per chamber; 1: here),
        each reading the bundle from its directory. The curves are the same either way.
        """
        if samples < 2:
            raise InputError(f"samples: need at least 2, got {samples}")
        path = self.bundle.path / VOLUME_CURVES_JSON
        with self._lock:
            sweep: dict[str, Any] = {"samples": int(samples), "max_pressure_factor": float(max_pressure_factor),
                                     "min_max_pressure": float(min_max_pressure)}
            note = ""
            if cache:
                try:
                    sweep["bundle_sha256"] = bundle_checksum(self.bundle.path)
                except OSError as exc:
                    cache, note = False, f", not saved ({exc.filename}: {exc.strerror})"
            if cache:
                saved = self._saved_curves(path, sweep)
                if saved is not None:
                    self.curves_note = f"read from {path}"
                    return saved
            start = time.perf_counter()
            curves = []
            sweeps = []
            for chamber in range(self.n_chambers):
                design_top = float(self.bundle.pressures[:, chamber].max(initial=0.0))
                top = max(min_max_pressure, max_pressure_factor * design_top)
                sweeps.append(np.linspace(0.0, top, samples))
            workers = min(self.n_chambers, os.cpu_count() or 1) if processes is None else processes
            all_volumes = self._sweep(sweeps, workers)
            for chamber, (pressures, volumes) in enumerate(zip(sweeps, all_volumes, strict=True)):
                ok = np.isfinite(volumes)
                if ok.sum() < 2:
                    raise InputError(f"chamber {self.bundle.chamber_names[chamber]}: V(p) did not converge")
                # A non-monotone sample is a solver artefact; keep the curve physical.
                curves.append((pressures[ok], np.maximum.accumulate(volumes[ok])))
            self.curves_note = f"swept in {time.perf_counter() - start:.1f} s{note}"
            if cache:
                document = {"curves": [{"chamber": name, "pressures": p.tolist(), "volumes": v.tolist()}
                                       for name, (p, v) in zip(self.bundle.chamber_names, curves, strict=True)],
                            "sweep": sweep}
                try:
                    write_text_atomic(path, json.dumps(document, indent=1) + "\n")
                    self.curves_note += f", saved to {path}"
                except OSError as exc:
                    self.curves_note += f", not saved ({path}: {exc.strerror})"
        return curves

    def _sweep(self, sweeps: list[NDArray[np.float64]], workers: int) -> list[NDArray[np.float64]]:
        """Each chamber's volumes ``(k,)`` m^3 at its pressures, in ``workers`` processes."""
        if workers < 2 or len(sweeps) < 2:
            return [np.asarray(volume_pressure_curve(self.bundle, c, p.tolist())) for c, p in enumerate(sweeps)]
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # Spawned, not forked: the caller may be a ROS node with threads (and BLAS's).
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            jobs = [pool.submit(_sweep_chamber, str(self.bundle.path), c, p.tolist()) for c, p in enumerate(sweeps)]
            return [job.result() for job in jobs]

    def _saved_curves(self, path: Path, sweep: dict[str, Any]
                      ) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]] | None:
        """The curves in ``path`` if it holds exactly this sweep of these bundle files, else None."""
        try:
            document = json.loads(path.read_text())
            if document.get("sweep") != sweep:
                return None
            entries = document["curves"]
            if [str(c["chamber"]) for c in entries] != list(self.bundle.chamber_names):
                return None
            return [(np.asarray(c["pressures"], dtype=np.float64), np.asarray(c["volumes"], dtype=np.float64))
                    for c in entries]
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None  # absent, unreadable or another sweep's: sweep again and replace it


def _sweep_chamber(bundle_path: str, chamber: int, pressures: list[float]) -> NDArray[np.float64]:
    """One chamber's V(p) sweep in a worker process (see :meth:`ShapePredictor.volume_curves`)."""
    from .bundle import load_design_bundle

    return np.asarray(volume_pressure_curve(load_design_bundle(bundle_path), chamber, pressures))
