"""Installs the pneu_ros Python package, its node executables and the `pneu` tool.

On a full ROS 2 install, `colcon build --base-paths . msg_defs` builds this package and the
pneu_msgs interface package; `ros2 run pneu_ros <node>` then finds the console scripts in
lib/pneu_ros (see setup.cfg). Here, `make` installs it into .venv in editable mode.
"""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "pneu_ros"
HERE = Path(__file__).resolve().parent


def files_under(folder: str, skip: tuple[str, ...] = ()) -> list[str]:
    """The files under ``folder``, relative to this directory; ``skip`` names subfolders to leave out."""
    return sorted(str(p.relative_to(HERE)) for p in (HERE / folder).rglob("*")
                  if p.is_file() and not any(part in skip for part in p.relative_to(HERE / folder).parts))


def data_files_under(folder: str, skip: tuple[str, ...] = ()) -> list[tuple[str, list[str]]]:
    """``data_files`` entries that install ``folder`` as share/pneu_ros/<folder>, subfolders kept."""
    by_dir: dict[str, list[str]] = {}
    for file in files_under(folder, skip):
        by_dir.setdefault(str(Path(f"share/{PACKAGE}") / Path(file).parent), []).append(file)
    return sorted(by_dir.items())


NODES = ("design_node", "simulation_node", "pose_sequencer_node", "valve_driver_node")

# Not install requirements: the ROS 2 wheels (a ROS install provides them, and pip must not
# replace them there), the build-time interface generators, the test runner and its helpers,
# the linters, and the benchmark-only peer FEM.
NOT_INSTALL_REQUIREMENTS = ("ros-", "pytest", "catkin-pkg", "scikit-fem", "ruff", "mypy", "types-")


def install_requirements() -> list[str]:
    """The runtime libraries of requirements.txt, by name (the exact pins live in constraints.txt)."""
    names = []
    for line in (HERE / "requirements.txt").read_text().splitlines():
        requirement = line.split("#", 1)[0].strip()
        if requirement and not requirement.startswith(NOT_INSTALL_REQUIREMENTS):
            names.append(requirement.split("==", 1)[0])
    return names


setup(
    name=PACKAGE,
    version="0.1.0",
    description="Design, fabrication and ROS 2 actuation of soft pneumatic objects",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    python_requires=">=3.10",
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *data_files_under("config"),
        *data_files_under("launch"),
        # The firmware's sources (not its build): `pneu firmware build` and the protocol table
        # read them from here in an install.
        *data_files_under("firmware", skip=("build",)),
    ],
    install_requires=install_requirements(),
    zip_safe=True,
    maintainer="pneu_ros maintainers",
    maintainer_email="maintainers@pneu-ros.org",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [f"{node} = {PACKAGE}.nodes.{node}:main" for node in NODES]
        + ["pneu = pneu_ros.cli.main:main"],
    },
)
