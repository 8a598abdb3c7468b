"""``kill -9`` of ``pneu design`` at every stage boundary and inside its rename, and of ``pneu fabricate``
before and inside its rename (issue 21.7b).

Each killed run is a child ``python -c KILLER``: it wraps one production function so that the process
sends itself SIGKILL right at the boundary, then runs :func:`pneu_ros.cli.main.main`; no hook exists in
production code. After the kill, the output directory must be absent (a first design), exactly the
previous complete bundle (in place, or moved aside to ``.NAME.old`` by a kill between the two renames,
and then readable once repaired), or (killed after both renames) the new complete bundle; a normal
re-run of the same command must then exit 0 and leave a complete bundle with no ``.NAME.atom-*``
staging directory or ``.NAME.old`` copy beside it.

Speed: the first design, killed after its chambers and after its frame stage, ends as the previous
bundle of every other case, which gets a copy; the re-runs are in-process (no second import of the
package); linear tets on top of the fast-design overrides make the optimize stage 2.5 times shorter.
These runs test the renames, not the design.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from fast_design import FAST_DESIGN_OVERRIDES

from pneu_ros.atomic import recover_directory
from pneu_ros.cli.main import main
from pneu_ros.design.pipeline import PIPELINE_JSON, STAGES
from pneu_ros.design.scenes import make_scene, write_scene_surfaces
from pneu_ros.fabricate.bundle import FABRICATION_DIR, load_fabrication_input

DESIGN_SETTINGS = [*FAST_DESIGN_OVERRIDES, "fem.element=linear"]
FABRICATE_OPTIONS = ["--quiet", "--no-simulate", "--no-pictures"]

# The child: argv[1] is JSON {"point": kill point, "directory": the directory whose rename is watched,
# "argv": the pneu arguments}. It exits only by SIGKILL at the kill point, or normally when the point is
# never reached (which the test reports as a failure).
KILLER = r'''
import json
import os
import signal
import sys
from pathlib import Path

spec = json.loads(sys.argv[1])
point = spec["point"]
watched = Path(spec["directory"]).absolute()


def die():
    sys.stdout.flush()
    sys.stderr.flush()
    os.kill(os.getpid(), signal.SIGKILL)


def kill_after(owner, name):
    original = getattr(owner, name)

    def wrapper(*args, **kwargs):
        result = original(*args, **kwargs)
        die()
        return result

    setattr(owner, name, wrapper)


if point == "chambers-saved":
    from pneu_ros.design.chambers import ChamberLayout
    kill_after(ChamberLayout, "save")
elif point == "frame-saved":
    from pneu_ros.design.design_mesh import DesignMesh
    kill_after(DesignMesh, "save")  # the frame stage's last write (frame.obj comes before it)
elif point == "optimize-finished":
    import pneu_ros.optimize
    kill_after(pneu_ros.optimize, "write_design_bundle")  # the pipeline imports it when it runs
else:
    import pneu_ros.atomic

    moved_aside = []

    def replace(src, dst):
        # Only the renames of the watched directory count; write_text_atomic's file renames pass.
        source, destination = Path(src).absolute(), Path(dst).absolute()
        if point == "before-rename" and watched in (source, destination):
            die()
        if point == "between-renames" and destination == watched and moved_aside:
            die()
        os.replace(src, dst)
        if source == watched:
            moved_aside.append(destination)
        if point == "after-renames" and destination == watched and moved_aside:
            die()

    class RenameWatchingOs:
        """pneu_ros.atomic's `os`: the real module with `replace` watched; nothing else is affected."""

        def __getattr__(self, name):
            return replace if name == "replace" else getattr(os, name)

    pneu_ros.atomic.os = RenameWatchingOs()

from pneu_ros.cli.main import main

main(spec["argv"])
'''


@dataclasses.dataclass(frozen=True)
class Case:
    """One killed run: which command, where it dies, what it starts from and what it must leave."""

    command: str  # "design" or "fabricate"
    point: str  # a kill point of KILLER
    start: str  # the fixture of the previous bundle: "baseline", or "fabricated" (with its fabrication/)
    settings: tuple[str, ...]  # --set items added to the baseline's, to make a stage run anew
    left: str  # after the kill: "previous" (in place), "moved-aside" (only .NAME.old) or "new"


# Over the previous bundle. The stage boundaries of chambers and frame are in the first design (below).
CASES = [
    Case("design", "optimize-finished", "baseline", ("optimize.alpha=0.002",), "previous"),
    Case("design", "before-rename", "baseline", (), "previous"),
    Case("design", "between-renames", "baseline", (), "moved-aside"),
    Case("design", "after-renames", "baseline", (), "new"),
    Case("fabricate", "before-rename", "fabricated", (), "previous"),
    Case("fabricate", "between-renames", "fabricated", (), "moved-aside"),
]


def listing(directory: Path) -> dict[str, str]:
    """Every entry under ``directory``: relative path -> SHA-256 of a file's bytes, or ``"directory"``."""
    entries = {}
    for path in sorted(directory.rglob("*")):
        key = path.relative_to(directory).as_posix()
        entries[key] = "directory" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()
    return entries


def leftovers(directory: Path) -> list[str]:
    """Entries beside ``directory`` that atomic_directory makes: ``.NAME.atom-*`` and ``.NAME.old``."""
    return sorted(p.name for p in directory.parent.iterdir() if p.name.startswith(f".{directory.name}."))


def assert_complete_design(bundle: Path) -> None:
    """A bundle with every stage, readable as `pneu fabricate` reads it, and no hidden temporary entry."""
    for name in ("design.json", "design_mesh.vtu", "simulation.npz", "chambers/layout.npz", "frame/frame.obj",
                 "frame/design_mesh.npz"):
        assert (bundle / name).is_file(), name
    assert set(json.loads((bundle / PIPELINE_JSON).read_text())["stages"]) == set(STAGES)
    design, _ = load_fabrication_input(bundle, need_targets=False)
    assert design.chamber_names == tuple(json.loads((bundle / "design.json").read_text())["chamber_names"])
    assert not list(bundle.rglob(".*")), list(bundle.rglob(".*"))


def assert_complete_fabrication(output: Path) -> None:
    for name in ("fabrication.json", "report.md", "object.3mf"):
        assert (output / name).is_file(), name
    assert list((output / "parts").glob("*.stl"))
    assert not list(output.rglob(".*")), list(output.rglob(".*"))


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    rest, (target,) = write_scene_surfaces(make_scene("cylinder-stretch", coarse=True),
                                           tmp_path_factory.mktemp("scene"))
    return rest, target


def design_argv(scene: tuple[Path, Path], bundle: Path, settings: tuple[str, ...] = ()) -> list[str]:
    rest, target = scene
    sets = [item for setting in [*DESIGN_SETTINGS, *settings] for item in ("--set", setting)]
    return ["design", str(rest), str(target), "-o", str(bundle), "--quiet", *sets]


@dataclasses.dataclass(frozen=True)
class KilledFirstRun:
    """What a killed first design left: the process's end, and beside the (absent) bundle."""

    returncode: int
    stderr: str
    bundle_exists: bool
    staging_names: list[str]
    staging: dict[str, str]  # listing of the one staging directory left, if one was


@pytest.fixture(scope="module")
def first_design(scene: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory
                 ) -> tuple[Path, list[KilledFirstRun]]:
    """A first design killed after its chambers stage, run again and killed after its frame stage, then
    run again to the end. That bundle is every other case's previous bundle, so these two kills cost no
    design of their own."""
    bundle = tmp_path_factory.mktemp("first") / "design"
    runs = []
    for point in ("chambers-saved", "frame-saved"):
        killed = run_killed(point, bundle, design_argv(scene, bundle), bundle.parent)
        names = [name for name in leftovers(bundle) if name.startswith(f".{bundle.name}.atom-")]
        runs.append(KilledFirstRun(killed.returncode, killed.stderr[-3000:], bundle.exists(), names,
                                   listing(bundle.parent / names[0]) if len(names) == 1 else {}))
    assert main(design_argv(scene, bundle)) == 0
    return bundle, runs


@pytest.fixture(scope="module")
def baseline(first_design: tuple[Path, list[KilledFirstRun]]) -> Path:
    return first_design[0]


@pytest.fixture(scope="module")
def fabricated(baseline: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    bundle = tmp_path_factory.mktemp("fabricated") / "design"
    shutil.copytree(baseline, bundle)
    assert main(["fabricate", str(bundle), *FABRICATE_OPTIONS]) == 0
    assert_complete_fabrication(bundle / FABRICATION_DIR)
    return bundle


def run_killed(point: str, watched: Path, argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    spec = json.dumps({"point": point, "directory": str(watched), "argv": argv})
    return subprocess.run([sys.executable, "-c", KILLER, spec], capture_output=True, text=True, timeout=600,
                          cwd=cwd)


@pytest.mark.parametrize("case", CASES, ids=[f"{c.command}-{c.point}" for c in CASES])
def test_kill_leaves_the_previous_or_the_new_bundle_and_a_rerun_completes(
        case: Case, scene: tuple[Path, Path], request: pytest.FixtureRequest, tmp_path: Path) -> None:
    bundle = tmp_path / "run" / "design"
    shutil.copytree(request.getfixturevalue(case.start), bundle)  # the fabrication is made only when needed
    if case.command == "design":
        argv, watched = design_argv(scene, bundle, case.settings), bundle
    else:
        argv, watched = ["fabricate", str(bundle), *FABRICATE_OPTIONS], bundle / FABRICATION_DIR
    previous = listing(watched)
    design_files = {key: value for key, value in listing(bundle).items() if key.split("/")[0] != FABRICATION_DIR}

    killed = run_killed(case.point, watched, argv, tmp_path)
    assert killed.returncode == -signal.SIGKILL, (killed.returncode, killed.stderr[-3000:])

    old = watched.with_name(f".{watched.name}.old")
    staging = [name for name in leftovers(watched) if name.startswith(f".{watched.name}.atom-")]
    if case.left == "previous":
        assert listing(watched) == previous and not old.exists()
    elif case.left == "moved-aside":
        assert not watched.exists() and listing(old) == previous
        # On a copy, so that the re-run below meets the state the kill left.
        repaired = tmp_path / "repaired" / watched.parent.name / watched.name
        shutil.copytree(watched.parent, repaired.parent)
        if case.command == "design":
            # A reader (here `pneu fabricate`'s) moves the bundle back before reading it.
            load_fabrication_input(repaired, need_targets=False)
            assert listing(repaired) == previous and leftovers(repaired) == []
            assert_complete_design(repaired)
        else:
            recover_directory(repaired)
            assert listing(repaired) == previous and leftovers(repaired) == []
            assert_complete_fabrication(repaired)
    else:
        assert case.left == "new"
        after_kill = listing(watched)
        assert after_kill != previous and old.exists()
        assert_complete_design(watched)
    # Killed before the staging directory was renamed, it is still there (the re-run removes it).
    assert len(staging) == (0 if case.left == "new" else 1), leftovers(watched)

    assert main(argv) == 0
    assert leftovers(watched) == []
    if case.command == "design":
        assert_complete_design(bundle)
        if case.settings == ():
            # Same inputs: every stage is found finished in the recovered or previous bundle.
            stages = json.loads((bundle / PIPELINE_JSON).read_text())["stages"]
            assert all(stages[stage].get("resumed") for stage in STAGES), stages
        if case.left == "new":
            # Every stage resumes from what the killed run renamed into place: nothing is written anew.
            assert listing(bundle) == after_kill
    else:
        assert_complete_fabrication(watched)
        assert listing(watched).keys() == previous.keys()
        # The design the fabrication was made from is untouched by the kill and by the re-run.
        assert {key: value for key, value in listing(bundle).items()
                if key.split("/")[0] != FABRICATION_DIR} == design_files


def test_first_design_killed_after_each_stage_leaves_no_bundle_and_a_rerun_completes(
        first_design: tuple[Path, list[KilledFirstRun]]) -> None:
    bundle, (after_chambers, after_frame) = first_design
    for run in (after_chambers, after_frame):
        assert run.returncode == -signal.SIGKILL, (run.returncode, run.stderr)
        assert not run.bundle_exists and len(run.staging_names) == 1, run.staging_names
    # Each staging directory shows where its run died: after the chambers stage was saved, before the
    # frame stage; after the frame stage was saved, before the optimization's bundle.
    assert "chambers/layout.npz" in after_chambers.staging and "frame" not in after_chambers.staging
    assert "frame/frame.obj" in after_frame.staging and "frame/design_mesh.npz" in after_frame.staging
    assert "design.json" not in after_frame.staging
    # The second run removed the first one's staging directory (its process was gone).
    assert after_frame.staging_names != after_chambers.staging_names
    assert leftovers(bundle) == []
    assert_complete_design(bundle)


def test_a_redesign_after_a_killed_fabricate_carries_none_of_the_old_fabrication(
        scene: tuple[Path, Path], fabricated: Path, tmp_path: Path) -> None:
    """A fabricate killed between its renames leaves the old print files in .fabrication.old: a
    redesign with other inputs must not copy them (or the dead staging copy) into the new bundle."""
    bundle = tmp_path / "run" / "design"
    shutil.copytree(fabricated, bundle)
    watched = bundle / FABRICATION_DIR
    killed = run_killed("between-renames", watched, ["fabricate", str(bundle), *FABRICATE_OPTIONS], tmp_path)
    assert killed.returncode == -signal.SIGKILL, (killed.returncode, killed.stderr[-3000:])
    assert leftovers(watched), "the kill left nothing to carry over: the test would prove nothing"
    assert main(design_argv(scene, bundle, ("optimize.alpha=0.002",))) == 0
    assert_complete_design(bundle)  # no hidden entry at any depth
    assert not watched.exists() and leftovers(watched) == []
