"""How long the NeRF node fits a scene: a wall-clock budget, or a fixed number of iterations.

The cell fits for a time budget (a kit cycle must not wait on a slow machine). Benchmarks and
demonstration collection can fix the iteration count instead: a 20 s fit ran 82-116 iterations on
one of this project's 2-core machines and 40-53 on another, so time-budgeted scores and datasets
depend on which machine made them. The fit's schedule follows whichever budget is further along
(``mira_perception.nerf.trainer``), so an iteration budget with the time budget lifted gives the same
fit on any machine, only slower or faster.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

# With an iteration budget the time budget only guards against a fit that never ends.
ITERATION_FIT_TIME_LIMIT_S = 1800.0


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
