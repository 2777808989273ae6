"""The console's cycle history: newest first, marks kept as lines of their own, a line cut by a
kill skipped, pictures only under their cycle's id."""

from __future__ import annotations

import pytest

from mira_console.cycle_history import CycleHistory


def test_cycles_come_back_newest_first_with_their_marks(tmp_path):
    history = CycleHistory(tmp_path / "console" / "cycles.jsonl")
    first = history.add_cycle({"success": True, "total_s": 61.0})
    second = history.add_cycle({"success": False, "failure_reason": "place_missed"})
    history.mark(first, seated=False)
    again = CycleHistory(history.path)  # a console started again reads the same file
    cycles = again.recent(10)
    assert [c["id"] for c in cycles] == [second, first]
    assert cycles[1]["operator_seated"] is False and "operator_seated" not in cycles[0]
    with pytest.raises(ValueError, match="no cycle"):
        again.mark("0123456789ab", seated=True)


def test_a_line_cut_by_a_kill_loses_only_itself(tmp_path):
    history = CycleHistory(tmp_path / "cycles.jsonl")
    kept = history.add_cycle({"success": True})
    with open(history.path, "a") as f:
        f.write('{"kind": "cycle", "id": "abc')  # the writer died mid-line
    assert [c["id"] for c in history.recent()] == [kept]
    later = history.add_cycle({"success": True})  # written after the torn line, not onto it
    assert [c["id"] for c in history.recent()] == [later, kept]


def test_pictures_are_kept_per_cycle_and_names_cannot_escape(tmp_path):
    history = CycleHistory(tmp_path / "cycles.jsonl")
    cycle_id = history.add_cycle({"success": True})
    history.save_picture(cycle_id, "pick_value", b"\x89PNG...")
    assert history.picture(cycle_id, "pick_value") == b"\x89PNG..."
    assert history.picture(cycle_id, "place_value") is None
    assert history.picture("../../etc", "pick_value") is None
    assert history.picture(cycle_id, "../cycles") is None
    with pytest.raises(ValueError):
        history.save_picture("../x", "pick_value", b"")
