"""Bag files of the project's own types, both storages, without ROS."""

from __future__ import annotations

import pytest

from pneu_ros.bags import BagWriter, deserialize, project_typestore, read_bag
from pneu_ros.errors import InputError


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_custom_types_round_trip(tmp_path, storage):
    typestore = project_typestore()
    ValveCommand = typestore.types["pneu_msgs/msg/ValveCommand"]
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    import numpy as np

    commands = [ValveCommand(header=Header(stamp=Time(sec=i, nanosec=0), frame_id=""), seq=i, target_index=i % 2,
                             chambers=np.array([0, 1], np.uint8), actions=np.array([1, 2], np.uint8),
                             durations=np.array([0.05 * i, 0.01])) for i in range(5)]
    bag = tmp_path / "bag"
    writer = BagWriter(bag, storage)
    for i, command in enumerate(commands):
        writer.write("/pneu/valve_commands", "pneu_msgs/msg/ValveCommand", 1000 + i,
                     typestore.serialize_cdr(command, "pneu_msgs/msg/ValveCommand"))
    assert not bag.exists()  # appears only once complete
    writer.close()
    stored = sorted(f.name for f in bag.iterdir())
    assert stored[0] == "bag." + ("mcap" if storage == "mcap" else "db3") and stored[-1] == "metadata.yaml"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["bag"]  # no staging directory left
    messages = list(read_bag(bag))
    assert [m.timestamp for m in messages] == [1000, 1001, 1002, 1003, 1004]
    decoded = [deserialize(m) for m in messages]
    assert [d.seq for d in decoded] == [0, 1, 2, 3, 4]
    assert decoded[3].durations.tolist() == pytest.approx([0.15, 0.01])
    assert len(list(read_bag(bag, ["/pneu/valve_commands"]))) == 5
    assert list(read_bag(bag, ["/pneu/predicted_surface"])) == []  # a topic the bag lacks selects nothing


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_offered_qos_profiles_are_stored_and_read_back(tmp_path, storage):
    # rosbag2 keeps each topic's publisher QoS in the metadata; `ros2 bag play` offers it again,
    # so a transient-local topic (/pneu/design) stays transient-local in a replay (issue 19.2).
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    latched = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, zero, zero,
                  QosLiveliness.AUTOMATIC, zero, False)
    commands = latched._replace(depth=10000, durability=QosDurability.VOLATILE)
    typestore = project_typestore()
    String = typestore.types["std_msgs/msg/String"]
    bag = tmp_path / "bag"
    writer = BagWriter(bag, storage)
    for topic, profile in (("/pneu/design_like", latched), ("/pneu/commands_like", commands)):
        payload = typestore.serialize_cdr(String(data=topic), "std_msgs/msg/String")
        writer.write(topic, "std_msgs/msg/String", 1000, payload, [profile])
    payload = typestore.serialize_cdr(String(data="x"), "std_msgs/msg/String")
    writer.write("/pneu/no_qos", "std_msgs/msg/String", 1001, payload)
    writer.close()
    offered = {m.topic: m.qos for m in read_bag(bag)}
    assert offered["/pneu/design_like"] == (latched,)
    assert offered["/pneu/commands_like"][0].depth == 10000
    assert offered["/pneu/no_qos"] == ()
    assert "offered_qos_profiles" in (bag / "metadata.yaml").read_text()


def test_bad_bags_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="not a rosbag2 directory"):
        list(read_bag(tmp_path))
    (tmp_path / "taken").mkdir()
    with pytest.raises(InputError, match="taken: already exists"):
        BagWriter(tmp_path / "taken")
    with pytest.raises(InputError, match="--storage"):
        BagWriter(tmp_path / "x", "zip")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9, storage_identifier: mcap}\n")
    with pytest.raises(InputError, match="corrupt: cannot read the bag"):
        list(read_bag(corrupt))
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / "metadata.yaml").write_bytes(b"\x00\xff garbage: [unclosed\n")
    with pytest.raises(InputError, match="metadata.yaml: not UTF-8"):
        list(read_bag(garbage))
    (garbage / "metadata.yaml").write_text("just a string\n")
    with pytest.raises(InputError, match="not rosbag2 metadata"):
        list(read_bag(garbage))
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="cannot write a bag there"):
        BagWriter(tmp_path / "file" / "bag")
