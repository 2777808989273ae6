"""How long the NeRF node fits a scene: a number of iterations, with a wall-clock limit as a guard.

The cell fits a fixed number of iterations by default: a 20 s fit ran 82-269 iterations on this
project's 2-core machines depending on the day, so time-budgeted fits, and the scores and
datasets made with them, depend on the machine. The fit's schedule follows whichever budget is
further along (``mira_perception.nerf.trainer``), so an iteration budget with the time budget
lifted gives the same fit on any machine, only slower or faster.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

# With an iteration budget the time budget only guards against a fit that never ends.
ITERATION_FIT_TIME_LIMIT_S = 1800.0
# The cell's default fit (the NeRF node's ``max_iterations``): the fits the shipped checkpoint is scored with.
DEFAULT_FIT_ITERATIONS = 800
# Requests beyond these are malformed: a fit of days holds the NeRF node from every other cell job.
MAX_FIT_ITERATIONS = 100_000
MAX_FIT_TIME_S = 4 * 3600.0


def fit_budget_problems(time_budget_s: float, max_iterations: int, prefix: str = "") -> list[str]:
    """What is wrong with a requested budget (0: the default), naming the goal's fields
    (``prefix`` + ``time_budget_s`` / ``max_iterations``); empty when it is fine."""
    problems = []
    if not (math.isfinite(time_budget_s) and 0.0 <= time_budget_s <= MAX_FIT_TIME_S):
        problems.append(f"{prefix}time_budget_s must be 0..{MAX_FIT_TIME_S:.0f} s, got {time_budget_s}")
    if not 0 <= max_iterations <= MAX_FIT_ITERATIONS:
        problems.append(f"{prefix}max_iterations must be 0..{MAX_FIT_ITERATIONS}, got {max_iterations}")
    return problems


@dataclass(frozen=True)
class FitBudget:
    seconds: float = 0.0  # 0: the NeRF node's default
    iterations: int = 0  # > 0: fit this many iterations (with seconds too: whichever ends first)

    def __post_init__(self) -> None:
        if self.seconds < 0 or self.iterations < 0:
            raise ValueError(f"fit budget must not be negative: {self.seconds} s, {self.iterations} iterations")

    def goal_fields(self) -> dict[str, float | int]:
        """``time_budget_s`` and ``max_iterations`` of a ``mira_interfaces/FitScene`` goal (0: node default)."""
        if self.iterations:
            return {"time_budget_s": self.seconds or ITERATION_FIT_TIME_LIMIT_S, "max_iterations": self.iterations}
        return {"time_budget_s": self.seconds, "max_iterations": 0}

    def kit_goal_fields(self) -> dict[str, float | int]:
        """``fit_time_budget_s`` and ``fit_max_iterations`` of a ``mira_interfaces/Kit`` goal (0: defaults)."""
        fields = self.goal_fields()
        return {"fit_time_budget_s": fields["time_budget_s"], "fit_max_iterations": fields["max_iterations"]}

    def wait_s(self, margin_s: float) -> float:
        """How long a caller waits for the fit's result."""
        return self.goal_fields()["time_budget_s"] + margin_s


def add_fit_budget_arguments(parser: argparse.ArgumentParser, fixed_iterations_because: str) -> None:
    """``--fit-seconds`` and ``--fit-iterations``, read back with ``fit_budget_from_arguments``."""
    parser.add_argument("--fit-seconds", type=float, default=0.0, help="NeRF fit budget (0: the node's default)")
    parser.add_argument(
        "--fit-iterations",
        type=int,
        default=0,
        help=f"fit this many NeRF iterations instead ({fixed_iterations_because})",
    )


def fit_budget_from_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> FitBudget:
    """The budget the parsed arguments ask for; a bad one exits through ``parser.error`` (status 2)."""
    try:
        return FitBudget(args.fit_seconds, args.fit_iterations)
    except ValueError as exc:
        parser.error(str(exc))  # exits (annotated NoReturn)
