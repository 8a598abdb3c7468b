"""pose_sequencer_node as a real process over DDS."""

from __future__ import annotations

import json

import numpy as np

from std_msgs.msg import String
from std_srvs.srv import Trigger

from pneu_msgs.msg import Design, PoseTarget
from pneu_ros.nodes import qos, topics


def test_sequence_file_plays_and_node_stops_cleanly(ros, tmp_path):
    sequence = tmp_path / "seq.yaml"
    sequence.write_text("steps:\n  - {index: 1, hold: 0.05}\n  - {index: 0, hold: 0.05}\n  - {target: rest, hold: 0}\n")
    proc = ros.start("pose_sequencer_node", parameters={"sequence_file": sequence})
    node = ros.node("listener")
    received: list[PoseTarget] = []
    node.create_subscription(PoseTarget, topics.POSE_TARGET, received.append, qos.COMMANDS)
    client = node.create_client(Trigger, "/pose_sequencer_node/start")
    assert ros.call(client, Trigger.Request()).success, ros.log_of(proc)
    assert ros.spin_until(lambda: len(received) >= 3, timeout=10), ros.log_of(proc)
    assert [m.index for m in received[:3]] == [1, 0, -1]
    assert [m.step for m in received[:3]] == [0, 1, 2]
    assert ros.stop(proc) == 0
    assert "Traceback" not in ros.log_of(proc)


def test_start_waits_for_a_subscriber_so_no_step_is_lost(ros, tmp_path):
    sequence = tmp_path / "seq.yaml"
    sequence.write_text("steps:\n  - {index: 0, hold: 0.05}\n  - {target: rest, hold: 0}\n")
    proc = ros.start("pose_sequencer_node", parameters={"sequence_file": sequence})
    node = ros.node("starter")
    client = node.create_client(Trigger, "/pose_sequencer_node/start")
    response = ros.call(client, Trigger.Request())
    assert response.success, ros.log_of(proc)
    assert response.message == f"waiting for a subscriber of {topics.POSE_TARGET}"
    ros.spin_until(lambda: False, timeout=1.0)  # the sequence would be over by now
    listener = ros.node("late_listener")
    received: list[PoseTarget] = []
    listener.create_subscription(PoseTarget, topics.POSE_TARGET, received.append, qos.COMMANDS)
    assert ros.spin_until(lambda: len(received) >= 2, timeout=10), ros.log_of(proc)
    assert [(m.step, m.index) for m in received[:2]] == [(0, 0), (1, -1)]
    assert ros.stop(proc) == 0


def test_autostart_plays_a_looping_sequence_without_a_call(ros, tmp_path):
    sequence = tmp_path / "loop.yaml"
    sequence.write_text("loop: true\nsteps:\n  - {index: 0, hold: 0.02}\n  - {index: 1, hold: 0.02}\n")
    proc = ros.start("pose_sequencer_node", parameters={"sequence_file": sequence, "autostart": True})
    node = ros.node("listener")
    received: list[PoseTarget] = []
    node.create_subscription(PoseTarget, topics.POSE_TARGET, received.append, qos.COMMANDS)
    assert ros.spin_until(lambda: len(received) >= 6, timeout=15), ros.log_of(proc)
    steps = [m.step for m in received]
    assert steps == list(range(steps[0], steps[0] + len(steps)))  # none lost, none reordered
    assert all(m.index == m.step % 2 for m in received)


def test_steps_start_on_time_between_slow_polls(ros, tmp_path):
    """tick_period bounds the time between polls; a step is polled for when it is due."""
    sequence = tmp_path / "seq.yaml"
    sequence.write_text("steps:\n" + "".join(f"  - {{index: {k % 2}, hold: 0.12}}\n" for k in range(4)))
    proc = ros.start("pose_sequencer_node", parameters={"sequence_file": sequence, "tick_period": 1.0})
    node = ros.node("listener")
    received: list[PoseTarget] = []
    node.create_subscription(PoseTarget, topics.POSE_TARGET, received.append, qos.COMMANDS)
    assert ros.call(node.create_client(Trigger, "/pose_sequencer_node/start"), Trigger.Request()).success
    assert ros.spin_until(lambda: len(received) >= 4, timeout=10), ros.log_of(proc)
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in received[:4]])
    # Polled every 1 s, the steps would be 1 s apart; each is published when due (0.12 s holds).
    assert np.all(np.abs(np.diff(stamps) - 0.12) <= 0.03), np.diff(stamps)
    assert ros.stop(proc) == 0


def test_script_over_topic_resolves_names_from_the_design(ros):
    proc = ros.start("pose_sequencer_node", parameters={"autostart": True})
    node = ros.node("scripter")
    design_pub = node.create_publisher(Design, topics.DESIGN, qos.LATCHED)
    design = Design(chamber_names=["chamber_0"], target_names=["stretch", "bend"], pressures=[1.0, 2.0])
    design_pub.publish(design)
    script_pub = node.create_publisher(String, "/pose_sequencer_node/script", qos.COMMANDS)
    received: list[PoseTarget] = []
    node.create_subscription(PoseTarget, topics.POSE_TARGET, received.append, qos.COMMANDS)
    assert ros.spin_until(lambda: script_pub.get_subscription_count() > 0 and design_pub.get_subscription_count() > 0)
    ros.spin_until(lambda: False, timeout=0.5)  # let the latched design arrive first
    script = {"steps": [{"target": "bend", "hold": 0.01}, {"target": "stretch", "hold": 0.01}]}
    script_pub.publish(String(data=json.dumps(script)))
    assert ros.spin_until(lambda: len(received) >= 2, timeout=10), ros.log_of(proc)
    assert [(m.index, m.target_name) for m in received[:2]] == [(1, "bend"), (0, "stretch")]


def test_bad_sequence_file_is_one_line_exit_2(ros, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps: []\n")
    proc = ros.start("pose_sequencer_node", parameters={"sequence_file": bad})
    assert proc.wait(20) == 2
    log = ros.log_of(proc)
    assert "Traceback" not in log
    assert f"{bad}: 'steps' must be a non-empty list" in log


def _trigger(ros, node, name):
    return ros.call(node.create_client(Trigger, f"/pose_sequencer_node/{name}"), Trigger.Request())


def test_sim_time_paces_the_holds_and_pause_resume_stop_work(ros, tmp_path):
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    sequence = tmp_path / "seq.yaml"
    sequence.write_text("steps:\n  - {index: 0, hold: 2.0}\n  - {index: 1, hold: 2.0}\n  - {index: 0, hold: 2.0}\n")
    proc = ros.start("pose_sequencer_node", parameters={"sequence_file": sequence, "use_sim_time": True})
    node = ros.node("clock_source")
    clock = node.create_publisher(Clock, "/clock", 10)
    received: list[PoseTarget] = []
    node.create_subscription(PoseTarget, topics.POSE_TARGET, received.append, qos.COMMANDS)

    now = [99.0]

    def tick(seconds: float, settle: float = 0.3) -> None:
        """Run the simulated clock forward to ``seconds`` in 100 ms steps, as a simulator would."""
        steps = max(1, int(round((seconds - now[0]) / 0.1)))
        for t in np.linspace(now[0], seconds, steps + 1)[1:]:
            clock.publish(Clock(clock=Time(sec=int(t), nanosec=int(round(t % 1 * 1e9)) % 1_000_000_000)))
            ros.spin_until(lambda: False, timeout=0.003)
        now[0] = seconds
        ros.spin_until(lambda: False, timeout=settle)

    assert ros.spin_until(lambda: clock.get_subscription_count() > 0, timeout=15), ros.log_of(proc)
    tick(100.0)
    assert _trigger(ros, node, "start").success
    tick(100.2)
    assert [m.index for m in received] == [0]
    assert received[0].header.stamp.sec == 100  # stamped on the node's (simulated) clock
    tick(101.5)  # wall time passes, sim time has not reached the end of the 2 s hold
    assert len(received) == 1
    tick(102.4)
    assert [m.index for m in received] == [0, 1] and received[1].header.stamp.sec == 102

    assert _trigger(ros, node, "pause").success
    tick(110.0)  # paused: the hold does not run out
    assert len(received) == 2
    assert _trigger(ros, node, "resume").success
    tick(110.5)
    assert len(received) == 2  # the pause kept the whole 2 s hold for after the resume
    tick(112.5)
    assert [m.index for m in received] == [0, 1, 0]

    assert _trigger(ros, node, "stop").success
    tick(130.0)
    assert len(received) == 3
    assert ros.stop(proc) == 0


def test_named_steps_follow_each_new_design_and_appended_names_resolve(ros):
    proc = ros.start("pose_sequencer_node", parameters={"autostart": True})
    node = ros.node("scripter")
    design_pub = node.create_publisher(Design, topics.DESIGN, qos.LATCHED)
    script_pub = node.create_publisher(String, "/pose_sequencer_node/script", qos.COMMANDS)
    received: list[PoseTarget] = []
    node.create_subscription(PoseTarget, topics.POSE_TARGET, received.append, qos.COMMANDS)
    assert ros.spin_until(lambda: script_pub.get_subscription_count() > 0 and design_pub.get_subscription_count() > 0)
    design_pub.publish(Design(chamber_names=["c"], target_names=["stretch", "bend"], pressures=[1.0, 2.0]))
    ros.spin_until(lambda: False, timeout=0.5)
    script_pub.publish(String(data=json.dumps({"loop": True, "steps": [{"target": "bend", "hold": 0.05}]})))
    script_pub.publish(String(data=json.dumps({"mode": "append", "loop": True,
                                               "steps": [{"target": "stretch", "hold": 0.05}]})))
    assert ros.spin_until(lambda: len(received) >= 4, timeout=10), ros.log_of(proc)
    assert {(m.target_name, m.index) for m in received[-2:]} == {("bend", 1), ("stretch", 0)}
    # The same names in another order: the steps follow the names, not the old indices.
    design_pub.publish(Design(chamber_names=["c"], target_names=["bend", "stretch"], pressures=[2.0, 1.0]))
    count = len(received)
    assert ros.spin_until(lambda: len(received) >= count + 6, timeout=10)
    assert {(m.target_name, m.index) for m in received[-2:]} == {("bend", 0), ("stretch", 1)}
    assert "Traceback" not in ros.log_of(proc)
