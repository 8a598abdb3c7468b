"""The staged `pneu design` pipeline: output, resume by stage hash, and bad input."""

import json

import numpy as np
import pytest

from pneu_ros.cli.main import main
from pneu_ros.config import load_design_config
from pneu_ros.design.pipeline import PIPELINE_JSON, read_design_inputs, run_design_pipeline, stage_hashes
from pneu_ros.design.scenes import Scene, make_scene, write_scene_surfaces
from pneu_ros.errors import InputError
from pneu_ros.mesh import read_surface, write_surface
from fast_design import FAST_DESIGN_OVERRIDES, FAST_PALETTE_OVERRIDES

FAST = FAST_DESIGN_OVERRIDES + FAST_PALETTE_OVERRIDES

# A coarse scene, a coarse frame and two LM iterations: this tests the plumbing, not the optimum.


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory):
    """The coarse scene written as mm OBJ files, and read back (so the CLI sees the same arrays)."""
    scene = make_scene("cylinder-stretch", coarse=True)
    rest, (target,) = write_scene_surfaces(scene, tmp_path_factory.mktemp("scene"))
    return rest, target


@pytest.fixture(scope="module")
def scene(scene_files):
    rest, target = scene_files
    v, f = read_surface(rest)
    return Scene("cylinder-stretch", v, f, (read_surface(target)[0],), (target.stem[len("target_"):],))


@pytest.fixture(scope="module")
def finished(scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("pipeline") / "design"
    config = load_design_config(overrides=FAST)
    content = run_design_pipeline(scene.rest_vertices, scene.faces, scene.targets, scene.target_names, out, config,
                                  quiet=True)
    return out, config, content


def test_pipeline_writes_every_stage_and_the_bundle(finished, scene) -> None:
    out, _, content = finished
    for name in ("pipeline.json", "design.json", "design_mesh.vtu", "simulation.npz", "error_heatmap.png",
                 "optimization_log.json", f"simulated_{scene.target_names[0]}.obj", "chambers", "frame/frame.obj"):
        assert (out / name).exists(), name
    record = json.loads((out / PIPELINE_JSON).read_text())
    assert set(record["stages"]) == {"chambers", "frame", "optimize"}
    table = content["table1"]
    assert table["n_bvert"] == len(scene.rest_vertices) and table["n_chamber"] == 1
    assert table["n_iteration"] <= 2 and len(table["hausdorff"]) == 1


def test_same_inputs_resume_every_stage(finished, scene) -> None:
    out, config, content = finished
    before = (out / "design.json").read_text()
    again = run_design_pipeline(scene.rest_vertices, scene.faces, scene.targets, scene.target_names, out, config,
                                quiet=True)
    record = json.loads((out / PIPELINE_JSON).read_text())
    assert all(stage.get("resumed") for stage in record["stages"].values())
    assert again == content and (out / "design.json").read_text() == before


def test_an_optimize_setting_reruns_only_the_optimization(finished, scene, tmp_path) -> None:
    import shutil

    out = tmp_path / "alpha"
    shutil.copytree(finished[0], out)
    # Outputs made from the old design: print files, a V(p) sweep, a renamed target's surface.
    (out / "fabrication").mkdir()
    (out / "fabrication" / "report.md").write_text("old design")
    (out / "volume_curves.json").write_text("{}")
    (out / "simulated_old_name.obj").write_text("")
    changed = load_design_config(overrides=FAST + ["optimize.alpha=0.01"])
    calls = []
    content = run_design_pipeline(scene.rest_vertices, scene.faces, scene.targets, scene.target_names, out, changed,
                                  quiet=True, progress=lambda *args: calls.append(args))
    record = json.loads((out / PIPELINE_JSON).read_text())
    assert record["stages"]["chambers"].get("resumed") and record["stages"]["frame"].get("resumed")
    assert not record["stages"]["optimize"].get("resumed")
    assert content["optimization"]["alpha"] == 0.01
    assert not (out / "fabrication").exists() and not (out / "volume_curves.json").exists()
    assert not (out / "simulated_old_name.obj").exists() and (out / f"simulated_{scene.target_names[0]}.obj").exists()
    # Progress: every stage start (iteration 0, NaN), then one call per optimizer iteration, then
    # the palette stage's start and its iterations.
    assert [c[:2] for c in calls[:3]] == [("chambers", 0), ("frame", 0), ("optimize", 0)]
    assert all(np.isnan(c[2]) and np.isnan(c[3]) for c in calls[:3])
    iterations = [c for c in calls[3:] if c[0] == "optimize"]
    palette = calls[3 + len(iterations):]
    assert palette[0][:2] == ("palette", 0) and all(c[0] == "palette" for c in palette)
    assert [c[1] for c in iterations] == list(range(1, len(iterations) + 1))
    assert len(iterations) + len(palette) - 1 == content["table1"]["n_iteration"]
    assert all(np.isfinite(c[2]) and 0 < c[3] < 1 for c in iterations + palette[1:])
    assert iterations[-1][2] == pytest.approx(json.loads((out / "optimization_log.json").read_text())[-1]["objective"])
    assert content["palette"]["rounds"][-1]["free_groups"] == 0


def test_a_raising_progress_cancels_and_leaves_the_directory_as_it_was(finished, scene, tmp_path) -> None:
    import shutil

    out = tmp_path / "cancel"
    shutil.copytree(finished[0], out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}

    class Cancelled(Exception):
        pass

    def cancel(stage: str, iteration: int, objective: float, hausdorff: float) -> None:
        if stage == "optimize" and iteration >= 1:
            raise Cancelled()

    changed = load_design_config(overrides=FAST + ["optimize.alpha=0.02"])
    with pytest.raises(Cancelled):
        run_design_pipeline(scene.rest_vertices, scene.faces, scene.targets, scene.target_names, out, changed,
                            quiet=True, progress=cancel)
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cancel"]  # no staging copy left behind


def test_read_design_inputs_welds_seams_and_says_so(scene, tmp_path) -> None:
    # The rest surface and its target with vertex 0 stored twice (a seam), as modellers write it.
    rest_vertices = np.vstack([scene.rest_vertices, scene.rest_vertices[:1]])
    target_vertices = np.vstack([scene.targets[0], scene.targets[0][:1]])
    faces = scene.faces.copy()
    first_use = np.argwhere(faces == 0)[0]
    faces[tuple(first_use)] = len(scene.rest_vertices)
    write_surface(tmp_path / "rest.obj", rest_vertices, faces)
    write_surface(tmp_path / "target.obj", target_vertices, faces)
    lines: list[str] = []
    vertices, cleaned_faces, targets, _ = read_design_inputs(tmp_path / "rest.obj", [tmp_path / "target.obj"],
                                                            log=lines.append)
    np.testing.assert_allclose(vertices, scene.rest_vertices, atol=1e-12)
    np.testing.assert_array_equal(cleaned_faces, scene.faces)
    np.testing.assert_allclose(targets[0], scene.targets[0], atol=1e-12)
    assert len(lines) == 1 and "welded 1 seam-duplicate vertices" in lines[0] and "rest.obj" in lines[0]


def test_read_design_inputs_refuses_in_one_line_naming_the_file(tmp_path) -> None:
    from pneu_ros.mesh import sphere_surface

    ball, faces = sphere_surface(0.02, 2)
    write_surface(tmp_path / "ball.obj", ball, faces)
    write_surface(tmp_path / "open.obj", ball, faces[1:])
    # The open target has one face fewer; same vertices, so connectivity differs: give the rest one too.
    write_surface(tmp_path / "open_rest.obj", ball, faces[1:])
    with pytest.raises(InputError, match=r"open_rest.obj: not watertight \(3 boundary edges; one at "):
        read_design_inputs(tmp_path / "open_rest.obj", [tmp_path / "open.obj"])
    # Two bodies in one file.
    other, other_faces = sphere_surface(0.01, 1, center=(0.05, 0.0, 0.0))
    write_surface(tmp_path / "two.obj", np.vstack([ball, other]), np.vstack([faces, other_faces + len(ball)]))
    with pytest.raises(InputError, match=r"two.obj: the surface has 2 separate shells \(the second largest, 42 "
                                         r"vertices, around \(50.0, 0.0, 0.0\) mm\); design each body on its own"):
        read_design_inputs(tmp_path / "two.obj", [tmp_path / "two.obj"])
    # A target that crosses itself is named by its file, with a place.
    dented = ball.copy()
    dented[ball[:, 0] > 0.015] += np.array([-0.0437, 0.0013, 0.0007])  # pushes a cap through the far side
    write_surface(tmp_path / "dented.obj", dented, faces)
    with pytest.raises(InputError,
                       match=r"dented.obj: the surface intersects itself \(\d+ triangles involved; one at "):
        read_design_inputs(tmp_path / "ball.obj", [tmp_path / "dented.obj"])


def test_read_design_inputs_reads_mm_and_names_bad_files(scene_files, scene, tmp_path) -> None:
    rest, target = scene_files
    vertices, faces, targets, names = read_design_inputs(rest, [target, target])
    np.testing.assert_allclose(vertices, scene.rest_vertices)
    np.testing.assert_array_equal(faces, scene.faces)
    assert len(targets) == 2 and names == [target.stem[len("target_"):], target.stem[len("target_"):] + "_2"]
    # Millimetre files read as metres make an object far too large to print: refused, with a hint.
    with pytest.raises(InputError,
                       match=r"across, too large to print \(is the file in millimetres\? pass --units mm\)"):
        read_design_inputs(rest, [target], units="m")
    fewer = tmp_path / "fewer.obj"
    write_surface(fewer, scene.rest_vertices[:-1], scene.faces[:-3] % (len(scene.rest_vertices) - 1), units="mm")
    with pytest.raises(InputError, match="fewer.obj"):
        read_design_inputs(rest, [fewer])
    with pytest.raises(InputError, match="missing.obj"):
        read_design_inputs(rest, [tmp_path / "missing.obj"])
    # Same counts, other connectivity: the error names the first face that differs.
    rewired = scene.faces.copy()
    rewired[7] = rewired[7][[0, 2, 1]]
    other = tmp_path / "rewired.obj"
    write_surface(other, scene.rest_vertices, rewired, units="mm")
    with pytest.raises(InputError, match=rf"rewired.obj: face 7 is {rewired[7].tolist()}".replace("[", r"\[")):
        read_design_inputs(rest, [other])


def test_stage_hashes_chain(scene) -> None:
    config = load_design_config()
    base = stage_hashes(scene.rest_vertices, scene.faces, scene.targets, scene.target_names, config, None, "frame")
    frame = load_design_config(overrides=["frame.edge_length=8e-3"])
    other = stage_hashes(scene.rest_vertices, scene.faces, scene.targets, scene.target_names, frame, None, "frame")
    assert other["chambers"] == base["chambers"]
    assert other["frame"] != base["frame"] and other["optimize"] != base["optimize"]
    moved = [t + 1e-6 for t in scene.targets]
    assert stage_hashes(scene.rest_vertices, scene.faces, moved, scene.target_names, config, None,
                        "frame")["chambers"] != base["chambers"]


def test_an_output_that_cannot_be_created_is_refused_before_the_inputs_are_read(tmp_path, capsys) -> None:
    from pneu_ros.cli.main import main

    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    # The rest surface does not even exist: the output is checked first.
    assert main(["design", str(tmp_path / "missing.obj"), str(tmp_path / "missing_target.obj"),
                 "-o", str(a_file / "design")]) == 2
    err = capsys.readouterr().err.strip()
    assert "-o" in err and "cannot be created" in err and "\n" not in err


def test_a_foreign_directory_is_never_overwritten(scene, tmp_path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not a pneu design directory"):
        run_design_pipeline(scene.rest_vertices, scene.faces, scene.targets, scene.target_names, tmp_path,
                            load_design_config(), quiet=True)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_cli_bad_input_is_one_line_exit_2_and_no_output(scene, tmp_path, capsys) -> None:
    rest = tmp_path / "rest.obj"
    write_surface(rest, scene.rest_vertices, scene.faces, units="mm")
    reordered = tmp_path / "reordered.obj"
    write_surface(reordered, scene.rest_vertices * 1.01, scene.faces[::-1], units="mm")
    out = tmp_path / "out"
    cases = [
        [str(rest), str(reordered), "-o", str(out)],
        [str(rest), str(tmp_path / "missing.obj"), "-o", str(out)],
        [str(rest), str(rest), "-o", str(out), "--set", "optimize.alpha=-1"],
        [str(rest), str(rest), "-o", str(out), "--set", "optimize.nope=1"],
        [str(rest), str(rest), "-o", str(out), "--max-volume", "-2"],
    ]
    for argv in cases:
        assert main(["design", *argv, "--quiet"]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("pneu design: error:") and "\n" not in err, err
        assert not out.exists()


def test_cli_design_resumes_and_prints_a_summary(finished, scene_files, tmp_path, capsys) -> None:
    import shutil

    rest, target = scene_files
    out, _, content = finished
    copy = tmp_path / "cli"
    shutil.copytree(out, copy)
    sets = sum((["--set", s] for s in FAST), [])
    assert main(["design", str(rest), str(target), "-o", str(copy), "--quiet", *sets]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    assert "Hausdorff" in printed[0]
    # Then whether it fits the supply and the strength limits, and what the palette cost.
    assert printed[1].startswith("  supply: highest pressure") and "within the supply 200.0 kPa" in printed[1]
    on_bound = max(max(row) for row in content["pressures"]) >= 200e3 * (1 - 1e-3)
    assert printed[2].startswith("  supply: ") == on_bound
    assert printed[2 + on_bound].startswith("  strength: smallest safety factor")
    # Whether the strength limit held the design back (its penalty 1 % or more of the objective).
    optimization = content["optimization"]
    held = optimization["strength_term"] >= 0.01 * optimization["objective"]
    assert optimization["strength_limit"] is True
    assert printed[3 + on_bound].startswith("  strength: the limit holds the design back") == held
    assert printed[3 + on_bound + held].startswith("  palette: continuous optimum")
    assert len(printed) == 4 + on_bound + held
    record = json.loads((copy / PIPELINE_JSON).read_text())
    assert all(stage.get("resumed") for stage in record["stages"].values())
    data = json.loads((copy / "design.json").read_text())
    assert data["target_names"] == [target.stem[len("target_"):]]
    assert np.asarray(data["pressures"]).shape == (1, 1)


def test_a_chamber_too_small_for_a_frame_designs_with_pressures_only(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The eared head's cheek at 30-degree creases: its chamber holds no quad edge of the frame
    (docs/input.md, "Working surface"). The design mesh and the palette stage used to stop on the
    empty frame; the design now goes on with pressures only."""
    from user_corpus import SHAPES

    shape = SHAPES["eared-head"]()
    rest_path, target_paths = shape.write(tmp_path / "input")
    rest, faces, targets, names = read_design_inputs(rest_path, target_paths, units=shape.units)
    config = load_design_config(overrides=["surface.feature_angle_deg=30", "optimize.max_iterations=2",
                                           "optimize.max_pressure=0", "optimize.hausdorff_samples=2000"])
    lines: list[str] = []
    content = run_design_pipeline(rest, faces, targets, names, tmp_path / "design", config, quiet=True,
                                  log=lines.append)
    assert content["table1"]["n_var_mat"] == 0 and "palette" not in content
    # The console says why, and what to try.
    assert any(line.startswith("frame: no frame:") and "frame.edge_length = 6 mm" in line for line in lines), lines
    assert content["table1"]["n_iteration"] == 2 and max(max(row) for row in content["pressures"]) > 0
