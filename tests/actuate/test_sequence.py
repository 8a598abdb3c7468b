"""Pose sequences: parsing, name resolution and the clock-agnostic player."""

from __future__ import annotations

import pytest

from pneu_ros.actuate.sequence import (
    REST_INDEX, SequencePlayer, load_sequence, parse_sequence, parse_sequence_text)
from pneu_ros.errors import InputError


def test_parse_names_indices_and_rest():
    seq, mode = parse_sequence({"loop": True, "steps": [
        {"target": "bend", "hold": 1}, {"index": 0, "hold": 0.5}, {"target": "rest"}]})
    assert mode == "replace" and seq.loop
    assert [(s.target, s.index, s.hold_s) for s in seq.steps] == [
        ("bend", None, 1.0), ("", 0, 0.5), ("rest", REST_INDEX, 1.0)]
    resolved = seq.resolved(["stretch", "bend"])
    assert [(s.target, s.index) for s in resolved.steps] == [("bend", 1), ("stretch", 0), ("rest", -1)]


@pytest.mark.parametrize("data, match", [
    ({"steps": []}, "non-empty list"),
    ({"steps": [{"hold": 1}]}, "step 0: needs 'target' or 'index'"),
    ({"steps": [{"target": "a", "hold": -1}]}, "step 0: hold must be"),
    ({"steps": [{"index": -2}]}, "index must be an integer >= -1"),
    ({"steps": [{"target": "a", "speed": 2}]}, r"unknown key\(s\) speed"),
    ({"steps": [{"target": "a"}], "mode": "merge"}, "mode must be"),
    ({"steps": [{"target": "a", "hold": 0}], "loop": True}, "total hold time > 0"),
    ([1, 2], "expected a mapping"),
])
def test_bad_sequences_name_the_problem(data, match):
    with pytest.raises(InputError, match=match):
        parse_sequence(data)


def test_unknown_target_name_is_refused_on_resolution():
    seq, _ = parse_sequence({"steps": [{"target": "twist"}]})
    with pytest.raises(InputError, match="step 0: target 'twist' is not one of stretch"):
        seq.resolved(["stretch"])
    seq, _ = parse_sequence({"steps": [{"index": 3}]})
    with pytest.raises(InputError, match="index 3 is not a target"):
        seq.resolved(["stretch"])


def test_text_is_json_or_yaml_and_files_load(tmp_path):
    assert parse_sequence_text('{"steps": [{"index": 1}], "mode": "append"}')[1] == "append"
    assert parse_sequence_text("steps:\n  - index: 1\n")[0].steps[0].index == 1
    with pytest.raises(InputError, match="script: neither JSON nor YAML"):
        parse_sequence_text("steps: [unclosed")
    path = tmp_path / "s.yaml"
    path.write_text("steps:\n  - {target: rest, hold: 2}\n")
    assert load_sequence(path).steps[0].hold_s == 2.0
    with pytest.raises(InputError, match="missing.yaml: cannot read"):
        load_sequence(tmp_path / "missing.yaml")


def test_player_emits_every_due_step_in_order_even_when_polled_late():
    seq, _ = parse_sequence({"loop": True, "steps": [{"index": 0, "hold": 0.1}, {"index": 1, "hold": 0.2}]})
    player = SequencePlayer()
    player.load(seq)
    player.start(now=10.0)
    events = player.poll(10.95)  # steps due at 10.0, 10.1, 10.3, 10.4, 10.6, 10.7, 10.9
    assert [e.step.index for e in events] == [0, 1, 0, 1, 0, 1, 0]
    assert [e.step_number for e in events] == list(range(7))
    assert events[-1].time == pytest.approx(10.9)
    assert player.poll(10.95) == []


def test_pause_shifts_the_schedule_and_stop_halts():
    seq, _ = parse_sequence({"steps": [{"index": 0, "hold": 1.0}, {"index": 1, "hold": 1.0}]})
    player = SequencePlayer()
    player.load(seq)
    player.start(0.0)
    assert len(player.poll(0.5)) == 1
    player.pause(0.5)
    assert player.poll(5.0) == []
    player.resume(5.0)  # the second step, due at 1.0, is now due at 5.5
    assert player.poll(5.4) == []
    assert [e.step.index for e in player.poll(5.5)] == [1]
    assert player.poll(100.0) == [] and player.state == "finished"
    player.start(200.0)
    player.stop()
    assert player.poll(300.0) == []


def test_next_due_follows_play_pause_and_the_end():
    seq, _ = parse_sequence({"steps": [{"index": 0, "hold": 1.0}, {"index": 1, "hold": 2.0}]})
    player = SequencePlayer()
    assert player.next_due() is None
    player.load(seq)
    assert player.next_due() is None  # loaded, not started
    player.start(10.0)
    assert player.next_due() == 10.0
    player.poll(10.0)
    assert player.next_due() == pytest.approx(11.0)
    player.pause(10.5)
    assert player.next_due() is None
    player.resume(12.5)
    assert player.next_due() == pytest.approx(13.0)
    player.poll(13.0)
    assert player.next_due() == pytest.approx(15.0)  # the end of the last hold
    player.poll(15.0)
    assert player.state == "finished" and player.next_due() is None


def test_append_extends_a_running_sequence_and_replace_restarts_numbering():
    player = SequencePlayer()
    first, _ = parse_sequence({"steps": [{"index": 0, "hold": 1.0}]})
    player.load(first)
    player.start(0.0)
    player.poll(0.0)
    more, mode = parse_sequence({"mode": "append", "steps": [{"index": 1, "hold": 1.0}]})
    player.load(more, mode)
    assert [e.step.index for e in player.poll(1.0)] == [1]
    assert player.sequence_id == 1
    player.load(first, "replace")
    assert player.sequence_id == 2 and player.state == "idle"


def test_start_without_sequence_is_an_input_error():
    with pytest.raises(InputError, match="nothing loaded"):
        SequencePlayer().start(0.0)


def test_a_clock_jump_rebases_the_schedule_instead_of_firing_a_backlog():
    seq, _ = parse_sequence({"loop": True, "steps": [{"index": 0, "hold": 0.1}, {"index": 1, "hold": 0.2}]})
    player = SequencePlayer(max_lag_s=1.0)
    player.load(seq)
    player.start(now=0.0)
    assert [e.step.index for e in player.poll(0.0)] == [0]
    events = player.poll(1.7e9)  # e.g. `pneu bag play --clock` after a start at sim time 0
    assert [(e.step.index, e.step_number) for e in events] == [(1, 1)]
    assert events[0].time == 1.7e9
    assert [e.step.index for e in player.poll(1.7e9 + 0.25)] == [0]  # then the holds again


def test_appending_to_a_finished_sequence_keeps_the_appended_holds():
    first, _ = parse_sequence({"steps": [{"index": 0, "hold": 0.1}]})
    more, _ = parse_sequence({"steps": [{"index": 1, "hold": 0.5}, {"index": 0, "hold": 0.5}]})
    player = SequencePlayer()
    player.load(first)
    player.start(now=0.0)
    assert len(player.poll(0.5)) == 1 and player.poll(0.5) == [] and player.state == "finished"
    player.load(more, "append", now=0.8)
    assert [e.step.index for e in player.poll(0.8)] == [1]
    assert player.poll(1.2) == []
    assert [e.step.index for e in player.poll(1.3)] == [0]


def test_time_left_runs_down_with_the_holds_stops_in_a_pause_and_counts_a_loop_by_pass():
    seq, _ = parse_sequence({"steps": [{"index": 0, "hold": 1.0}, {"index": 1, "hold": 2.0}]})
    player = SequencePlayer()
    assert player.time_left(0.0) == 0.0  # nothing loaded
    player.load(seq)
    assert player.time_left(5.0) == pytest.approx(3.0)  # loaded, not started: all of it
    player.start(10.0)
    player.poll(10.0)
    assert player.time_left(10.25) == pytest.approx(2.75)
    player.pause(10.5)
    assert player.time_left(20.0) == pytest.approx(2.5)
    player.resume(20.0)
    player.poll(20.5)
    assert player.time_left(21.0) == pytest.approx(1.5)
    player.poll(22.5)
    assert player.state == "finished" and player.time_left(22.5) == 0.0

    looping, _ = parse_sequence({"loop": True, "steps": [{"index": 0, "hold": 1.0}, {"index": 1, "hold": 1.0}]})
    player.load(looping)
    player.start(0.0)
    for now in (0.0, 1.0, 2.0):  # the second pass begins at 2 s
        player.poll(now)
    assert player.time_left(2.25) == pytest.approx(1.75)
