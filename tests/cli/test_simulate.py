"""``pneu simulate``: JSON report, outputs, and one-line exit-2 errors with no output file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pneu_ros.cli.main import main
from pneu_ros.cli.simulate import fix_mask
from pneu_ros.errors import InputError
from pneu_ros.mesh import cylinder_surface, read_surface, read_tet_mesh, sphere_surface, write_surface

JSON_KEYS = {"converged", "newton_iterations", "residual", "n_vertices", "n_tets", "element", "chamber_volume_rest",
             "chamber_volume", "outer_volume_rest", "outer_volume", "max_displacement", "seconds"}


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("simulate")
    v, f = cylinder_surface(0.010, 0.040, 0.003)
    write_surface(root / "body.obj", v, f)  # written in mm
    v, f = cylinder_surface(0.005, 0.025, 0.003)
    write_surface(root / "chamber.obj", v, f)
    v, f = cylinder_surface(0.005, 0.025, 0.003, center=(0.0, 0.0, 0.06))
    write_surface(root / "outside.obj", v, f)
    v, f = cylinder_surface(0.005, 0.025, 0.003, center=(0.008, 0.0, 0.0))
    write_surface(root / "crossing.obj", v, f)
    v, f = sphere_surface(0.01, 1)
    write_surface(root / "open.obj", v, f[1:])
    v2, f2 = sphere_surface(0.01, 1, center=(0.0113, 0.0011, 0.0007))
    write_surface(root / "self.obj", np.vstack([v, v2]), np.vstack([f, f2 + len(v)]))
    (root / "garbage.obj").write_text("v 1 2\nf 1 2 3 4 5\n")
    return root


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["simulate", *argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_json_report_and_vtu_output(files: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = files / "out.vtu"
    code, stdout, _ = _run(capsys, str(files / "body.obj"), "--chamber", str(files / "chamber.obj"),
                           "--pressure", "3e4", "--fix", "z < -19.9", "--E", "5e5", "--nu", "0.45",
                           "-o", str(out), "--json")
    assert code == 0
    report = json.loads(stdout)
    assert set(report) == JSON_KEYS
    assert report["converged"] is True
    assert report["chamber_volume"][0] > report["chamber_volume_rest"][0] > 0
    assert report["outer_volume"] > report["outer_volume_rest"]
    assert 0 < report["max_displacement"] < 0.01
    mesh = read_tet_mesh(out)
    assert mesh.n_tets == report["n_tets"] and mesh.n_vertices == report["n_vertices"]
    # The fixed cap stays where it was (file in mm).
    body_v, _ = read_surface(files / "body.obj")
    cap = body_v[:, 2] < -0.0199
    np.testing.assert_allclose(mesh.vertices[: len(body_v)][cap], body_v[cap], atol=1e-12)


def test_tet_mesh_input_finds_its_chamber_and_obj_output(files: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mesh_file = files / "rest.vtu"
    code, stdout, _ = _run(capsys, str(files / "body.obj"), "--chamber", str(files / "chamber.obj"),
                           "--pressure", "0", "-o", str(mesh_file), "--json")
    assert code == 0
    out = files / "out.obj"
    code, stdout, _ = _run(capsys, str(mesh_file), "--pressure", "2e4", "-o", str(out), "--json")
    assert code == 0
    report = json.loads(stdout)
    assert report["converged"] and len(report["chamber_volume"]) == 1
    v, f = read_surface(out)
    assert len(v) == len(read_surface(files / "body.obj")[0])
    code, stdout, _ = _run(capsys, str(mesh_file), "--chamber", str(files / "chamber.obj"), "--pressure", "2e4",
                           "--json")
    assert code == 0 and json.loads(stdout)["chamber_volume"] == pytest.approx(report["chamber_volume"], rel=1e-9)


@pytest.mark.parametrize("case, argv, message", [
    ("open", ["{d}/open.obj", "--chamber", "{d}/chamber.obj", "--pressure", "1e4"], "not watertight"),
    ("self", ["{d}/self.obj", "--pressure", "1e4"], "intersects itself"),
    ("outside", ["{d}/body.obj", "--chamber", "{d}/outside.obj", "--pressure", "1e4"], "outside the object"),
    ("crossing", ["{d}/body.obj", "--chamber", "{d}/crossing.obj", "--pressure", "1e4"], "crosses"),
    ("E", ["{d}/body.obj", "--chamber", "{d}/chamber.obj", "--pressure", "1e4", "--E", "0"], "--E"),
    ("nu", ["{d}/body.obj", "--chamber", "{d}/chamber.obj", "--pressure", "1e4", "--nu", "0.5"], "--nu"),
    ("nu-low", ["{d}/body.obj", "--chamber", "{d}/chamber.obj", "--pressure", "1e4", "--nu", "-1"], "--nu"),
    ("missing", ["{d}/nothing.obj", "--pressure", "1e4"], "no such file"),
    ("garbage", ["{d}/garbage.obj", "--pressure", "1e4"], "garbage.obj"),
    ("count", ["{d}/body.obj", "--chamber", "{d}/chamber.obj", "--pressure", "1e4", "2e4"], "--pressure"),
    ("nochamber", ["{d}/body.obj", "--pressure", "1e4"], "no chamber"),
    ("fix", ["{d}/body.obj", "--chamber", "{d}/chamber.obj", "--pressure", "1e4", "--fix", "import os"], "--fix"),
    ("maxvol", ["{d}/body.obj", "--chamber", "{d}/chamber.obj", "--pressure", "1e4", "--max-volume", "-1"],
     "--max-volume"),
])
def test_bad_input_exits_2_with_one_line_and_no_output(files: Path, capsys: pytest.CaptureFixture[str],
                                                      case: str, argv: list[str], message: str) -> None:
    out = files / f"err-{case}.vtu"
    code, stdout, stderr = _run(capsys, *[a.format(d=files) for a in argv], "-o", str(out), "--json")
    assert code == 2
    assert stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pneu simulate: error: ") and message in lines[0]
    assert not out.exists()
    assert not list(files.glob(f".err-{case}*"))


def test_fix_predicates() -> None:
    points = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [-1.0, 0.5, 10.0]])
    np.testing.assert_array_equal(fix_mask("z < 0.5", points), [True, False, False])
    np.testing.assert_array_equal(fix_mask("0 < z < 5 or x < -0.5", points), [False, True, True])
    np.testing.assert_array_equal(fix_mask("(abs(x) < 0.5) & (y == 0)", points), [True, False, False])
    np.testing.assert_array_equal(fix_mask("not sqrt(x**2 + y**2) > 1", points), [True, False, False])
    with pytest.raises(InputError, match="not allowed"):
        fix_mask("__import__('os')", points)
    with pytest.raises(InputError, match="not a predicate"):
        fix_mask("z + 1", points)
    with pytest.raises(InputError, match="not a valid expression"):
        fix_mask("z <", points)
