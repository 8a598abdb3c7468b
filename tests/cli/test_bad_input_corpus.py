"""A bad-input corpus made by code (issue 21.7): every ``pneu`` subcommand refuses bad input
with exit code 2, one stderr line naming the file or option, no traceback and no output.

The cases are generated, not written out: each subcommand's file arguments are given as
:data:`FILE_KINDS` (missing, a directory, empty, not UTF-8, random bytes, over the size limit
of pneu_ros/config.py, the wrong format), each directory argument as :data:`DIRECTORY_KINDS`,
each numeric option as :data:`NUMBER_KINDS` (negative, zero, NaN, infinity, not a number),
``--set`` overrides as :data:`SET_KINDS` (unknown key, wrong type, out of range, ...), outputs
as :data:`OUTPUT_KINDS` (paths that cannot be written), and surfaces with coordinates 1000x
too large or too small. They run in-process (``pneu_ros.cli.main.main``), with the entry point
of each command's real work replaced by a guard that fails the case: a refusal must come before
any work starts. A few run as subprocesses of the installed ``pneu`` to show, end to end, that
no traceback and no warning reach the terminal.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import os
import random
import shutil
import subprocess
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fabricate"))
from fabricate_synthetic import synthetic_design, write_synthetic_bundle

from pneu_ros.actuate.calibration import model_inflation_curve, write_inflation_csv
from pneu_ros.cli.main import main
from pneu_ros.config import MAX_INPUT_BYTES, MAX_MESH_BYTES

FILE_KINDS = ("missing", "directory", "empty", "not-utf8", "garbage", "huge", "wrong-format")
DIRECTORY_KINDS = ("missing", "a-file", "empty", "key-file-not-utf8", "key-file-garbage", "key-file-huge",
                   "key-file-wrong-format", "data-garbage")
NUMBER_KINDS = {"negative": "-1", "zero": "0", "nan": "nan", "inf": "inf", "non-numeric": "abc"}
SET_KINDS = ("unknown-key", "unknown-section", "no-equals", "wrong-type", "out-of-range", "nan")
OUTPUT_KINDS = ("under-a-file", "unwritable-directory", "name-too-long")

# The argv of each case is a template: {w} is the workspace of valid inputs, {c} the case's own
# directory (where its bad files are made and its output would go).
REST, TARGET = "{w}/scene/rest.obj", "{w}/scene/target_stretch.obj"
BODY, CHAMBER = "{w}/body.obj", "{w}/chamber.obj"
BUNDLE, SEQUENCE, CURVE = "{w}/bundle", "{w}/sequence.yaml", "{w}/curve.csv"


@dataclasses.dataclass(frozen=True)
class Case:
    """One bad invocation: ``argv`` (templates), the bad ``files`` to make in the case directory
    first (relative path, kind, role), and ``match``, a text the error line must contain."""

    name: str
    argv: tuple[str, ...]
    files: tuple[tuple[str, str, str], ...] = ()
    match: str = ""


# --- making the bad files ----------------------------------------------------------------------

SUFFIX = {"mesh": ".obj", "yaml": ".yaml", "csv": ".csv", "indices": ".txt"}
LATIN1 = {  # text in latin-1, not UTF-8, otherwise close to a real file of its role
    "mesh": "# mod\xe8le\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    "yaml": "name: caf\xe9\n",
    "csv": "time_s,pressure_pa\n0.0,1\xe9\n",
    "indices": "1 2 3 \xe9\n",
}
WRONG_FORMAT = {  # well-formed text of another format
    "mesh": '{"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]]}\n',
    "yaml": "- a list\n- not a mapping\n",
    "csv": "pressure;volume\n1;2\n",
    "indices": "vertex: seven\n",
}


def make_bad_file(path: Path, kind: str, role: str) -> None:
    if kind == "missing":
        return
    if kind == "directory":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "not-utf8":
        path.write_bytes(LATIN1[role].encode("latin-1"))
    elif kind == "garbage":
        path.write_bytes(random.Random(path.name).randbytes(4096))
    elif kind == "huge":
        with open(path, "wb") as handle:  # sparse: the size check must come before any reading
            handle.truncate((MAX_MESH_BYTES if role == "mesh" else MAX_INPUT_BYTES) + 1)
    elif kind == "wrong-format":
        path.write_text(WRONG_FORMAT[role])
    else:
        raise AssertionError(kind)


# Per directory role: the file that describes it, and the data file it points at.
KEY_FILE = {"chambers-dir": "chambers.json", "bundle-dir": "design.json", "bag-dir": "metadata.yaml"}
DATA_FILE = {"chambers-dir": "layout.npz", "bundle-dir": "simulation.npz", "bag-dir": "golden_valve_commands.mcap"}
BAG_FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "bags" / "golden_valve_commands"


def make_bad_directory(path: Path, kind: str, role: str, workspace: Path) -> None:
    """A directory argument of ``role`` that is bad in the way ``kind`` says: missing, a file, empty,
    a describing file (``KEY_FILE``) that is bad, or a good describing file beside random data."""
    if kind == "missing":
        return
    if kind == "a-file":
        path.write_text("a file, not a directory\n")
        return
    path.mkdir()
    if kind == "empty":
        return
    key, data = path / KEY_FILE[role], path / DATA_FILE[role]
    if kind == "data-garbage":
        good_key = {"chambers-dir": None, "bundle-dir": workspace / "bundle" / "design.json",
                    "bag-dir": BAG_FIXTURE / "metadata.yaml"}[role]
        if good_key is None:
            key.write_text(json.dumps({"target_names": ["stretch"], "n_chambers": 1}))
        else:
            shutil.copy(good_key, key)
        data.write_bytes(random.Random(role).randbytes(4096))
        return
    if role == "bundle-dir":  # the arrays of a real bundle, beside a bad design.json
        shutil.copy(workspace / "bundle" / "simulation.npz", data)
    elif role == "chambers-dir":
        data.write_bytes(random.Random(kind).randbytes(512))
    if kind == "key-file-wrong-format" and key.suffix == ".json":
        key.write_text("[1, 2, 3]\n")  # JSON, but not the mapping it should be
    else:
        make_bad_file(key, kind.removeprefix("key-file-"), "yaml")


# --- generating the cases -------------------------------------------------------------------------

def file_cases(command: str, label: str, role: str, argv: tuple[str, ...]) -> Iterator[Case]:
    """``argv`` with ``{bad}`` where the file goes, for every kind of bad file."""
    name = f"{label.strip('-').replace('-', '_')}{SUFFIX[role]}"
    for kind in FILE_KINDS:
        yield Case(f"{command}-{label.strip('-')}-{kind}", tuple(a.replace("{bad}", "{c}/" + name) for a in argv),
                   ((name, kind, role),), match=name)


def directory_cases(command: str, role: str, argv: tuple[str, ...]) -> Iterator[Case]:
    for kind in DIRECTORY_KINDS:
        yield Case(f"{command}-{role}-{kind}", tuple(a.replace("{bad}", "{c}/baddir") for a in argv),
                   (("baddir", kind, role),), match="baddir")


def number_cases(command: str, option: str, argv: tuple[str, ...], kinds: tuple[str, ...] = tuple(NUMBER_KINDS)
                 ) -> Iterator[Case]:
    """``argv`` with ``{n}`` where the number goes; ``kinds``: the values that are wrong for it."""
    for kind in kinds:
        yield Case(f"{command}-{option.strip('-')}-{kind}", tuple(a.replace("{n}", NUMBER_KINDS[kind]) for a in argv),
                   match=option)


def set_cases(command: str, argv: tuple[str, ...], keys: dict[str, str]) -> Iterator[Case]:
    """``--set`` mistakes; ``keys``: a float key and an out-of-range value for it, as ``key=value``."""
    float_key = keys["float"]
    items = {"unknown-key": (f"{float_key.split('.')[0]}.no_such_key=1", "unknown key"),
             "unknown-section": ("no_such_section.key=1", "no_such_section"),
             "no-equals": (float_key, "expected key=value"),
             "wrong-type": (f"{float_key}=six", float_key),
             "out-of-range": (keys["out_of_range"], keys["out_of_range"].split("=")[0]),
             "nan": (f"{keys['positive']}=nan", keys["positive"])}
    for kind in SET_KINDS:
        item, match = items[kind]
        yield Case(f"{command}-set-{kind}", (*argv, "--set", item), match=match)


def output_cases(command: str, argv: tuple[str, ...], option: str = "-o", suffix: str = "") -> Iterator[Case]:
    """``argv`` with ``{out}`` where the output path goes, for every path that cannot be written."""
    paths = {"under-a-file": "{w}/a_file.txt/out" + suffix,
             # Not writable even for root (os.access says so for /proc/self).
             "unwritable-directory": "/proc/self/pneu_out" + suffix,
             "name-too-long": "{c}/" + "x" * 300 + suffix}
    named = {"under-a-file": f"{option} ", "unwritable-directory": "/proc/self/pneu_out", "name-too-long": "too long"}
    for kind in OUTPUT_KINDS:
        yield Case(f"{command}-output-{kind}", tuple(a.replace("{out}", paths[kind]) for a in argv), match=named[kind])


def corpus() -> list[Case]:
    cases: list[Case] = []
    add = cases.extend
    out = ("-o", "{c}/out")

    # pneu design
    design = ("design", REST, TARGET, *out, "--quiet")
    add(file_cases("design", "rest", "mesh", ("design", "{bad}", TARGET, *out, "--quiet")))
    add(file_cases("design", "target", "mesh", ("design", REST, "{bad}", *out, "--quiet")))
    add(file_cases("design", "--config", "yaml", (*design, "--config", "{bad}")))
    add(file_cases("design", "--materials", "yaml", (*design, "--materials", "{bad}")))
    add(number_cases("design", "--max-volume", (*design, "--max-volume", "{n}")))
    add(set_cases("design", design, {"float": "frame.edge_length", "positive": "optimize.alpha",
                                     "out_of_range": "chambers.wall_thickness=-0.006"}))
    add(output_cases("design", ("design", REST, TARGET, "-o", "{out}", "--quiet")))
    add([Case("design-units-m-for-a-mm-file", (*design, "--units", "m"), match="--units mm"),
         Case("design-coordinates-1000x", ("design", "{w}/scene/rest_x1000.obj", "{w}/scene/target_x1000.obj", *out),
              match="too large to print"),
         Case("design-coordinates-0.001x", ("design", "{w}/scene/rest_x0.001.obj", "{w}/scene/target_x0.001.obj",
                                            *out), match="--units m"),
         Case("design-target-in-other-units", ("design", REST, "{w}/scene/target_x1000.obj", *out),
              match="target_x1000.obj"),
         Case("design-foreign-output-directory", ("design", REST, TARGET, "-o", "{w}/scene"), match="-o"),
         Case("design-mode-unknown", (*design, "--mode", "best"), match="--mode"),
         Case("design-no-target", ("design", REST, *out), match="TARGET")])

    # pneu chambers
    chambers = ("chambers", REST, TARGET, *out, "--quiet")
    add(file_cases("chambers", "rest", "mesh", ("chambers", "{bad}", TARGET, *out, "--quiet")))
    add(file_cases("chambers", "--config", "yaml", (*chambers, "--config", "{bad}")))
    add(file_cases("chambers", "--fixed-indices", "indices", (*chambers, "--fixed-indices", "{bad}")))
    add(set_cases("chambers", chambers, {"float": "chambers.wall_thickness", "positive": "chambers.grid_spacing",
                                         "out_of_range": "chambers.wall_thickness=-0.006"}))
    add(output_cases("chambers", ("chambers", REST, TARGET, "-o", "{out}", "--quiet")))
    add([Case("chambers-coordinates-1000x", ("chambers", "{w}/scene/rest_x1000.obj", "{w}/scene/target_x1000.obj",
                                             *out), match="too large to print"),
         Case("chambers-fixed-index-out-of-range", (*chambers, "--fixed-indices", "{w}/index_out_of_range.txt"),
              match="index_out_of_range.txt")])

    # pneu frame
    frame = ("frame", "{w}/empty_dir", *out)
    add(directory_cases("frame", "chambers-dir", ("frame", "{bad}", *out)))
    add(file_cases("frame", "--config", "yaml", (*frame, "--config", "{bad}")))
    add(set_cases("frame", frame, {"float": "frame.edge_length", "positive": "frame.thickness",
                                   "out_of_range": "frame.edge_length=-0.006"}))
    add(output_cases("frame", ("frame", "{w}/empty_dir", "-o", "{out}")))

    # pneu simulate
    simulate = ("simulate", BODY, "--chamber", CHAMBER, "--pressure", "1e4", "-o", "{c}/out.vtu")
    add(file_cases("simulate", "surface", "mesh", ("simulate", "{bad}", "--chamber", CHAMBER, "--pressure", "1e4",
                                                   "-o", "{c}/out.vtu")))
    add(file_cases("simulate", "--chamber", "mesh", ("simulate", BODY, "--chamber", "{bad}", "--pressure", "1e4",
                                                     "-o", "{c}/out.vtu")))
    add(number_cases("simulate", "--pressure", ("simulate", BODY, "--chamber", CHAMBER, "--pressure", "{n}",
                                                "-o", "{c}/out.vtu"), ("nan", "inf", "non-numeric")))
    add(number_cases("simulate", "--E", (*simulate, "--E", "{n}")))
    add(number_cases("simulate", "--nu", (*simulate, "--nu", "{n}"), ("nan", "inf", "non-numeric")))
    add(number_cases("simulate", "--max-volume", (*simulate, "--max-volume", "{n}")))
    add(output_cases("simulate", ("simulate", BODY, "--chamber", CHAMBER, "--pressure", "1e4", "-o", "{out}"),
                     suffix=".vtu"))
    add([Case("simulate-output-suffix", ("simulate", BODY, "--chamber", CHAMBER, "--pressure", "1e4", "-o",
                                         "{c}/out.stl"), match="-o"),
         Case("simulate-coordinates-1000x", ("simulate", "{w}/body_x1000.obj", "--chamber", "{w}/chamber_x1000.obj",
                                             "--pressure", "1e4", "-o", "{c}/out.vtu"), match="body_x1000.obj"),
         Case("simulate-fix-not-a-predicate", (*simulate, "--fix", "z + 1"), match="--fix")])

    # pneu fabricate
    fabricate = ("fabricate", BUNDLE, *out, "--quiet", "--no-pictures", "--no-simulate")
    add(directory_cases("fabricate", "bundle-dir", ("fabricate", "{bad}", *out, "--quiet", "--no-simulate")))
    add(file_cases("fabricate", "--materials", "yaml", (*fabricate, "--materials", "{bad}")))
    add(file_cases("fabricate", "--config", "yaml", (*fabricate, "--config", "{bad}")))
    add(set_cases("fabricate", fabricate, {"float": "fabricate.channel_radius", "positive": "fabricate.channel_radius",
                                           "out_of_range": "fabricate.channel_radius=-0.001"}))
    add(output_cases("fabricate", ("fabricate", BUNDLE, "-o", "{out}", "--quiet", "--no-simulate")))
    add([Case("fabricate-port-unknown-chamber", (*fabricate, "--port", "nozzle=0,0,0"), match="--port"),
         Case("fabricate-port-two-coordinates", (*fabricate, "--port", "0=1,2"), match="--port"),
         Case("fabricate-port-nan", (*fabricate, "--port", "0=nan,0,0"), match="--port"),
         Case("fabricate-foreign-output-directory", ("fabricate", BUNDLE, "-o", "{w}/scene", "--quiet",
                                                     "--no-simulate"), match="-o")])

    # pneu valves (a port that does not exist: nothing may get as far as opening it but the last case)
    valves = ("valves", "--port", "{c}/no_such_tty")
    add(file_cases("valves", "--config", "yaml", (*valves, "--config", "{bad}", "status")))
    add(number_cases("valves", "--settle", (*valves, "--settle", "{n}", "status"), ("negative", "nan", "inf",
                                                                                   "non-numeric")))
    add(number_cases("valves", "ms", (*valves, "pulse", "0", "inflate", "{n}"), ("negative", "zero",
                                                                                      "non-numeric")))
    add(number_cases("valves", "chamber", (*valves, "pulse", "{n}", "inflate", "100"), ("negative",
                                                                                             "non-numeric")))
    add([Case("valves-port-missing", (*valves, "status"), match="no_such_tty"),
         Case("valves-pulse-kind", (*valves, "pulse", "0", "deflate", "100"), match="kind")])

    # pneu calibrate
    calibrate = ("calibrate", CURVE, "-o", "{c}/out.yaml")
    add(file_cases("calibrate", "csv", "csv", ("calibrate", "{bad}", "-o", "{c}/out.yaml")))
    add(file_cases("calibrate", "--volume-curve", "csv", (*calibrate, "--volume-curve", "{bad}")))
    add(file_cases("calibrate", "--config", "yaml", (*calibrate, "--config", "{bad}")))
    add(output_cases("calibrate", ("calibrate", CURVE, "-o", "{out}"), suffix=".yaml"))

    # pneu bag
    add(directory_cases("bag-info", "bag-dir", ("bag", "info", "{bad}")))
    add(directory_cases("bag-play", "bag-dir", ("bag", "play", "{bad}")))
    for option in ("--rate", "--clock"):
        add(number_cases("bag-play", option, ("bag", "play", "{w}/empty_dir", option, "{n}"),
                         ("negative", "zero", "nan", "inf", "non-numeric")))
    add(number_cases("bag-play", "--wait-subscribers", ("bag", "play", "{w}/empty_dir", "--wait-subscribers", "{n}"),
                     ("negative", "nan", "inf", "non-numeric")))
    for option in ("--duration", "--count"):
        add(number_cases("bag-record", option, ("bag", "record", "/pneu/valve_state", *out, option, "{n}"),
                         ("negative", "zero", "nan", "inf", "non-numeric") if option == "--duration"
                         else ("negative", "zero", "non-numeric")))
    add(output_cases("bag-record", ("bag", "record", "/pneu/valve_state", "-o", "{out}", "--count", "1")))
    add([Case("bag-record-output-exists", ("bag", "record", "/pneu/valve_state", "-o", "{w}/scene", "--count", "1"),
              match="scene"),
         Case("bag-record-storage", ("bag", "record", "/pneu/valve_state", *out, "--storage", "rosbag"),
              match="--storage")])
    add([Case(f"bag-record-topic-{kind}", ("bag", "record", "/pneu/valve_state", name, *out), match=f"topic {name!r}")
         for kind, name in (("space", "pneu/valve state"), ("empty", ""), ("digit", "pneu/1state"))])

    # pneu graph: only its checks before any node starts
    graph = ("graph", "--log-dir", "{c}/logs")
    add(file_cases("graph", "--params", "yaml", (*graph, "--params", "{bad}")))
    add(file_cases("graph", "--sequence", "yaml", (*graph, "--bundle", BUNDLE, "--sequence", "{bad}")))
    add(directory_cases("graph", "bundle-dir", (*graph, "--bundle", "{bad}")))
    add(number_cases("graph", "--duration", (*graph, "--bundle", BUNDLE, "--duration", "{n}"),
                     ("negative", "zero", "non-numeric")))
    add([Case("graph-namespace", (*graph, "--namespace", "9rig"), match="--namespace"),
         Case("graph-sequence-unknown-target", (*graph, "--bundle", BUNDLE, "--sequence", "{w}/unknown_target.yaml"),
              match="unknown_target.yaml"),
         Case("graph-port-and-sim", (*graph, "--sim", "--port", "emulator://"), match="--port")])

    # pneu firmware sim
    sim = ("firmware", "sim")
    add(number_cases("firmware", "--speed", (*sim, "--speed", "{n}"), ("negative", "nan", "inf", "non-numeric")))
    add(number_cases("firmware", "--duration", (*sim, "--duration", "{n}"), ("negative", "nan", "inf", "non-numeric")))
    add(output_cases("firmware", (*sim, "--pin-log", "{out}"), option="--pin-log", suffix=".csv"))
    add([Case("firmware-action", ("firmware", "flash"), match="ACTION")])

    # pneu demo
    demo = ("demo", *out)
    add(number_cases("demo", "--hold", (*demo, "--hold", "{n}")))
    add(number_cases("demo", "--ros-domain", (*demo, "--ros-domain", "{n}"), ("negative", "zero", "non-numeric")))
    add(set_cases("demo", demo, {"float": "frame.edge_length", "positive": "optimize.alpha",
                                 "out_of_range": "chambers.wall_thickness=-0.006"}))
    add(output_cases("demo", ("demo", "-o", "{out}")))
    add([Case("demo-scene", (*demo, "--scene", "teapot"), match="--scene"),
         Case("demo-ros-domain-too-large", (*demo, "--ros-domain", "1000"), match="--ros-domain")])

    # pneu bench
    bench = ("bench", "cylinder-stretch", "--size", "coarse", *out)
    add(file_cases("bench", "--config", "yaml", (*bench, "--config", "{bad}")))
    add(set_cases("bench", bench, {"float": "frame.edge_length", "positive": "optimize.alpha",
                                   "out_of_range": "chambers.wall_thickness=-0.006"}))
    add(output_cases("bench", ("bench", "cylinder-stretch", "--size", "coarse", "-o", "{out}")))
    add([Case("bench-row", ("bench", "teapot", *out), match="teapot"),
         Case("bench-size", ("bench", "--size", "huge", *out), match="--size")])

    # pneu scene, info, and the command line itself
    add(output_cases("scene", ("scene", "cylinder-stretch", "--coarse", "-o", "{out}")))
    add([Case("scene-name", ("scene", "teapot", *out), match="teapot"),
         Case("scene-no-name", ("scene", *out), match="NAME"),
         Case("scene-no-output", ("scene", "cylinder-stretch"), match="--output"),
         Case("info-argument", ("info", "--yaml"), match="--yaml"),
         Case("command-unknown", ("teleport",), match="teleport"),
         Case("command-option-unknown", ("--colour",), match="--colour")])
    return cases


CASES = corpus()


# --- the workspace of valid inputs ----------------------------------------------------------------

@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pneu_ros.actuate.hardware import load_hardware_config, load_calibration
    from pneu_ros.design.scenes import make_scene, write_scene_surfaces
    from pneu_ros.mesh import cylinder_surface, write_surface

    import numpy as np

    root = tmp_path_factory.mktemp("corpus")
    scene = make_scene("cylinder-stretch", coarse=True)
    write_scene_surfaces(scene, root / "scene")
    for factor in (1000.0, 0.001):
        write_surface(root / "scene" / f"rest_x{factor:g}.obj", scene.rest_vertices * factor, scene.faces)
        write_surface(root / "scene" / f"target_x{factor:g}.obj", scene.targets[0] * factor, scene.faces)
    (root / "index_out_of_range.txt").write_text(f"0 1 {len(scene.rest_vertices)}\n")
    for name, factor in (("", 1.0), ("_x1000", 1000.0)):
        v, f = cylinder_surface(0.010, 0.040, 0.004)
        write_surface(root / f"body{name}.obj", v * factor, f)
        v, f = cylinder_surface(0.005, 0.025, 0.004)
        write_surface(root / f"chamber{name}.obj", v * factor, f)
    write_synthetic_bundle(root / "bundle", synthetic_design())
    (root / "sequence.yaml").write_text("steps: [{target: inflate}, {target: rest}]\n")
    (root / "unknown_target.yaml").write_text("steps: [{target: deflate}]\n")
    curve = model_inflation_curve(np.linspace(0.0, 0.5, 40), load_hardware_config().chamber.curve(),
                                     load_calibration())
    write_inflation_csv(root / "curve.csv", curve)
    (root / "a_file.txt").write_text("a file, not a directory\n")
    (root / "empty_dir").mkdir()
    return root


class WorkStarted(BaseException):
    """A command got past its input checks into its real work (not caught by ``except Exception``)."""


# The entry points of each command's real work: reaching one means the bad input was not refused
# up front. (pneu valves has none: its bad cases use a port that does not exist.)
GUARDED = ("pneu_ros.design.pipeline:run_design_pipeline", "pneu_ros.design.chambers:build_chamber_layout",
           "pneu_ros.design.design_mesh:run_frame_stage", "pneu_ros.fem:solve_equilibrium",
           "pneu_ros.fabricate.bundle:fabricate", "pneu_ros.actuate.calibration:fit_calibration",
           "pneu_ros.nodes.bag_nodes:record_topics", "pneu_ros.nodes.bag_nodes:play_messages",
           "pneu_ros.graph:GraphProcesses", "pneu_ros.actuate.simulator:FirmwareSimulator",
           "pneu_ros.actuate.simulator:build_firmware", "pneu_ros.cli.demo:write_scene_files")


@pytest.fixture
def guarded(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    for entry in GUARDED:
        module, name = entry.split(":")

        def refuse(*_args: object, _entry: str = entry, **_kwargs: object) -> None:
            raise WorkStarted(_entry)
        monkeypatch.setattr(importlib.import_module(module), name, refuse)


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_mtime_ns, p.stat().st_size)
            for p in root.rglob("*") if p.is_file() and "cases" not in p.relative_to(root).parts}


def make_case_files(case: Case, case_dir: Path, workspace: Path) -> None:
    """The bad files and directories of ``case``, in ``case_dir``."""
    for relative, kind, role in case.files:
        if role.endswith("-dir"):
            make_bad_directory(case_dir / relative, kind, role, workspace)
        else:
            make_bad_file(case_dir / relative, kind, role)


def _entries(directory: Path) -> set[str]:
    return {str(p.relative_to(directory)) for p in directory.rglob("*")}


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_is_refused_in_one_line_before_any_work(case: Case, workspace: Path, guarded: None,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    case_dir = workspace / "cases" / case.name
    case_dir.mkdir(parents=True)
    make_case_files(case, case_dir, workspace)
    made = _entries(case_dir)
    before = _snapshot(workspace)
    argv = [a.format(w=workspace, c=case_dir) for a in case.argv]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
        except WorkStarted as exc:
            pytest.fail(f"{argv}: got as far as {exc} (the input was not refused before any work)")
        gc.collect()  # a file left open warns when collected: here, not in a later case
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, (argv, captured.err)
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err and lines[0].startswith("pneu") and ": error: " in lines[0], lines
    assert case.match in lines[0], (case.match, lines[0])
    assert captured.out == "", captured.out
    assert not [str(w.message) for w in caught]
    # No output: nothing new in the case's directory (no staging copies either), nothing changed
    # among the valid inputs.
    assert _entries(case_dir) == made
    assert _snapshot(workspace) == before
    assert not list(workspace.glob(".*atom*")) and not list(Path("/proc/self").glob("pneu_out*"))


def test_the_corpus_covers_every_subcommand() -> None:
    from pneu_ros.cli.main import SUBCOMMANDS

    assert len(CASES) >= 100 and len({c.name for c in CASES}) == len(CASES)
    commands = {c.argv[0] for c in CASES}
    assert set(SUBCOMMANDS) <= commands, set(SUBCOMMANDS) - commands


# --- end to end: the installed command, as a user runs it ----------------------------------------

SUBPROCESS_CASES = ("design-rest-not-utf8", "simulate-E-nan", "valves-settle-negative", "calibrate-csv-not-utf8",
                    "fabricate-bundle-dir-key-file-wrong-format", "bag-info-bag-dir-key-file-garbage",
                    "demo-output-under-a-file", "frame-chambers-dir-key-file-garbage")


@pytest.mark.parametrize("name", SUBPROCESS_CASES)
def test_the_installed_command_prints_one_line_and_no_warning(name: str, workspace: Path) -> None:
    case = next(c for c in CASES if c.name == name)
    case_dir = workspace / "subprocess" / case.name
    case_dir.mkdir(parents=True)
    make_case_files(case, case_dir, workspace)
    made = _entries(case_dir)
    pneu = Path(sys.executable).parent / "pneu"
    env = {**os.environ, "PYTHONWARNINGS": "default"}  # show every warning, once
    result = subprocess.run([str(pneu), *[a.format(w=workspace, c=case_dir) for a in case.argv]], env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and case.match in lines[0] and "Warning" not in result.stderr, result.stderr
    assert result.stdout == "" and _entries(case_dir) == made
