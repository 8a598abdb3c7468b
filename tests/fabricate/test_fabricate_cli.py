"""``pneu fabricate DIR`` on a synthetic design directory, and its one-line errors."""

from __future__ import annotations

import json

import pytest
from fabricate_synthetic import synthetic_design, write_synthetic_bundle

from pneu_ros.cli.main import main
from pneu_ros.errors import InputError
from pneu_ros.fabricate.bundle import load_fabrication_input


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("design")
    write_synthetic_bundle(directory, synthetic_design(), hausdorff=2.5e-3)
    return directory


def test_fabricate_writes_into_dir_fabrication(bundle_dir, capsys):
    assert main(["fabricate", str(bundle_dir), "--quiet", "--no-pictures",
                 "--set", "fabricate.hausdorff_samples=2000"]) == 0
    out = bundle_dir / "fabrication"
    summary = json.loads((out / "fabrication.json").read_text())
    assert summary["hausdorff"]["optimizer_reported"] == [2.5e-3]
    assert summary["hausdorff"]["continuous"][0] < 1e-9 < summary["hausdorff"]["quantized"][0]
    assert (out / "object.3mf").is_file() and (out / "report.md").is_file()
    assert not list(out.glob("*.png"))
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith(str(out)) and "quantized" in lines[0]
    # Then the report's first lines: supply, strength, printed against the continuous optimum.
    assert [line.strip() for line in lines[1:]] == summary["headlines"]
    assert summary["headlines"][0].startswith("supply: ") and summary["headlines"][1].startswith("strength: ")
    assert summary["strength"]["entries"] and summary["supply"]["highest_pressure_Pa"] > 0


def test_port_option_and_rerun_replace_the_directory(bundle_dir):
    assert main(["fabricate", str(bundle_dir), "--quiet", "--no-pictures", "--no-simulate"]) == 0
    (bundle_dir / "fabrication" / "stale.txt").write_text("from an earlier run")
    assert main(["fabricate", str(bundle_dir), "--quiet", "--no-pictures", "--no-simulate",
                 "--port", "chamber=0,0,-18"]) == 0
    summary = json.loads((bundle_dir / "fabrication" / "fabrication.json").read_text())
    port = summary["channels"][0]["port_m"]
    assert abs(port[2] + 0.018) < 1e-9 and summary["hausdorff"]["quantized"] is None
    assert not (bundle_dir / "fabrication" / "stale.txt").exists()


@pytest.mark.parametrize("extra, message", [
    (["--port", "nozzle=0,0,0"], "'nozzle' is not a chamber index"),
    (["--port", "0=1,2"], "expected three coordinates"),
    (["--port", "0=0,0,500"], "no outer-surface triangle"),
    (["--set", "fabricate.channel_radius=-1"], "channel_radius: must be > 0"),
    (["--set", "fabricate.radius=1"], "unknown key"),
])
def test_bad_options_are_one_line_errors_with_exit_2(bundle_dir, tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    assert main(["fabricate", str(bundle_dir), "--quiet", "--no-simulate", "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pneu fabricate: error:") and message in err and "\n" not in err
    assert not out.exists()


def test_output_that_is_a_file_or_a_foreign_directory_is_refused(bundle_dir, tmp_path, capsys):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("keep me")
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "cat.jpg").write_text("keep me too")
    for out, message in ((a_file, "not a directory"), (foreign, "without fabrication.json")):
        assert main(["fabricate", str(bundle_dir), "--quiet", "--no-simulate", "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err
    assert a_file.read_text() == "keep me" and (foreign / "cat.jpg").read_text() == "keep me too"
    assert sorted(p.name for p in foreign.iterdir()) == ["cat.jpg"]
    # Under a file: it cannot be created, and that is found before any work (issue 21.2).
    assert main(["fabricate", str(bundle_dir), "--quiet", "--no-simulate", "-o", str(a_file / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot be created" in err and "notes.txt is not a directory" in err and "\n" not in err


def test_not_a_design_directory(tmp_path, capsys):
    assert main(["fabricate", str(tmp_path / "absent")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert main(["fabricate", str(tmp_path)]) == 2
    assert "not a design bundle" in capsys.readouterr().err
    assert not (tmp_path / "fabrication").exists()


def _drop_stored_targets(directory):
    import numpy as np

    data = {k: v for k, v in np.load(directory / "simulation.npz").items() if not k.startswith("targets_")}
    np.savez(directory / "simulation.npz", **data)


def test_targets_are_required_for_the_hausdorff(tmp_path):
    write_synthetic_bundle(tmp_path, synthetic_design())
    design, _ = load_fabrication_input(tmp_path, need_targets=False)
    assert design.targets == () and design.pressures == ()
    _drop_stored_targets(tmp_path)
    for child in (tmp_path / "frame").iterdir():
        child.unlink()
    # Neither stored in the bundle nor in frame/: refused, whichever bundle reader is installed.
    with pytest.raises(InputError, match="targets"):
        load_fabrication_input(tmp_path)


def test_fabricate_bundle_python_api(bundle_dir, tmp_path):
    from pneu_ros.fabricate import FabricateParams, fabricate_bundle

    steps = []
    out = tmp_path / "api"
    result = fabricate_bundle(bundle_dir, out, {"fabricate": {"hausdorff_samples": 1000}}, steps.append,
                              ports={"chamber": (0.0, 0.0, -0.018)}, pictures=False)
    assert result.directory == out and result.report == out / "report.md" and result.report.is_file()
    assert set(result.files) == {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert steps[0] == "quantize" and steps[-1] == "write files"
    line = result.summary_line()
    assert "\n" not in line and f"{len(result.parts)} material part(s)" in line
    assert f"{result.hausdorff_quantized[0]:.2e}" in line and f"all {len(result.checks)} pass" in line
    with pytest.raises(InputError, match="config section 'fabricate': unknown key.s. radius"):
        fabricate_bundle(bundle_dir, tmp_path / "bad", {"fabricate": {"radius": 1.0}})
    with pytest.raises(InputError, match="unknown section.s. radius"):
        fabricate_bundle(bundle_dir, tmp_path / "bad", {"radius": 1.0})
    with pytest.raises(InputError, match="'nozzle' is not a chamber index"):
        fabricate_bundle(bundle_dir, tmp_path / "bad", FabricateParams(simulate=False), ports={"nozzle": (0, 0, 0)})
    assert not (tmp_path / "bad").exists()


def test_targets_stored_in_the_bundle_are_used(tmp_path):
    import numpy as np

    design = synthetic_design()
    write_synthetic_bundle(tmp_path, design)
    for child in (tmp_path / "frame").iterdir():
        child.unlink()
    _drop_stored_targets(tmp_path)
    data = dict(np.load(tmp_path / "simulation.npz"))
    moved = design.targets[0] + 1e-3
    np.savez(tmp_path / "simulation.npz", **data, targets_0=moved)
    loaded, _ = load_fabrication_input(tmp_path)
    assert len(loaded.targets) == 1 and np.array_equal(loaded.targets[0], moved)
    np.savez(tmp_path / "simulation.npz", **data, targets_0=moved[:10])
    with pytest.raises(InputError, match=r"target(s_| )0 has shape \(10, 3\)"):
        load_fabrication_input(tmp_path)


def test_corrupt_simulation_file_is_a_one_line_error(tmp_path, capsys):
    write_synthetic_bundle(tmp_path, synthetic_design())
    raw = (tmp_path / "simulation.npz").read_bytes()
    (tmp_path / "simulation.npz").write_bytes(raw[: len(raw) // 2])
    assert main(["fabricate", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pneu fabricate: error:") and "simulation.npz" in err and "\n" not in err
    assert not (tmp_path / "fabrication").exists()
