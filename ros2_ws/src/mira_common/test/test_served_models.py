"""What ``/mira/policy_models`` says, and the refusals read from it."""

from mira_common.served_models import ServedModels

SERVED = ServedModels(
    "block-insertion",
    {
        "block-insertion": {"checkpoint": "a/last.pt", "step": 2000, "sha256": "3430fcdab437f757"},
        "hanging-disks": {"checkpoint": "b/last.pt", "error": "checkpoint 'b/last.pt' could not be loaded"},
    },
)


def test_the_message_round_trips():
    assert ServedModels.from_msg(SERVED.to_msg()) == SERVED


def test_a_task_without_a_model_is_refused_naming_the_served_tasks():
    assert SERVED.refusal("") is None and SERVED.refusal("block-insertion") is None
    assert SERVED.refusal("juggling") == (
        "task 'juggling' has no model on the policy node (it serves ['block-insertion', 'hanging-disks'])"
    )
    assert "could not be loaded" in SERVED.refusal("hanging-disks")
    long = SERVED.refusal("x" * 20_000)
    assert len(long) < 200 and "20000 characters" in long


def test_task_names_are_checked_before_they_are_looked_up():
    from mira_common.served_models import task_name_problem

    for good in ("block-insertion", "place_red.in-green2"):
        assert task_name_problem(good) is None
    for bad in ("", "../block-insertion", "a=b", " block-insertion", "x" * 65, "-lead"):
        assert "is not a task name" in task_name_problem(bad), bad
    assert "is not a task name" in SERVED.refusal("a b")
