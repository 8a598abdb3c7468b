"""design_node and simulation_node as real processes, on a real (coarse) design bundle.

The bundle comes from the real pipeline on a scene made by code, with a coarse frame and one
optimizer iteration: these tests check the nodes' plumbing, not the optimum.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker

from pneu_msgs.action import Design as DesignAction
from pneu_msgs.msg import ChamberPressures, Design, PredictedSurface, ValveCommand
from pneu_msgs.srv import GetVolumeCurves, Simulate
from pneu_ros.fem.pneumatic import chamber_volume
from pneu_ros.nodes import qos, topics
from pneu_ros.optimize.bundle import load_design_bundle
from pneu_ros.optimize.distance_colours import NO_TARGET_COLOUR, surface_marker_arrays

from conftest import FAST


def _send_goal(ros, node, goal, feedback):
    client = ActionClient(node, DesignAction, "/design_node/design")
    ros.discover(client.server_is_ready, "action /design_node/design", timeout=30)  # the goal is a service call
    future = client.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback))
    assert ros.spin_until(future.done, timeout=30)
    handle = future.result()
    assert handle.accepted
    return handle


def test_design_action_gives_feedback_and_late_joiners_get_the_design(ros, scene_files, tmp_path):
    proc = ros.start("design_node")
    node = ros.node("design_client")
    out = tmp_path / "designed"
    feedback: list = []
    goal = DesignAction.Goal(rest_mesh=str(scene_files[0]), target_meshes=[str(scene_files[1])], units="mm",
                             overrides=FAST, output_dir=str(out))
    handle = _send_goal(ros, node, goal, feedback)
    result_future = handle.get_result_async()
    assert ros.spin_until(result_future.done, timeout=400), ros.log_of(proc)
    result = result_future.result()
    assert result.status == GoalStatus.STATUS_SUCCEEDED, result.result.message
    assert result.result.success and result.result.bundle_path == str(out.resolve())
    stages = [f.stage for f in feedback]
    assert [s for i, s in enumerate(stages) if s not in stages[:i]] == ["chambers", "frame", "optimize"]
    optimize = [f for f in feedback if f.stage == "optimize" and f.iteration > 0]
    assert optimize and all(np.isfinite(f.objective) and 0 < f.hausdorff < 1 for f in optimize)

    # A subscriber that joins after the design was published still gets it (transient local).
    design = json.loads((out / "design.json").read_text())
    received: list[Design] = []
    late = ros.node("late_joiner")
    late.create_subscription(Design, topics.DESIGN, received.append, qos.LATCHED)
    assert ros.spin_until(lambda: bool(received), timeout=15)
    msg = received[-1]
    assert msg.bundle_path == str(out.resolve())
    assert list(msg.chamber_names) == design["chamber_names"]
    assert list(msg.target_names) == design["target_names"]
    assert np.allclose(msg.pressures, np.ravel(design["pressures"]))
    assert msg.header.frame_id == topics.OBJECT_FRAME
    assert ros.stop(proc) == 0


def test_design_action_cancel_and_bad_input_leave_no_bundle(ros, scene_files, tmp_path):
    proc = ros.start("design_node")
    node = ros.node("design_client")
    out = tmp_path / "cancelled"
    feedback: list = []
    goal = DesignAction.Goal(rest_mesh=str(scene_files[0]), target_meshes=[str(scene_files[1])],
                             overrides=FAST, output_dir=str(out))
    handle = _send_goal(ros, node, goal, feedback)
    assert ros.spin_until(lambda: bool(feedback), timeout=60), ros.log_of(proc)
    cancel = handle.cancel_goal_async()
    assert ros.spin_until(cancel.done, timeout=10)
    result_future = handle.get_result_async()
    assert ros.spin_until(result_future.done, timeout=120), ros.log_of(proc)
    assert result_future.result().status == GoalStatus.STATUS_CANCELED
    assert not out.exists()

    bad = DesignAction.Goal(rest_mesh=str(tmp_path / "missing.obj"), target_meshes=[str(scene_files[1])],
                            output_dir=str(tmp_path / "bad"))
    handle = _send_goal(ros, node, bad, [])
    result_future = handle.get_result_async()
    assert ros.spin_until(result_future.done, timeout=30)
    result = result_future.result()
    assert result.status == GoalStatus.STATUS_ABORTED
    assert "missing.obj" in result.result.message and not (tmp_path / "bad").exists()
    assert proc.poll() is None, "a bad goal must not take the node down"


def _call(ros, node, srv_type, name, request, timeout=120):
    return ros.call(node.create_client(srv_type, name), request, timeout=timeout)


def test_simulation_node_serves_shapes_curves_and_predictions(ros, bundle_dir):
    bundle = load_design_bundle(bundle_dir)
    design = json.loads((bundle_dir / "design.json").read_text())
    proc = ros.start("simulation_node", parameters={"bundle_path": str(bundle_dir)})
    node = ros.node("simulation_client")

    pressures = list(bundle.pressures[0])
    answer = _call(ros, node, Simulate, "/simulation_node/simulate", Simulate.Request(pressures=pressures))
    assert answer.success, answer.message
    assert len(answer.mesh.vertices) == bundle.n_outer and len(answer.mesh.triangles) == len(bundle.outer_faces)
    rest_volumes = [chamber_volume(bundle.mesh.vertices, faces) for faces in bundle.chamber_faces]
    assert all(v > v0 for v, v0 in zip(answer.chamber_volumes, rest_volumes, strict=True))
    assert answer.nearest_target == 0
    # The same design simulated by the node and by the pipeline: the same Hausdorff, up to sampling.
    assert answer.mismatch == pytest.approx(design["table1"]["hausdorff"][0], rel=0.25, abs=2e-3)

    wrong = _call(ros, node, Simulate, "/simulation_node/simulate", Simulate.Request(pressures=[1.0] * 5))
    assert not wrong.success and "chamber" in wrong.message

    curves = _call(ros, node, GetVolumeCurves, "/simulation_node/get_volume_curves", GetVolumeCurves.Request(samples=5))
    assert curves.success and [c.chamber_name for c in curves.curves] == list(bundle.chamber_names)
    for curve in curves.curves:
        assert curve.pressures[0] == 0.0 and np.all(np.diff(curve.pressures) > 0)
        assert np.all(np.diff(curve.volumes) >= 0) and curve.volumes[-1] > curve.volumes[0]
        assert curve.volumes[0] == pytest.approx(rest_volumes[0], rel=1e-6)

    surfaces: list[PredictedSurface] = []
    node.create_subscription(PredictedSurface, topics.PREDICTED_SURFACE, surfaces.append, qos.STATE)
    publisher = node.create_publisher(ChamberPressures, topics.CHAMBER_PRESSURES, qos.COMMANDS)
    assert ros.spin_until(lambda: publisher.get_subscription_count() > 0)
    publisher.publish(ChamberPressures(chamber_names=list(bundle.chamber_names), pressures=pressures, target_index=0))
    assert ros.spin_until(lambda: bool(surfaces), timeout=60), ros.log_of(proc)
    surface = surfaces[-1]
    assert list(surface.chamber_pressures) == pressures and surface.converged
    assert surface.nearest_target == 0 and surface.mismatch == pytest.approx(answer.mismatch)
    assert surface.header.frame_id == topics.OBJECT_FRAME
    assert ros.stop(proc) == 0


def test_simulation_node_publishes_the_surface_as_a_marker_coloured_by_distance_to_the_target(ros, bundle_dir):
    """The Marker beside each PredictedSurface: a triangle list of the same surface, in the
    ``frame_id`` parameter's frame with the same stamp, coloured by distance to the commanded target."""
    bundle = load_design_bundle(bundle_dir)
    full_scale = 0.002
    proc = ros.start("simulation_node", parameters={"bundle_path": str(bundle_dir), "frame_id": "rig_object",
                                                    "marker_full_scale": full_scale})
    node = ros.node("marker_client")
    surfaces: list[PredictedSurface] = []
    markers: list[Marker] = []
    node.create_subscription(PredictedSurface, topics.PREDICTED_SURFACE, surfaces.append, qos.STATE)
    node.create_subscription(Marker, topics.PREDICTED_SURFACE_MARKER, markers.append, qos.STATE)
    publisher = node.create_publisher(ChamberPressures, topics.CHAMBER_PRESSURES, qos.COMMANDS)
    assert ros.spin_until(lambda: publisher.get_subscription_count() > 0, timeout=60), ros.log_of(proc)
    faces = bundle.outer_faces

    publisher.publish(ChamberPressures(chamber_names=list(bundle.chamber_names), pressures=list(bundle.pressures[0]),
                                       target_index=0))
    assert ros.spin_until(lambda: surfaces and markers, timeout=120), ros.log_of(proc)
    surface, marker = surfaces[-1], markers[-1]
    assert marker.type == Marker.TRIANGLE_LIST and marker.action == Marker.ADD
    assert marker.header.frame_id == "rig_object" == surface.header.frame_id
    assert marker.header.stamp == surface.header.stamp
    assert (marker.scale.x, marker.scale.y, marker.scale.z) == (1.0, 1.0, 1.0) and marker.pose.orientation.w == 1.0
    assert len(marker.points) == 3 * len(faces) == 3 * len(surface.mesh.triangles)
    assert len(marker.colors) == len(marker.points)
    vertices = np.array([(p.x, p.y, p.z) for p in surface.mesh.vertices])
    points = np.array([(p.x, p.y, p.z) for p in marker.points])
    np.testing.assert_array_equal(points, vertices[faces.reshape(-1)])  # the same surface, corner by corner
    colours = np.array([(c.r, c.g, c.b, c.a) for c in marker.colors])
    _, expected = surface_marker_arrays(vertices, faces, bundle.targets[0], full_scale)
    np.testing.assert_allclose(colours, expected, atol=1e-6)  # ColorRGBA is float32
    # The coarse one-iteration design misses its target by different amounts in different places.
    assert np.ptp(colours[:, 0]) > 0.05, f"red from {colours[:, 0].min()} to {colours[:, 0].max()}"

    # The rest pose names no target: one neutral colour.
    publisher.publish(ChamberPressures(chamber_names=list(bundle.chamber_names),
                                       pressures=[0.0] * len(bundle.chamber_names), target_index=-1))
    assert ros.spin_until(lambda: len(surfaces) >= 2 and len(markers) >= 2, timeout=120), ros.log_of(proc)
    rest = markers[-1]
    assert rest.header.stamp == surfaces[-1].header.stamp and len(rest.points) == 3 * len(faces)
    np.testing.assert_allclose([(c.r, c.g, c.b, c.a) for c in rest.colors],
                               np.tile(NO_TARGET_COLOUR, (len(rest.points), 1)), atol=1e-6)
    assert ros.stop(proc) == 0


def test_simulation_node_refuses_a_marker_full_scale_out_of_range(ros):
    proc = ros.start("simulation_node", "--ros-args", "-p", "marker_full_scale:=0.0")
    assert proc.wait(30) == 2
    log = ros.log_of(proc)
    assert "marker_full_scale" in log and "Traceback" not in log and log.strip().count("\n") == 0, log


def test_valve_driver_takes_its_curves_from_the_simulation_node(ros, bundle_dir):
    """The whole graph on a real design, with the emulated valve array: a scripted sequence."""
    bundle = load_design_bundle(bundle_dir)
    ros.start("design_node", parameters={"bundle_path": str(bundle_dir)})
    # Five samples per V(p) curve, the sweep the test above asks for (and caches in the bundle):
    # the driver's use of the curves is tested here, not their resolution.
    ros.start("simulation_node", parameters={"bundle_path": str(bundle_dir), "curve_samples": 5})
    # The emulated tank is regulated just above the design's highest pressure (the driver refuses
    # a target above its supply).
    supply = 1.25 * float(bundle.pressures.max())
    driver = ros.start("valve_driver_node", parameters={"port": "emulator://", "autostart": True,
                                                        "supply_pressure": supply})
    sequencer = ros.start("pose_sequencer_node", parameters={"autostart": False})
    node = ros.node("graph_client")
    commands: list[ValveCommand] = []
    node.create_subscription(ValveCommand, topics.VALVE_COMMANDS, commands.append, qos.COMMANDS)
    script = node.create_publisher(String, "/pose_sequencer_node/script", qos.COMMANDS)
    assert ros.spin_until(lambda: "ready:" in ros.log_of(driver) and script.get_subscription_count() > 0,
                          timeout=120), ros.log_of(driver)
    statuses: list[String] = []
    node.create_subscription(String, "/pose_sequencer_node/script_status", statuses.append, qos.LATCHED)
    # A script the sequencer must refuse, and say so on its status topic (issue 21.1).
    assert ros.spin_until(lambda: "design: targets" in ros.log_of(sequencer), timeout=30), ros.log_of(sequencer)
    script.publish(String(data="steps: [{target: no_such_pose}]"))
    assert ros.spin_until(lambda: len(statuses) >= 1, timeout=30)
    assert statuses[-1].data.startswith("refused: ~/script") and "no_such_pose" in statuses[-1].data
    name = bundle.target_names[0]
    script.publish(String(data=json.dumps({"steps": [{"target": name, "hold": 0.3}, {"target": "rest", "hold": 0.3}]})))
    assert ros.spin_until(lambda: len(statuses) >= 2, timeout=30)
    assert statuses[-1].data == "accepted: replace with 2 step(s)"
    answer = _call(ros, node, Trigger, "/pose_sequencer_node/start", Trigger.Request())
    assert answer.success, answer.message
    assert ros.spin_until(lambda: len(commands) >= 2, timeout=30), ros.log_of(driver)
    inflate, vent = commands[0], commands[1]
    assert inflate.target_index == 0 and vent.target_index == -1
    for chamber, pressure in enumerate(bundle.pressures[0]):
        if pressure > 0:
            assert inflate.actions[chamber] == ValveCommand.INFLATE and inflate.durations[chamber] > 0
        assert vent.actions[chamber] == ValveCommand.EXHAUST
