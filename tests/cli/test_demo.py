"""`pneu demo`, the main job, end to end: scene, design, fabrication, the graph against the
firmware in simavr, a bag, pose pictures. A coarse frame and one optimizer iteration keep it
short; the design's quality is tested elsewhere."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from pneu_ros.actuate.simulator import interlock_violations, read_pin_log
from pneu_ros.bags import deserialize, read_bag
from ros_domains import worker_domains
from fast_design import FAST_DESIGN_OVERRIDES as FAST


def test_demo_designs_fabricates_drives_records_and_draws(tmp_path):
    out = tmp_path / "demo"
    args = [str(Path(sys.executable).parent / "pneu"), "demo", "--scene", "cylinder-stretch", "--hold", "0.6",
            "-o", str(out), "--ros-domain", str(worker_domains()[-1])]
    for override in FAST:
        args += ["--set", override]
    run = subprocess.run(args, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "Where everything is:" in run.stdout
    assert "design: optimize iteration 1: objective " in run.stdout  # progress without a terminal

    for path in ("scene/rest.obj", "scene/target_stretch.obj", "design/design.json", "design/error_heatmap.png",
                 "fabrication/report.md", "sequence.yaml", "run_bag/metadata.yaml", "valve_pins.csv"):
        assert (out / path).exists(), path
    assert list((out / "fabrication" / "parts").glob("*.stl")) and (out / "fabrication" / "object.3mf").exists()

    commands = [deserialize(m) for m in read_bag(out / "run_bag", ["/pneu/valve_commands"])]
    assert [c.target_index for c in commands] == [0, -1]  # the target, then back to rest
    assert len(list(read_bag(out / "run_bag", ["/pneu/design"]))) == 1
    surfaces = [deserialize(m) for m in read_bag(out / "run_bag", ["/pneu/predicted_surface"])]
    assert surfaces and not any(surfaces[-1].chamber_pressures)  # the last pose, rest, was predicted
    events = read_pin_log(out / "valve_pins.csv")
    assert any(e.pin == "c0_inflate" and e.value == 1 for e in events)
    assert interlock_violations(events, n_chambers=1) == []
    assert sorted(p.name for p in (out / "poses").glob("*.png")) == ["pose_00.png", "pose_01.png"]



def test_demo_bad_scene_is_one_line_exit_2(tmp_path):
    run = subprocess.run([str(Path(sys.executable).parent / "pneu"), "demo", "--scene", "teapot", "-o",
                          str(tmp_path / "d")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "--scene" in run.stderr
    assert not (tmp_path / "d").exists()
