"""Pacing simulated time against the wall clock: the world waits when the simulator falls behind.

A simulator that is starved of CPU (another process, its own camera render, a service holding
its lock) falls behind the wall clock. Catching up by running steps back to back would play
that stretch of the world faster than real time, while every node that reacts to it (an
executor stopping the arm on a suction seal) still reacts at wall-clock speed: in simulated
time its reactions come late, by as much as the simulator fell behind, which no real cell does.
So the lag is bounded instead: beyond ``max_lag_s`` of simulated time the world is paused
(the lag is dropped), and a reaction can come at most that much late. The bridge's 0.25 s lets
its own camera renders (0.1-0.2 s each) catch up, so that they do not slow a capture
(``docs/design_notes.md``, ``bench/sim_pacing.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class RealTimePacer:
    """When to take the next physics step of ``step_s`` simulated seconds.

    ``speed`` simulated seconds pass per wall second; ``max_lag_s`` is the most simulated time
    the world may trail the wall clock before it is paused. ``paused_s`` totals the simulated
    time dropped so far (how long the world stood still while the wall clock ran).
    """

    step_s: float
    speed: float = 1.0
    max_lag_s: float = 0.25
    paused_s: float = field(default=0.0, init=False)
    _origin_sim_s: float = field(default=0.0, init=False)
    _origin_wall_s: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        if self.step_s <= 0 or self.speed <= 0:
            raise ValueError(f"step_s and speed must be positive, got {self.step_s} and {self.speed}")
        if self.max_lag_s < self.step_s:
            raise ValueError(f"max_lag_s ({self.max_lag_s}) must be at least one step ({self.step_s})")

    def start(self, sim_time_s: float, wall_time_s: float) -> None:
        self._origin_sim_s, self._origin_wall_s = sim_time_s, wall_time_s

    def target_s(self, wall_time_s: float) -> float:
        """The simulated time the world should have reached at ``wall_time_s``."""
        return self._origin_sim_s + (wall_time_s - self._origin_wall_s) * self.speed

    def wait_s(self, sim_time_s: float, wall_time_s: float) -> tuple[float, float]:
        """Wall seconds to wait before the next step (0: step now), and the simulated seconds of
        lag this call dropped (the world paused; also added to ``paused_s``)."""
        lag_s = self.target_s(wall_time_s) - sim_time_s
        if lag_s > self.max_lag_s:
            # Move the origin on so that the world trails the wall clock by exactly max_lag_s.
            dropped_s = lag_s - self.max_lag_s
            self._origin_wall_s += dropped_s / self.speed
            self.paused_s += dropped_s
            return 0.0, dropped_s
        ahead_s = sim_time_s + self.step_s - self.target_s(wall_time_s)
        return max(0.0, ahead_s / self.speed), 0.0
