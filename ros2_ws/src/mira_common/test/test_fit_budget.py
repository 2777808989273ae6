"""FitScene goal fields from a fit budget."""

import argparse

import pytest

from mira_common.fit_budget import (
    ITERATION_FIT_TIME_LIMIT_S,
    FitBudget,
    add_fit_budget_arguments,
    fit_budget_from_arguments,
)


def test_a_time_budget_leaves_the_iterations_to_the_node():
    assert FitBudget(20.0).goal_fields() == {"time_budget_s": 20.0, "max_iterations": 0}
    assert FitBudget().goal_fields() == {"time_budget_s": 0.0, "max_iterations": 0}  # node defaults
    assert FitBudget(20.0).wait_s(300.0) == 320.0


def test_an_iteration_budget_lifts_the_time_budget_unless_one_is_given():
    fields = FitBudget(iterations=100).goal_fields()
    assert fields == {"time_budget_s": ITERATION_FIT_TIME_LIMIT_S, "max_iterations": 100}
    assert FitBudget(iterations=100).wait_s(60.0) == ITERATION_FIT_TIME_LIMIT_S + 60.0
    assert FitBudget(30.0, 100).goal_fields() == {"time_budget_s": 30.0, "max_iterations": 100}


def test_negative_budgets_are_refused():
    with pytest.raises(ValueError, match="negative"):
        FitBudget(-1.0)
    with pytest.raises(ValueError, match="negative"):
        FitBudget(iterations=-5)


def test_the_command_line_arguments_give_the_budget_and_refuse_a_bad_one(capsys):
    parser = argparse.ArgumentParser(prog="collect_demos")
    add_fit_budget_arguments(parser, "the dataset then does not depend on the machine's speed")
    assert fit_budget_from_arguments(parser, parser.parse_args([])) == FitBudget()
    args = parser.parse_args(["--fit-iterations", "100"])
    assert fit_budget_from_arguments(parser, args) == FitBudget(iterations=100)
    with pytest.raises(SystemExit) as exited:
        fit_budget_from_arguments(parser, parser.parse_args(["--fit-seconds", "-3"]))
    assert exited.value.code == 2
    assert "collect_demos: error: fit budget must not be negative" in capsys.readouterr().err
