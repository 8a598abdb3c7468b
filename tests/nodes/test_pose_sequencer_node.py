"""pose_sequencer_node as a real process over DDS."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pneu_msgs.action import PlaySequence
from pneu_msgs.msg import Design, PoseTarget
from pneu_ros.actuate.sequence import load_sequence, parse_sequence_text
from pneu_ros.errors import InputError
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


# ~/play_sequence

def _stamp(msg: PoseTarget) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _action_client(ros, node):
    client = ActionClient(node, PlaySequence, "/pose_sequencer_node/play_sequence")
    ros.discover(client.server_is_ready, "action /pose_sequencer_node/play_sequence", timeout=30)
    return client


def _send(ros, client, feedback=None, **goal):
    future = client.send_goal_async(PlaySequence.Goal(**goal), feedback_callback=None if feedback is None
                                    else lambda message: feedback.append(message.feedback))
    assert ros.spin_until(future.done, timeout=30), "the goal was not answered"
    handle = future.result()
    assert handle.accepted  # every goal is: a bad one is aborted with its reason
    return handle


def _result(ros, handle, timeout=30.0):
    future = handle.get_result_async()
    assert ros.spin_until(future.done, timeout=timeout), "no result"
    return future.result()


def _listen(ros, name="listener"):
    received: list[PoseTarget] = []
    ros.node(name).create_subscription(PoseTarget, topics.POSE_TARGET, received.append, qos.COMMANDS)
    return received


def test_play_sequence_goal_plays_to_completion_with_feedback(ros, tmp_path):
    proc = ros.start("pose_sequencer_node")
    received = _listen(ros)
    node = ros.node("player")
    client = _action_client(ros, node)
    feedback: list = []
    steps = [{"index": 1, "hold": 0.3}, {"index": 0, "hold": 0.3}, {"target": "rest", "hold": 0.2}]
    handle = _send(ros, client, feedback, sequence=json.dumps({"steps": steps}))
    result = _result(ros, handle)
    assert result.status == GoalStatus.STATUS_SUCCEEDED, (result.result.message, ros.log_of(proc))
    assert result.result.outcome == PlaySequence.Result.COMPLETED
    assert result.result.steps_published == 3 and result.result.message == "completed: 3 target(s) published"
    assert ros.spin_until(lambda: len(received) >= 3, timeout=10), ros.log_of(proc)
    assert [(m.step, m.index) for m in received] == [(0, 1), (1, 0), (2, -1)]

    assert feedback, "no feedback"
    sequence_id = received[0].sequence_id
    assert all(f.sequence_id == sequence_id and f.step_count == 3 for f in feedback)
    assert [f.step for f in feedback] == sorted(f.step for f in feedback)
    played = [f for f in feedback if f.step >= 0]
    assert played and all(f.target_index == (1, 0, -1)[f.step] for f in played)
    assert all(f.target_name == "rest" for f in played if f.step == 2)
    assert all(f.state == "playing" for f in played)
    assert all(0.0 <= f.time_left <= 0.8 + 1e-6 for f in feedback)
    assert feedback[-1].time_left < feedback[0].time_left

    # A sequence file plays the same way.
    path = tmp_path / "seq.yaml"
    path.write_text("steps:\n  - {index: 0, hold: 0.05}\n")
    result = _result(ros, _send(ros, client, sequence_file=str(path)))
    assert result.status == GoalStatus.STATUS_SUCCEEDED, result.result.message
    assert ros.spin_until(lambda: len(received) >= 4, timeout=10)
    assert received[3].index == 0 and received[3].sequence_id == sequence_id + 1
    assert ros.stop(proc) == 0
    assert "Traceback" not in ros.log_of(proc)


def test_play_sequence_cancel_stops_before_it_is_acknowledged(ros):
    proc = ros.start("pose_sequencer_node")
    received = _listen(ros)
    node = ros.node("player")
    client = _action_client(ros, node)
    steps = [{"index": k % 2, "hold": 0.1} for k in range(30)]
    handle = _send(ros, client, sequence=json.dumps({"steps": steps}))
    assert ros.spin_until(lambda: len(received) >= 2, timeout=15), ros.log_of(proc)
    cancel = handle.cancel_goal_async()
    assert ros.spin_until(cancel.done, timeout=10)
    acknowledged = time.time()  # the node's clock is the wall clock here
    assert len(cancel.result().goals_canceling) == 1
    result = _result(ros, handle)
    assert result.status == GoalStatus.STATUS_CANCELED, result.result.message
    assert result.result.outcome == PlaySequence.Result.CANCELLED
    ros.spin_until(lambda: False, timeout=1.0)  # ten holds: a sequence still playing would show
    assert len(received) < len(steps)
    # Targets stamped before the cancel was acknowledged may still be on the way; none after it.
    assert all(_stamp(m) <= acknowledged for m in received), [_stamp(m) - acknowledged for m in received]
    assert result.result.steps_published == len(received)
    assert ros.stop(proc) == 0


def _expected_reason(text: str, target_names=None) -> str:
    with pytest.raises(InputError) as caught:
        sequence, _ = parse_sequence_text(text, "goal.sequence")
        if target_names is not None:
            try:
                sequence.resolved(target_names)
            except InputError as exc:
                raise InputError(f"goal.sequence: {exc}") from None
    return str(caught.value)


def test_bad_goals_fail_with_the_parsers_reason_and_leave_the_playing_goal_alone(ros, tmp_path):
    proc = ros.start("pose_sequencer_node")
    node = ros.node("player")
    design_pub = node.create_publisher(Design, topics.DESIGN, qos.LATCHED)
    design_pub.publish(Design(chamber_names=["c"], target_names=["stretch", "bend"], pressures=[1.0, 2.0]))
    received = _listen(ros)
    client = _action_client(ros, node)
    assert ros.spin_until(lambda: design_pub.get_subscription_count() > 0, timeout=15)
    ros.spin_until(lambda: False, timeout=0.5)  # let the latched design arrive first

    feedback: list = []
    looping = _send(ros, client, feedback, sequence=json.dumps(
        {"loop": True, "steps": [{"target": "bend", "hold": 0.05}]}))
    assert ros.spin_until(lambda: len(received) >= 2, timeout=15), ros.log_of(proc)
    first_id = received[0].sequence_id
    assert (received[0].index, received[0].target_name) == (1, "bend")

    missing = tmp_path / "missing.yaml"
    with pytest.raises(InputError) as caught:
        load_sequence(missing)
    one_of = "goal: give exactly one of sequence (YAML or JSON text) and sequence_file (a path); "
    bad = {
        "both empty": ({}, one_of + "both are empty"),
        "both set": ({"sequence": "steps: [{index: 0}]", "sequence_file": str(missing)}, one_of + "both are set"),
        "not yaml": ({"sequence": "steps: [{index: 0"}, _expected_reason("steps: [{index: 0")),
        "unknown target": ({"sequence": "steps: [{target: twist}]"},
                           _expected_reason("steps: [{target: twist}]", ["stretch", "bend"])),
        "missing file": ({"sequence_file": str(missing)}, str(caught.value)),
    }
    assert "neither JSON nor YAML" in bad["not yaml"][1]
    assert "target 'twist' is not one of stretch, bend" in bad["unknown target"][1]
    for what, (goal, reason) in bad.items():
        result = _result(ros, _send(ros, client, **goal))
        assert result.status == GoalStatus.STATUS_ABORTED, what
        assert result.result.outcome == PlaySequence.Result.FAILED, what
        assert result.result.message == reason, what
    # The looping goal went on through all of that: still playing, still giving feedback.
    count, feedback_count = len(received), len(feedback)
    assert ros.spin_until(lambda: len(received) >= count + 2 and len(feedback) >= feedback_count + 2, timeout=10)
    assert {m.sequence_id for m in received} == {first_id}

    # A good goal preempts it (nav2's action servers do the same).
    handle = _send(ros, client, sequence=json.dumps({"steps": [{"target": "stretch", "hold": 0.05}]}))
    preempted = _result(ros, looping)
    assert preempted.status == GoalStatus.STATUS_ABORTED
    assert preempted.result.outcome == PlaySequence.Result.PREEMPTED
    assert preempted.result.message == "preempted by a new goal"
    assert _result(ros, handle).status == GoalStatus.STATUS_SUCCEEDED
    assert ros.spin_until(lambda: received[-1].sequence_id != first_id, timeout=10)
    ids = [m.sequence_id for m in received]
    assert ids == sorted(ids) and (received[-1].index, received[-1].target_name) == (0, "stretch")
    assert any(f.step >= 0 and f.target_name == "bend" and f.state == "playing" for f in feedback)

    # A goal still looping when the node is stopped does not hold up its exit.
    looping = _send(ros, client, sequence=json.dumps({"loop": True, "steps": [{"index": 0, "hold": 0.05}]}))
    count = len(received)
    assert ros.spin_until(lambda: len(received) > count, timeout=10)
    assert ros.stop(proc) == 0
    assert "Traceback" not in ros.log_of(proc)
