import pytest

from mira_sim_bridge.real_time import RealTimePacer

STEP_S = 1.0 / 240.0


def run(pacer: RealTimePacer, wall_until_s: float, stalls: dict[int, float]) -> tuple[float, int, float]:
    """Drive ``pacer`` as the physics loop does on a fake wall clock: a step costs no wall time,
    except the steps in ``stalls`` (step index -> wall seconds the process was descheduled).
    Returns the simulated time reached, the longest run of steps back to back and the largest
    lag behind the wall clock seen right before a step."""
    sim_s = wall_s = 0.0
    pacer.start(sim_s, wall_s)
    steps = burst = longest_burst = 0
    worst_lag_s = 0.0
    while wall_s < wall_until_s:
        wait_s, _ = pacer.wait_s(sim_s, wall_s)
        if wait_s > 0.0:
            wall_s += max(wait_s, 1e-6)  # as a real sleep, which always lets some time pass
            burst = 0
            continue
        worst_lag_s = max(worst_lag_s, pacer.target_s(wall_s) - sim_s)
        sim_s += STEP_S
        wall_s += stalls.get(steps, 0.0)
        steps += 1
        burst += 1
        longest_burst = max(longest_burst, burst)
    return sim_s, longest_burst, worst_lag_s


def test_unloaded_the_world_keeps_time_with_the_wall_clock():
    pacer = RealTimePacer(STEP_S)
    sim_s, longest_burst, _ = run(pacer, 10.0, {})
    assert sim_s == pytest.approx(10.0, abs=2 * STEP_S)
    assert longest_burst == 1
    assert pacer.paused_s == 0.0


def test_a_stall_pauses_the_world_instead_of_sprinting_through_it():
    pacer = RealTimePacer(STEP_S, max_lag_s=0.05)
    # Descheduled for 0.3 s and 0.2 s: without a bound the world would run ~70 and ~50 steps
    # back to back, a reaction to it coming that late in simulated time.
    sim_s, longest_burst, worst_lag_s = run(pacer, 10.0, {240: 0.3, 1200: 0.2})
    assert longest_burst <= round(0.05 / STEP_S) + 1
    assert worst_lag_s <= 0.05 + 1e-9
    assert pacer.paused_s == pytest.approx(0.25 + 0.15, abs=2 * STEP_S)
    assert sim_s == pytest.approx(10.0 - pacer.paused_s, abs=2 * STEP_S)


def test_a_lag_within_the_bound_is_caught_up():
    pacer = RealTimePacer(STEP_S, max_lag_s=0.05)
    sim_s, longest_burst, _ = run(pacer, 5.0, {240: 0.03})
    assert pacer.paused_s == 0.0
    assert sim_s == pytest.approx(5.0, abs=2 * STEP_S)
    assert longest_burst >= round(0.03 / STEP_S)


def test_the_bound_is_in_simulated_seconds_at_any_speed():
    pacer = RealTimePacer(STEP_S, speed=4.0, max_lag_s=0.05)
    sim_s, _, worst_lag_s = run(pacer, 2.0, {100: 0.1})  # 0.4 s of simulated time
    assert worst_lag_s <= 0.05 + 1e-9
    assert pacer.paused_s == pytest.approx(0.35, abs=2 * STEP_S)
    assert sim_s == pytest.approx(8.0 - pacer.paused_s, abs=2 * STEP_S)


def test_the_dropped_lag_is_reported_once():
    pacer = RealTimePacer(STEP_S, max_lag_s=0.05)
    pacer.start(0.0, 0.0)
    assert pacer.wait_s(0.0, 0.5) == (0.0, pytest.approx(0.45))
    assert pacer.wait_s(0.0, 0.5) == (0.0, 0.0)  # 0.05 behind now: step, nothing more dropped


@pytest.mark.parametrize(
    "kwargs", [{"step_s": 0.0}, {"step_s": STEP_S, "speed": 0.0}, {"step_s": 0.1, "max_lag_s": 0.05}]
)
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        RealTimePacer(**kwargs)
