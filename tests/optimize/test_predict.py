"""Shape prediction for a finished bundle (what simulation_node serves) and the pose pictures."""

import dataclasses

import numpy as np
import pytest

from pneu_ros.errors import InputError
from pneu_ros.fem.pneumatic import chamber_volume
from pneu_ros.optimize import load_design_bundle
from pneu_ros.optimize.pictures import PosePicture, draw_poses
from pneu_ros.optimize.predict import ShapePredictor


@pytest.fixture(scope="module")
def bundle(known_design_bundle):
    return load_design_bundle(known_design_bundle[0])

def test_bundle_keeps_its_targets_and_equilibria(bundle) -> None:
    assert len(bundle.targets) == 1 and bundle.targets[0].shape == (bundle.n_outer, 3)
    # The optimized equilibrium, from which re-simulations of large pressures warm-start.
    (x,) = bundle.equilibria
    assert x.shape == bundle.mesh.vertices.shape
    from pneu_ros.optimize.bundle import solve_bundle_shapes

    outer, _, converged = solve_bundle_shapes(bundle, bundle.pressures[0])
    assert converged and np.abs(outer - x[: bundle.n_outer]).max() < 1e-6 + 1e-3 * np.ptp(x)


def test_prediction_at_the_design_pressures_matches_the_target(bundle) -> None:
    predictor = ShapePredictor(bundle, hausdorff_samples=3000)
    designed = predictor.predict(bundle.pressures[0])
    at_rest = predictor.predict(np.zeros(predictor.n_chambers))
    assert designed.converged and designed.nearest_target == 0
    assert designed.mismatch < 0.5 * at_rest.mismatch
    assert designed.vertices.shape == (bundle.n_outer, 3)
    rest_volume = chamber_volume(bundle.mesh.vertices, bundle.chamber_faces[0])
    assert at_rest.chamber_volumes[0] == pytest.approx(rest_volume, rel=1e-9)
    assert designed.chamber_volumes[0] > rest_volume
    assert predictor.predict(bundle.pressures[0]) is designed  # a repeated pose is not solved again


@pytest.mark.parametrize("pressures, message", [([1.0, 2.0], "chamber"), ([-5.0], "gauge"), ([np.nan], "finite")])
def test_bad_pressures_are_refused_by_name(bundle, pressures, message) -> None:
    with pytest.raises(InputError, match=message):
        ShapePredictor(bundle).predict(pressures)


def test_volume_curves_start_at_rest_and_grow(bundle) -> None:
    (pressures, volumes), = ShapePredictor(bundle).volume_curves(samples=4, cache=False)
    assert pressures[0] == 0.0 and np.all(np.diff(pressures) > 0)
    assert pressures[-1] >= 1.25 * bundle.pressures[0, 0] - 1e-9  # to the simulated tank's pressure
    assert volumes[0] == pytest.approx(chamber_volume(bundle.mesh.vertices, bundle.chamber_faces[0]), rel=1e-9)
    assert np.all(np.diff(volumes) > 0)


def test_volume_curves_are_saved_in_the_bundle_and_read_back_while_it_is_unchanged(
        known_design_bundle, tmp_path, monkeypatch) -> None:
    import json
    import shutil

    from pneu_ros.optimize import predict

    directory = tmp_path / "bundle"
    shutil.copytree(known_design_bundle[0], directory)
    (directory / "volume_curves.json").unlink(missing_ok=True)
    first = ShapePredictor(load_design_bundle(directory))
    swept = first.volume_curves(samples=3)
    assert first.curves_note.startswith("swept in") and "saved to" in first.curves_note
    saved = json.loads((directory / "volume_curves.json").read_text())
    assert saved["sweep"]["samples"] == 3 and len(saved["sweep"]["bundle_sha256"]) == 64
    # The valve driver's volume_curves parameter reads the same file.
    from pneu_ros.actuate.driver import load_volume_curves

    (curve,), names = load_volume_curves(directory / "volume_curves.json", with_names=True)
    assert names == list(first.bundle.chamber_names)
    np.testing.assert_array_equal(curve.pressures, swept[0][0])

    def no_sweep(*args, **kwargs):
        raise AssertionError("swept again although the saved curves match")

    monkeypatch.setattr(predict, "volume_pressure_curve", no_sweep)
    second = ShapePredictor(load_design_bundle(directory))
    again = second.volume_curves(samples=3)
    assert second.curves_note.startswith("read from")
    np.testing.assert_array_equal(again[0][1], swept[0][1])
    monkeypatch.undo()

    # Another sweep setting, or a changed design, sweeps again.
    other = ShapePredictor(load_design_bundle(directory))
    assert len(other.volume_curves(samples=2)[0][0]) == 2 and other.curves_note.startswith("swept in")
    design = json.loads((directory / "design.json").read_text())
    design["pressures"] = [[0.9 * p for p in row] for row in design["pressures"]]
    (directory / "design.json").write_text(json.dumps(design))
    changed = ShapePredictor(load_design_bundle(directory))
    changed.volume_curves(samples=2)
    assert changed.curves_note.startswith("swept in")


def test_volume_curves_that_cannot_be_saved_are_still_served(known_design_bundle, tmp_path) -> None:
    import shutil

    directory = tmp_path / "bundle"
    shutil.copytree(known_design_bundle[0], directory)
    (directory / "volume_curves.json").unlink(missing_ok=True)
    (directory / "volume_curves.json").mkdir()  # unwritable as a file, even for root
    predictor = ShapePredictor(load_design_bundle(directory))
    (pressures, volumes), = predictor.volume_curves(samples=2)
    assert len(pressures) == 2 and volumes[1] > volumes[0]
    assert "not saved" in predictor.curves_note and "volume_curves.json" in predictor.curves_note
    assert (directory / "volume_curves.json").is_dir() and sorted(p.name for p in directory.glob(".volume*")) == []


def test_pose_pictures_are_written_as_png(bundle, tmp_path) -> None:
    import matplotlib.image

    prediction = ShapePredictor(bundle).predict(bundle.pressures[0])
    rest = bundle.mesh.vertices[: bundle.n_outer]
    paths = draw_poses([PosePicture("inflated", prediction.vertices, bundle.outer_faces, bundle.targets[0]),
                        PosePicture("rest", rest, bundle.outer_faces, None)], tmp_path / "poses", rest_vertices=rest)
    assert [p.name for p in paths] == ["pose_00.png", "pose_01.png"]
    image = matplotlib.image.imread(paths[0])
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 400
    assert image[..., :3].std() > 0.05  # something was drawn
    assert not list((tmp_path / "poses").glob(".*"))  # no temporary files left behind


def test_volume_curves_of_several_chambers_are_the_same_in_worker_processes(small_two_chamber_design,
                                                                            tmp_path) -> None:
    # Each chamber's sweep runs in its own spawned process; serial and parallel must agree.
    from pneu_ros.atomic import atomic_directory
    from pneu_ros.optimize import OptimizeParams, design_problem, optimize_problem, write_design_bundle
    from pneu_ros.optimize.problem import PneumaticObjective

    design, fixed = small_two_chamber_design
    params = OptimizeParams(max_iterations=1)
    problem = design_problem(design, params, fixed=fixed)
    objective = PneumaticObjective(problem, params)
    known = objective.solve_state(np.full(objective.n_groups, -2.0), np.array([[0.3, 0.0], [0.0, 0.3]]),
                                  np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)))
    targets = tuple(e.x[: problem.n_outer] for e in known.equilibria)
    problem = dataclasses.replace(problem, targets=targets)
    result = optimize_problem(problem, params, quiet=True)
    with atomic_directory(tmp_path / "design") as staging:
        write_design_bundle(staging, problem, result, params, tet_kind=design.tet_kind, timings={})
    predictor = ShapePredictor(load_design_bundle(tmp_path / "design"))
    serial = predictor.volume_curves(samples=3, cache=False, processes=1)
    parallel = predictor.volume_curves(samples=3, cache=False, processes=2)
    assert len(serial) == 2
    for (p_serial, v_serial), (p_parallel, v_parallel) in zip(serial, parallel, strict=True):
        assert np.array_equal(p_serial, p_parallel) and np.allclose(v_serial, v_parallel, rtol=1e-12)
        assert np.all(np.diff(v_serial) > 0)
