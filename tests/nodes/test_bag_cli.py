"""`pneu bag record` and `pneu bag play` against real nodes over DDS."""

from __future__ import annotations

from pneu_msgs.msg import PoseTarget
from rosbags.interfaces import QosDurability, QosReliability
from rosgraph_msgs.msg import Clock

from pneu_ros.bags import deserialize, read_bag
from pneu_ros.nodes import qos, topics
from pneu_ros.nodes.bag_nodes import bag_qos, replay_qos


def test_record_then_play_back_pose_targets(ros, tmp_path):
    sequence = tmp_path / "seq.yaml"
    sequence.write_text("loop: true\nsteps:\n  - {index: 0, hold: 0.02}\n  - {index: 1, hold: 0.03}\n")
    bag = tmp_path / "poses"
    recorder = ros.start("pneu", "bag", "record", topics.POSE_TARGET, "-o", str(bag), "--count", "20")
    # The recorder must be subscribed before the sequence starts, or the first steps are missed.
    probe = ros.node("probe")
    assert ros.spin_until(lambda: "pneu_bag_recorder" in probe.get_node_names())
    sequencer = ros.start("pose_sequencer_node", parameters={"sequence_file": sequence, "autostart": True})
    assert recorder.wait(30) == 0, ros.log_of(recorder)
    ros.stop(sequencer)
    messages = list(read_bag(bag))
    # The metadata holds the sequencer's publisher QoS as discovery reports it (issue 19.2; no
    # history depth, as in rosbag2's recordings), read back by rosbags.
    offered = messages[0].qos
    assert len(offered) == 1
    assert offered[0].reliability == QosReliability.RELIABLE and offered[0].durability == QosDurability.VOLATILE
    recorded = [deserialize(m) for m in messages]
    assert len(recorded) >= 20
    steps = [m.step for m in recorded]
    assert steps == list(range(steps[0], steps[0] + len(steps)))

    received: list[PoseTarget] = []
    listener = ros.node("listener")
    listener.create_subscription(PoseTarget, topics.POSE_TARGET, received.append, qos.COMMANDS)
    clocks: list[Clock] = []
    listener.create_subscription(Clock, "/clock", clocks.append, 100)
    player = ros.start("pneu", "bag", "play", str(bag), "--rate", "2", "--wait-subscribers", "10", "--clock", "100")
    assert ros.spin_until(lambda: player.poll() is not None and len(received) >= len(recorded), timeout=30), \
        ros.log_of(player)
    assert player.returncode == 0
    assert [m.step for m in received] == steps
    assert [m.index for m in received] == [m.index for m in recorded]
    # /clock at a fixed rate between the messages as well as at each one, never going back.
    ros.spin_until(lambda: False, timeout=0.5)
    times = [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks]
    assert len(times) > len(recorded) + 5 and times == sorted(times)


def test_replay_offers_the_recorded_qos():
    assert replay_qos("/any", [bag_qos(qos.LATCHED)]).durability == qos.LATCHED.durability
    assert replay_qos("/any", [bag_qos(qos.COMMANDS)]).depth == qos.COMMANDS.depth
    assert replay_qos("/pneu/pose_target", [bag_qos(qos.COMMANDS)._replace(depth=0)]).depth == qos.COMMANDS.depth
    # A bag without QoS (recorded before it was stored): by the topic's name, as before.
    assert replay_qos("/pneu/design", []).durability == qos.LATCHED.durability
