"""The package itself: metadata, configuration handling, atomic output and the CLI shell."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from pneu_ros.atomic import atomic_directory, atomic_path, write_text_atomic
from pneu_ros.config import apply_overrides, build_params, check_ranges, load_yaml
from pneu_ros.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


@pytest.mark.parametrize("package_xml", ["package.xml", "msg_defs/package.xml"])
def test_package_xml_parses_with_catkin_pkg(package_xml):
    from catkin_pkg.package import parse_package

    package = parse_package(ROOT / package_xml)
    assert package.package_format == 3
    assert package.name in ("pneu_ros", "pneu_msgs")
    package.validate()


def test_interfaces_import_from_the_venv():
    from pneu_msgs.action import Design as DesignAction
    from pneu_msgs.msg import ChamberPressures, Design, PoseTarget, ValveCommand, ValveState
    from pneu_msgs.srv import GetVolumeCurves, Simulate

    assert ValveCommand.INFLATE == 1 and ValveCommand.EXHAUST == 2
    assert hasattr(DesignAction, "Feedback") and hasattr(Simulate, "Request")
    for cls in (ChamberPressures, Design, PoseTarget, ValveState, GetVolumeCurves.Response):
        assert cls() is not None


def test_console_scripts_are_installed():
    for name in ("pneu", "design_node", "simulation_node", "pose_sequencer_node", "valve_driver_node"):
        assert (BIN / name).exists(), name
    out = subprocess.run([BIN / "pneu", "--help"], capture_output=True, text=True, check=True).stdout
    assert "millimetres" in out and "gauge" in out


def test_core_library_never_imports_rclpy():
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "pneu_ros").rglob("*.py")
                 if "nodes" not in p.parts and ("import rclpy" in p.read_text() or "from rclpy" in p.read_text())]
    assert offenders == []


@dataclasses.dataclass(frozen=True)
class _Params:
    length: float = 6e-3
    count: int = 3
    name: str = "linear"
    flag: bool = False


def test_build_params_is_strict():
    assert build_params(_Params, {"length": 5, "flag": True}, "frame") == _Params(length=5.0, flag=True)
    with pytest.raises(InputError, match="config section 'frame': unknown key"):
        build_params(_Params, {"lenght": 1.0}, "frame")
    with pytest.raises(InputError, match="config key frame.length: expected float, got '6mm'"):
        build_params(_Params, {"length": "6mm"}, "frame")
    with pytest.raises(InputError, match="config key frame.flag: expected bool"):
        build_params(_Params, {"flag": 1}, "frame")


def test_design_config_is_one_typed_tree_whose_file_equals_the_defaults():
    from pneu_ros.config import design_config, load_design_config

    tree = design_config()
    for field in dataclasses.fields(tree):
        section = getattr(tree, field.name)
        expected = type(section)()
        if field.name == "optimize":  # the file bounds pressures by the rig's supply; the library does not
            expected = dataclasses.replace(expected, max_pressure=section.max_pressure)
        assert section == expected, field.name
    assert design_config({}) == dataclasses.replace(tree, optimize=type(tree.optimize)())
    with pytest.raises(InputError, match="unknown section.s. optimise; known: fem, surface"):
        design_config({**load_design_config(), "optimise": {}})
    with pytest.raises(InputError, match="chambers.wall_thickness: must be > 0"):
        design_config({"chambers": {"wall_thickness": 0.0}})


@pytest.mark.parametrize("field, value, rule", [("length", 0.0, "> 0"), ("length", float("nan"), "> 0"),
                                               ("count", 0, ">= 1"), ("margin", -1e-9, ">= 0")])
def test_check_ranges_names_the_field(field, value, rule):
    @dataclasses.dataclass(frozen=True)
    class Params:
        length: float = 1.0
        count: int = 1
        margin: float = 0.0

    params = Params(**{field: value})
    with pytest.raises(InputError, match=rf"^stage\.{field}: must be {rule}, got "):
        check_ranges(params, "stage", positive=("length",), at_least_one=("count",), non_negative=("margin",))
    check_ranges(Params(), "stage", positive=("length",), at_least_one=("count",), non_negative=("margin",))


def test_overrides_and_yaml_errors(tmp_path):
    data = {"frame": {"edge_length": 6e-3}}
    assert apply_overrides(data, ["frame.edge_length=8e-3"])["frame"]["edge_length"] == 8e-3
    assert data["frame"]["edge_length"] == 6e-3  # not mutated
    with pytest.raises(InputError, match="unknown key 'frame.radius'"):
        apply_overrides(data, ["frame.radius=1"])
    with pytest.raises(InputError, match="expected key=value"):
        apply_overrides(data, ["frame.edge_length"])
    with pytest.raises(InputError, match=r"--set 'frame.edge_length=6mm': frame.edge_length is a number, got '6mm'"):
        apply_overrides(data, ["frame.edge_length=6mm"])
    with pytest.raises(InputError, match="is true or false"):
        apply_overrides({"fabricate": {"simulate": True}}, ["fabricate.simulate=1"])
    overridden = apply_overrides({"fabricate": {"simulate": True}}, ["fabricate.simulate=false"])
    assert overridden["fabricate"]["simulate"] is False
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(InputError, match="bad.yaml: not valid YAML"):
        load_yaml(bad)
    with pytest.raises(InputError, match="nope.yaml: cannot read"):
        load_yaml(tmp_path / "nope.yaml")


def test_atomic_outputs_leave_nothing_on_failure(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    write_text_atomic(target, "whole")
    assert target.read_text() == "whole"
    bundle = tmp_path / "bundle"
    with atomic_directory(bundle) as staging:
        (staging / "a.json").write_text("{}")
    with pytest.raises(RuntimeError):
        with atomic_directory(bundle) as staging:
            (staging / "b.json").write_text("{}")
            raise RuntimeError("boom")
    assert sorted(p.name for p in bundle.iterdir()) == ["a.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bundle", "out.txt"]


def test_atomic_directory_repairs_what_a_killed_run_left(tmp_path):
    import subprocess
    import sys

    bundle = tmp_path / "bundle"
    # Killed between its two renames: the result sits in .bundle.old and bundle is gone.
    old = tmp_path / ".bundle.old"
    old.mkdir()
    (old / "a.json").write_text("{}")
    # Killed while staging: a staging directory of a process that no longer exists.
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f".bundle.atom-{int(dead.stdout)}-x1y2"
    stale.mkdir()
    (stale / "half.json").write_text("{")
    with atomic_directory(bundle) as staging:
        assert (staging / "a.json").read_text() == "{}"  # the recovered result was the starting point
        (staging / "b.json").write_text("{}")
    assert sorted(p.name for p in bundle.iterdir()) == ["a.json", "b.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bundle"]
    # Killed after both renames: a leftover .bundle.old beside the result is removed.
    old.mkdir()
    with atomic_directory(bundle):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bundle"]


def test_atomic_outputs_get_the_usual_modes(tmp_path):
    from pneu_ros.atomic import DIRECTORY_MODE, FILE_MODE

    write_text_atomic(tmp_path / "out.txt", "x")
    with atomic_directory(tmp_path / "bundle") as staging:
        (staging / "a.json").write_text("{}")
    assert (tmp_path / "out.txt").stat().st_mode & 0o777 == FILE_MODE
    assert (tmp_path / "bundle").stat().st_mode & 0o777 == DIRECTORY_MODE
    assert FILE_MODE & 0o044  # readable by others under any usual umask (022, 002)


def test_install_requires_covers_every_third_party_import() -> None:
    """setup.py's install_requires names the distribution of every library pneu_ros imports
    (ROS 2 packages excepted: a ROS install provides them)."""
    import ast
    import importlib.metadata
    import re
    import runpy
    import sys
    from pathlib import Path
    from unittest import mock

    root = Path(__file__).resolve().parent.parent
    with mock.patch("setuptools.setup") as setup:
        runpy.run_path(str(root / "setup.py"))
    declared = {re.sub(r"[-_.]+", "-", name).lower() for name in setup.call_args.kwargs["install_requires"]}
    ros = {"rclpy", "std_msgs", "std_srvs", "shape_msgs", "geometry_msgs", "diagnostic_msgs", "lifecycle_msgs",
           "action_msgs", "builtin_interfaces", "pneu_msgs", "launch", "launch_ros", "ament_index_python",
           "rosidl_runtime_py", "rcl_interfaces", "visualization_msgs", "sensor_msgs", "rosgraph_msgs"}
    modules = set()
    for path in (root / "pneu_ros").rglob("*.py"):
        tree = ast.parse(path.read_text())
        # Imports under `if TYPE_CHECKING:` are for the type checker only (typeshed, stubs): not run.
        type_checking_only = {id(inner) for node in ast.walk(tree) if isinstance(node, ast.If)
                              and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"
                              for statement in node.body for inner in ast.walk(statement)}
        for node in ast.walk(tree):
            if id(node) in type_checking_only:
                continue
            if isinstance(node, ast.Import):
                modules |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules.add(node.module.split(".")[0])
    third_party = modules - set(sys.stdlib_module_names) - ros - {"pneu_ros", "__future__"}
    providers = importlib.metadata.packages_distributions()
    missing = {}
    for module in sorted(third_party):
        distributions = {re.sub(r"[-_.]+", "-", d).lower() for d in providers.get(module, [module])}
        if not distributions & declared:
            missing[module] = sorted(distributions)
    assert not missing, f"imported but not in install_requires: {missing}"


def test_package_xml_declares_every_ros_package_and_library_the_code_imports() -> None:
    """package.xml names every ROS 2 package that pneu_ros/ and the launch file import, and a
    rosdep key for every library of install_requires (issue 19.6)."""
    import ast
    import re
    import runpy
    from unittest import mock

    from catkin_pkg.package import parse_package

    package = parse_package(ROOT / "package.xml")
    declared = {d.name for d in package.build_depends + package.exec_depends}
    imported = set()
    for path in [*(ROOT / "pneu_ros").rglob("*.py"), *(ROOT / "launch").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split(".")[0])
    # A ROS package is one that a ros-* wheel (or the msg_defs build) provides.
    import importlib.metadata

    providers = importlib.metadata.packages_distributions()
    ros_packages = {module for module in imported
                    if any(d.lower().startswith("ros-") for d in providers.get(module, []))
                    or module in {"pneu_msgs", "launch", "launch_ros"}}
    assert {"rclpy", "launch_ros", "lifecycle_msgs"} <= ros_packages  # the scan finds them at all
    assert not ros_packages - declared, f"imported, not in package.xml: {sorted(ros_packages - declared)}"
    with mock.patch("setuptools.setup") as setup:
        runpy.run_path(str(ROOT / "setup.py"))
    aliases = {"pyyaml": "yaml", "pyserial": "serial"}
    missing = []
    for name in setup.call_args.kwargs["install_requires"]:
        key = aliases.get(name.lower(), re.sub(r"[_.]+", "-", name).lower())
        if not {f"python3-{key}", f"python3-{key}-pip"} & declared:
            missing.append(name)
    assert not missing, f"install_requires without a rosdep key in package.xml: {missing}"
