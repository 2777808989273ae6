import pytest

from mira_common.cycle_failure import PLUMBING, FailureReason, is_plumbing, parse_reason


def test_reasons_round_trip_through_their_names():
    for reason in FailureReason:
        assert parse_reason(str(reason)) is reason
    assert parse_reason("") is None


def test_an_unknown_name_is_refused_with_the_known_ones():
    with pytest.raises(ValueError, match="policy_refused"):
        parse_reason("bad_luck")


def test_only_graph_faults_are_plumbing():
    assert {r.value for r in PLUMBING} == {"topic_stalled", "no_answer", "node_left"}
    assert is_plumbing("node_left") and not is_plumbing("place_missed") and not is_plumbing("")
