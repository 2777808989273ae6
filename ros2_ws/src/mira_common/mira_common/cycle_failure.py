"""Why a kit cycle failed: a fixed list, recorded with every cycle and every scored episode.

The executor node sets one of these on ``/mira/kit``'s result (``failure_reason``; empty on
success); in the sim cell the evaluation adds ``place_missed`` when the cycle ended but the task
is not solved. Plumbing reasons (``PLUMBING``) are faults of the graph, not of the method: no
scored episode may end on one.
"""

from __future__ import annotations

from enum import StrEnum


class FailureReason(StrEnum):
    POLICY_REFUSED = "policy_refused"  # a pick or place query answered success=false
    PICK_MISSED = "pick_missed"  # the cup found no part to seal on at the pick
    PART_DROPPED = "part_dropped"  # the grasp was lost while carrying the part
    PLACE_MISSED = "place_missed"  # the primitive ran to its end but the part is not placed (sim verdict)
    PLACEMENT_BLOCKED = "placement_blocked"  # a motion holding the part stopped short of its target
    MOTION_BLOCKED = "motion_blocked"  # a motion with nothing held stopped short of its target
    SAFETY_REFUSED = "safety_refused"  # the poses were refused before any motion (safety box, reach)
    CAPTURE_FAILED = "capture_failed"  # the capture itself failed (path unreachable, images bad)
    FIT_FAILED = "fit_failed"  # the NeRF node refused or could not fit the capture
    CANCELLED = "cancelled"  # cancelled or stopped by an operator
    BAD_REQUEST = "bad_request"  # the goal itself was malformed: refused before anything moved
    ROBOT_NOT_READY = "robot_not_ready"  # the robot program is not running, or the arm is safety-stopped
    # plumbing
    TOPIC_STALLED = "topic_stalled"  # /joint_states, the camera or the grasp signal stopped arriving
    NO_ANSWER = "no_answer"  # a service or action did not answer in time
    NODE_LEFT = "node_left"  # a node the cycle needs left the graph (stopped or died)


PLUMBING = frozenset({FailureReason.TOPIC_STALLED, FailureReason.NO_ANSWER, FailureReason.NODE_LEFT})


def is_plumbing(reason: str) -> bool:
    return reason in PLUMBING


def parse_reason(text: str) -> FailureReason | None:
    """The reason a record or a result names (``''``: none); ValueError for a name not on the list."""
    if not text:
        return None
    try:
        return FailureReason(text)
    except ValueError:
        raise ValueError(f"unknown failure reason {text!r}; known: {[r.value for r in FailureReason]}") from None
