"""The user-like corpus (tests/user_corpus.py), fast subset: every shape is read, cleaned and
accepted as a user would hand it over, and the small ones get through the target deformation
and chamber stage. The whole designs, with their Hausdorff distances, run in
benchmarks/bench_user_meshes.py (make bench)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from user_corpus import SHAPES

from pneu_ros.config import build_params, load_design_config
from pneu_ros.design.chambers import ChamberParams, build_chamber_layout, validate_inputs
from pneu_ros.design.pipeline import read_design_inputs

# The 50k-vertex surface takes a minute to contour and check: make bench has it.
# Working surfaces that keep creases of 60 degrees only lie this far (m) from these inputs, more
# than the 0.1 mm of surface.max_deviation (docs/input.md, "Working surface").
BEYOND_THE_PRINTERS_RESOLUTION = {"eared-head": 0.13e-3, "figure-in-metres": 0.11e-3, "figure-two-poses": 0.11e-3}
FAST_SHAPES = [name for name in SHAPES if name != "dense-figure"]


@pytest.mark.parametrize("name", FAST_SHAPES)
def test_every_shape_is_read_cleaned_and_accepted(name, tmp_path) -> None:
    shape = SHAPES[name]()
    rest_path, target_paths = shape.write(tmp_path)
    lines: list[str] = []
    rest, faces, targets, names = read_design_inputs(rest_path, target_paths, units=shape.units, log=lines.append)
    validate_inputs(rest, faces, targets, target_names=names)
    diagonal = float(np.linalg.norm(np.ptp(rest, axis=0)))
    assert 0.05 < diagonal < 0.2  # metres inside, whatever the file's unit
    assert all(np.max(np.linalg.norm(t - rest, axis=1)) > 1e-3 for t in targets)
    if name in ("seamed-ball", "figure"):  # duplicates, and marching cubes' collapsed triangles
        assert len(lines) == 1 and "welded" in lines[0]
    if name == "quad-bar":
        assert len(faces) == 2 * len(shape.faces)  # each quad became two triangles


# Shapes whose poses move disjoint parts: each pose needs a chamber of its own.
ONE_CHAMBER_PER_POSE = ("bar-two-bends", "starfish-two-arms")


@pytest.mark.parametrize("name", ["seamed-ball", "skinny-bar", "quad-bar", "starfish", *ONE_CHAMBER_PER_POSE])
def test_small_shapes_get_through_the_target_deformation_and_chambers(name, tmp_path) -> None:
    shape = SHAPES[name]()
    rest_path, target_paths = shape.write(tmp_path)
    rest, faces, targets, names = read_design_inputs(rest_path, target_paths, units=shape.units)
    params = build_params(ChamberParams, load_design_config().get("chambers"), "chambers")
    layout = build_chamber_layout(rest, faces, targets, params, target_names=names, quiet=True)
    assert layout.n_chambers == len(targets) if name in ONE_CHAMBER_PER_POSE else layout.n_chambers >= 1
    assert layout.min_wall_thickness >= params.wall_thickness - 1e-4


@pytest.mark.parametrize("name", FAST_SHAPES)
def test_the_working_surface_keeps_the_users_shape_within_the_printers_resolution(name, tmp_path) -> None:
    from pneu_ros.mesh.remesh import WorkingSurfaceParams, working_surface

    shape = SHAPES[name]()
    rest_path, target_paths = shape.write(tmp_path)
    rest, faces, targets, _ = read_design_inputs(rest_path, target_paths, units=shape.units)
    params = build_params(WorkingSurfaceParams, load_design_config().get("surface"), "surface")
    working = working_surface(rest, faces, targets, params)
    assert len(working.vertices) <= params.max_vertices
    if name in BEYOND_THE_PRINTERS_RESOLUTION:  # measured misses, reported on the console
        assert not working.within_tolerance and "more than surface.max_deviation" in working.summary(len(rest))
        assert params.max_deviation < working.deviation < BEYOND_THE_PRINTERS_RESOLUTION[name]
        tighter = working_surface(rest, faces, targets, dataclasses.replace(params, feature_angle_deg=30.0))
        assert tighter.within_tolerance  # what surface.feature_angle_deg=30 gives
    else:
        assert working.within_tolerance and working.deviation <= params.max_deviation
    if name in ("figure", "eared-head", "fish", "figure-in-metres"):  # slivers: remeshed at about their size
        assert working.remeshed
