"""Where evaluation scores are recorded: a shorter run of the same weights never replaces a longer one."""

from __future__ import annotations

import json

from mira_policy.checkpoints import evaluation_summary_path


def test_an_evaluation_summary_replaces_only_a_shorter_or_stale_record(tmp_path):
    ckpt, fallback = tmp_path / "ckpt" / "last.pt", tmp_path / "results" / "run.summary.json"
    beside = ckpt.parent / "evaluation-block-insertion-in-distribution.json"
    args = (ckpt, "block-insertion", "in-distribution")
    assert evaluation_summary_path(*args, "aaaa", 10, fallback) == beside  # nothing recorded yet
    beside.parent.mkdir()
    beside.write_text(json.dumps({"episodes": 50, "checkpoint_sha256": "aaaa"}))
    assert evaluation_summary_path(*args, "aaaa", 10, fallback) == fallback  # 10 of the same weights
    assert evaluation_summary_path(*args, "aaaa", 50, fallback) == beside
    assert evaluation_summary_path(*args, "bbbb", 10, fallback) == beside  # the record is of other weights
    other = evaluation_summary_path(ckpt, "block-insertion", "out-of-distribution", "aaaa", 10, fallback)
    assert other == ckpt.parent / "evaluation-block-insertion-out-of-distribution.json"
    # A scene variant (the tighter slot) is recorded apart: its 50 episodes do not hide the default's.
    tight = evaluation_summary_path(*args, "aaaa", 10, fallback, variant="-slot3mm")
    assert tight == ckpt.parent / "evaluation-block-insertion-in-distribution-slot3mm.json"
