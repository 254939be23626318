"""The approach move: straight, from rest to rest, within the shared speed and acceleration limits.

Checked on its own with fresh random gaps and limits, and in the simulated
controller: a robot that is not at the plan's first sample is brought there
by targets that never step its speed by more than the acceleration limit
allows, and a pause or an e-stop during the approach is honoured.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scdm.errors import InputError
from scdm.hardware.approach import APPROACH_SHARE, approach_targets
from scdm.hardware.clock import SteppedClock
from scdm.hardware.sim import SimController
from scdm.hardware.trajectory import trajectory_targets
from tests._helpers import run_until, wait_for
from tests.test_controllers import wave

RELATIVE = 1e-9
"""Slack for rounding in the limit checks: the profile itself meets the limits exactly."""


def speeds_and_accels(
    start: np.ndarray, targets: np.ndarray, period: float
) -> tuple[np.ndarray, np.ndarray]:
    """Speeds of each period and their changes, from rest at ``start`` to rest at the end."""
    positions = np.vstack([start, targets, targets[-1]])
    speed = np.diff(positions, axis=0) / period
    accel = np.diff(np.vstack([np.zeros_like(start), speed]), axis=0) / period
    return speed, accel


def minimum_time(distance: np.ndarray, speed: np.ndarray, accel: np.ndarray) -> float:
    """The continuous rest-to-rest time of the straight move at the shared limits."""
    moving = distance > 0
    with np.errstate(over="ignore"):  # a denormal distance: an infinite ratio, no bound
        v = APPROACH_SHARE * np.min(speed[moving] / distance[moving])
        a = APPROACH_SHARE * np.min(accel[moving] / distance[moving])
    return 2.0 * math.sqrt(1.0 / a) if v >= math.sqrt(a) else 1.0 / v + v / a  # v^2 / a >= 1


gaps = st.integers(1, 13).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(-500.0, 500.0), min_size=n, max_size=n),
        st.lists(st.floats(-500.0, 500.0), min_size=n, max_size=n),
        st.lists(st.floats(1.0, 500.0), min_size=n, max_size=n),
        st.lists(st.floats(1.0, 5000.0), min_size=n, max_size=n),
    )
)


@given(gaps, st.sampled_from([0.001, 0.005, 0.02]))
def test_the_approach_is_straight_and_within_the_limits_from_rest_to_rest(
    gap: tuple[list[float], ...], period: float
) -> None:
    start, goal, speed, accel = (np.array(v) for v in gap)
    targets = approach_targets(
        start, goal, speed_limits=speed, acceleration_limits=accel, period=period
    )
    assert targets.ndim == 2 and targets.shape[1] == len(start) and len(targets) >= 1
    np.testing.assert_array_equal(targets[-1], goal)
    moving_speed, moving_accel = speeds_and_accels(start, targets, period)
    # Rounding of the positions (a sum over the targets), as a speed and an acceleration.
    rounding = 64 * np.finfo(float).eps * len(targets) * (1 + np.abs(targets).max())
    assert np.all(
        np.abs(moving_speed) <= APPROACH_SHARE * speed * (1 + RELATIVE) + rounding / period
    )
    assert np.all(
        np.abs(moving_accel) <= APPROACH_SHARE * accel * (1 + RELATIVE) + rounding / period**2
    )
    distance = goal - start
    if np.any(distance != 0):
        widest = int(np.argmax(np.abs(distance)))
        progress = (targets[:, widest] - start[widest]) / distance[widest]
        np.testing.assert_allclose(  # on the line from start to goal
            targets, start + progress[:, None] * distance, atol=1e-9 * (1 + np.abs(distance).max())
        )
        assert np.all(np.diff(progress) >= -1e-12), "never backwards"
        # Not a crawl: the discrete profile is within two periods of the continuous optimum.
        fastest = minimum_time(np.abs(distance), speed, accel)
        assert len(targets) * period <= fastest + 2 * period + 1e-9


def test_no_gap_is_one_target_at_the_goal() -> None:
    here = np.array([1.0, 2.0, 3.0])
    targets = approach_targets(
        here, here, speed_limits=np.ones(3), acceleration_limits=np.ones(3), period=0.01
    )
    np.testing.assert_array_equal(targets, [here])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"goal": np.zeros(2)}, "goal"),
        ({"speed_limits": np.array([1.0, 0.0, 1.0])}, "speed_limits"),
        ({"acceleration_limits": np.array([1.0, -1.0, 1.0])}, "acceleration_limits"),
        ({"period": 0.0}, "period"),
        ({"share": 1.5}, "share"),
        ({"start": np.array([0.0, math.nan, 0.0])}, "start"),
    ],
)
def test_bad_input_names_the_field(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {
        "start": np.zeros(3),
        "goal": np.ones(3),
        "speed_limits": np.ones(3),
        "acceleration_limits": np.ones(3),
        "period": 0.01,
    }
    args.update(kwargs)
    with pytest.raises(InputError) as caught:
        approach_targets(**args)  # type: ignore[arg-type]
    assert caught.value.problems[0].field == (field,)


class Recording(SimController):
    """The simulated controller, keeping every target it sends with its duration."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.sent: list[tuple[int, np.ndarray, float]] = []

    def _send(self, index: int, positions: np.ndarray, duration: float) -> str | None:
        self.sent.append((index, positions.copy(), duration))
        return super()._send(index, positions, duration)


def off_the_first_sample(traj, offset_mm: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The plan's first actuator pose with every cable ``offset_mm`` longer and the drum turned."""
    first = trajectory_targets(traj).positions[0].copy()
    first[:-1] += offset_mm
    first[-1] += 0.02
    return first


@given(st.floats(0.5, 40.0))
def test_a_robot_off_the_first_sample_is_brought_there_within_the_limits(offset: float) -> None:
    traj = wave(samples=75, links=3)
    start = off_the_first_sample(traj, offset)
    with Recording(initial=start) as controller:
        controller.connect()
        controller.load(traj)
        controller.start()
        status = controller.wait(30.0)
        assert status.state == "finished", status.reason
    first = trajectory_targets(traj).positions[0]
    approach = [p for i, p, _ in controller.sent if i == 0]
    np.testing.assert_array_equal(approach[-1], first)
    assert all(d == pytest.approx(traj.period) for _, _, d in controller.sent)
    speed, accel = speeds_and_accels(start, np.array(approach), traj.period)
    n = traj.n_links
    speed_limits = traj.cables.actuator_speed_limits(n)
    accel_limits = traj.cables.actuator_acceleration_limits(n)
    assert np.all(np.abs(speed) <= APPROACH_SHARE * speed_limits * (1 + RELATIVE))
    assert np.all(np.abs(accel) <= APPROACH_SHARE * accel_limits * (1 + RELATIVE))
    assert len(approach) > 1, "a gap this wide takes more than one period"


@contextmanager
def approaching(traj, sent: int, *, clock: SteppedClock | None = None) -> Iterator[Recording]:  # type: ignore[no-untyped-def]
    """A controller 40 mm off ``traj``'s first sample, started, approaching it: in real time,
    or with its periods on ``clock`` (the robot's time as the test says, on any machine).

    Yields once the approach has sent ``sent`` targets (or 10 s passed: the test's own
    checks then say what went wrong).
    """
    initial = off_the_first_sample(traj, 40.0)
    with Recording(initial=initial, realtime=clock is None, clock=clock) as controller:
        controller.connect()
        controller.load(traj)
        controller.start()
        if clock is not None:
            assert wait_for(lambda: clock.waiting() > 0, 20.0)
            run_until(clock, lambda: len(controller.sent) >= sent, limit=10.0, step=traj.period)
        deadline = time.monotonic() + 10.0
        while len(controller.sent) < sent and time.monotonic() < deadline:
            time.sleep(0.005)
        yield controller


def test_an_estop_during_the_approach_sends_nothing_more() -> None:
    traj = wave(samples=75, links=3)
    clock = SteppedClock()
    with approaching(traj, sent=3, clock=clock) as controller:
        controller.emergency_stop("test")
        count = len(controller.sent)
        clock.advance(0.3)  # 15 periods the worker sees the stop in: nothing more is sent
        assert controller.status().state in ("estopped", "estop_unconfirmed")
        assert len(controller.sent) == count
        assert all(i == 0 for i, _, _ in controller.sent), "the plan never started"


def test_a_pause_during_the_approach_plans_it_again_from_rest() -> None:
    """The drives come to rest during the pause (0.3 s of the controller's clock)."""
    traj = wave(samples=75, links=3)
    clock = SteppedClock()
    with approaching(traj, sent=5, clock=clock) as controller:
        controller.pause()
        clock.advance(0.3)  # the drives come to rest where they are held
        assert controller.actuators is not None
        held = controller.actuators.positions
        before = len(controller.sent)
        controller.resume()
        assert wait_for(lambda: clock.waiting() > 0, 20.0)
        finished = run_until(clock, lambda: controller.status().state != "running",
                             limit=30.0, step=traj.period)  # fmt: skip
        status = controller.status()
        assert finished and status.state == "finished", status.reason
    resumed = np.array([p for i, p, _ in controller.sent[before:] if i == 0])
    limits = traj.cables.actuator_acceleration_limits(traj.n_links)
    # From rest again: the first step after the pause accelerates from zero speed.
    first_step = np.abs(resumed[0] - held)
    assert np.all(first_step <= APPROACH_SHARE * limits * traj.period**2 + 1e-3)
