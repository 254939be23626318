"""The control loop keeps its period: overruns counted, never absorbed; telemetry off the loop.

Everything here runs on the simulated controller's virtual clock. A slow
device is a :class:`SimController` whose every send costs virtual time, so
lateness is exact and the tests do not depend on the machine's load.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scdm import Scene
from scdm.hardware import streaming as streaming_module
from scdm.hardware.errors import ControllerError
from scdm.hardware.plans import plan_for_controller, sample_for_controller
from scdm.hardware.sim import SimController
from scdm.hardware.telemetry import Telemetry
from scdm.hardware.timing import PeriodMeter
from scdm.motion import FollowerModel, OnlineFollower, Target
from scdm.scene import app_scene_path
from tests.test_controllers import wave

PERIOD = 0.02


class SlowLink(SimController):
    """A simulated controller whose sends take time on its (virtual) clock.

    Every send costs ``cost`` seconds, and the sends numbered in ``slow`` (counting
    every send, approach targets included) ``extra`` seconds more.
    """

    def __init__(
        self, cost: float, *, slow: tuple[int, ...] = (), extra: float = 0.0, **kwargs: object
    ) -> None:
        super().__init__(realtime=False, **kwargs)  # type: ignore[arg-type]
        self.cost, self.slow, self.extra = cost, slow, extra
        self.sent_at: list[float] = []

    def _send(self, index: int, positions: np.ndarray, duration: float) -> str | None:
        cost = self.cost + (self.extra if len(self.sent_at) in self.slow else 0.0)
        self.sent_at.append(self._now())
        self._advance_to(self._now() + cost)
        return super()._send(index, positions, duration)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.floats(0.0, 3.0 * PERIOD), min_size=1, max_size=40))
def test_meter_counts_exactly_the_late_periods_and_the_time_they_lost(works: list[float]) -> None:
    """A period whose work outlasts T is one overrun, late by work - T; the schedule restarts
    there, so the run is longer by exactly the lateness summed (``lost``)."""
    meter = PeriodMeter()
    meter.reset(PERIOD)
    deadline, wakes = 0.0, []
    for work in works:
        wakes.append(deadline)
        meter.woke()
        deadline = meter.next_deadline(deadline, PERIOD, deadline + work)
    late = [w - PERIOD for w in works if w > PERIOD]
    assert meter.overruns == len(late)
    assert meter.worst_late == pytest.approx(max(late, default=0.0), abs=1e-12)
    # Each wake-up is one period after the last, or when the late work ended.
    expected = np.concatenate([[0.0], np.cumsum(np.maximum(works, PERIOD))[:-1]])
    np.testing.assert_allclose(wakes, expected, atol=1e-12)
    stats = meter.stats()
    assert stats is not None and stats.periods == len(works) and stats.overruns == len(late)
    assert stats.lost == pytest.approx(sum(late), abs=1e-12)
    assert deadline == pytest.approx(len(works) * PERIOD + stats.lost, abs=1e-12)


def _scene() -> Scene:
    return Scene.load(app_scene_path())


def _stream(controller: SimController, periods: int) -> None:
    scene = _scene()
    model = FollowerModel.from_scene(scene)
    follower = OnlineFollower(model, head_length=0.0)
    for _ in range(periods):
        controller.stream(sample_for_controller(follower.step(Target(300.0)), scene, model))


def test_a_streamed_run_on_time_has_no_overrun_and_its_targets_are_one_period_apart() -> None:
    with SlowLink(cost=0.2 * PERIOD) as controller:
        controller.connect()
        _stream(controller, 60)
        status = controller.status()
        assert status.overruns == 0 and status.worst_late == 0.0
        stats = controller.period_stats()
        assert stats is not None and stats.periods >= 59 and stats.overruns == 0
        np.testing.assert_allclose(np.diff(controller.sent_at), PERIOD, rtol=1e-9)


def test_one_late_period_is_counted_and_shifts_the_rest_by_what_it_lost() -> None:
    with SlowLink(cost=0.0, slow=(10,), extra=1.5 * PERIOD) as controller:
        controller.connect()
        _stream(controller, 40)
        status = controller.status()
        stats = controller.period_stats()
        assert status.overruns == 1 and stats is not None and stats.overruns == 1
        assert status.worst_late == pytest.approx(0.5 * PERIOD, rel=1e-6)
        assert stats.lost == pytest.approx(0.5 * PERIOD, rel=1e-6)
        assert "1 overruns (worst 10.0 ms late, 10.0 ms lost in all)" in str(stats)
        # Send 10 took 1.5 periods: every later target is half a period behind the start's
        # grid, none is sent early to catch up (no burst), and the rest keep the period.
        sent = np.array(controller.sent_at)
        grid = sent[0] + PERIOD * np.arange(sent.size)
        np.testing.assert_allclose(sent[:11], grid[:11], atol=1e-9)
        np.testing.assert_allclose(sent[11:], grid[11:] + 0.5 * PERIOD, atol=1e-9)


def test_a_device_slower_than_the_period_overruns_every_period_and_says_so() -> None:
    with SlowLink(cost=1.5 * PERIOD) as controller:
        controller.connect()
        _stream(controller, 30)
        status = controller.status()
        # Every period after the first target's overran by half a period.
        assert status.overruns >= 29
        assert status.worst_late == pytest.approx(0.5 * PERIOD, rel=1e-6)
        stats = controller.period_stats()
        assert stats is not None and stats.overruns == status.overruns
        assert f"{status.overruns} overruns" in str(stats)
        # The schedule restarts from the late send (no burst of catch-up targets).
        np.testing.assert_allclose(np.diff(controller.sent_at), 1.5 * PERIOD, rtol=1e-9)


def test_a_played_run_counts_its_overruns() -> None:
    traj = wave(samples=80, links=4)
    with SlowLink(cost=1.25 * PERIOD) as controller:
        controller.connect()
        status = controller.run(traj, timeout=30.0)
        assert status.state == "finished", status.reason
        assert status.overruns >= 79
        assert status.worst_late == pytest.approx(0.25 * PERIOD, rel=1e-6)
    with SlowLink(cost=0.1 * PERIOD) as controller:
        controller.connect()
        status = controller.run(traj, timeout=30.0)
        assert status.state == "finished" and status.overruns == 0
        np.testing.assert_allclose(np.diff(controller.sent_at), PERIOD, rtol=1e-9)


def test_a_new_run_starts_with_no_overruns() -> None:
    traj = wave(samples=40, links=4)
    with SlowLink(cost=1.5 * PERIOD) as controller:
        controller.connect()
        assert controller.run(traj, timeout=30.0).overruns > 0
        controller.cost = 0.0
        status = controller.run(traj, timeout=30.0)
        assert status.state == "finished" and status.overruns == 0


def test_streaming_never_runs_the_inverse_cable_model_and_telemetry_is_computed_on_request(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls = []
    original = streaming_module.telemetry_from_measurements

    def counted(*args: object, **kwargs: object) -> list[Telemetry]:
        calls.append(1)
        return original(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(streaming_module, "telemetry_from_measurements", counted)
    scene = _scene()
    model = FollowerModel.from_scene(scene)
    follower = OnlineFollower(model, head_length=0.0)
    with SimController(realtime=False, telemetry_every=1) as controller:
        controller.connect()
        for _ in range(40):
            controller.stream(sample_for_controller(follower.step(Target(300.0)), scene, model))
        assert calls == []  # 40 periods, every one measured, none converted
        first = controller.telemetry()
        again = controller.telemetry()
        assert first is not None and again is first and len(calls) == 1
        assert first.tracking_error < 5.0 and math.isfinite(first.tip_error)
        controller.stream(sample_for_controller(follower.step(Target(300.0)), scene, model))
        newer = controller.telemetry()
        assert newer is not None and newer is not first and len(calls) == 2


def test_a_follow_error_still_faults_the_streamed_run_without_the_cable_model() -> None:
    with SimController(realtime=False, telemetry_every=1, stuck=(36,)) as controller:
        controller.connect()
        with pytest.raises(ControllerError, match="drum is .* from its target"):
            _stream(controller, 400)
        assert controller.status().state == "fault"


def test_send_reports_its_periods() -> None:
    scene = _scene()
    traj = plan_for_controller(scene, start=0.0, stop=200.0)
    with SlowLink(cost=0.0) as controller:
        controller.connect()
        status = controller.run(traj, timeout=60.0)
        stats = controller.period_stats()
        assert status.state == "finished"
        assert stats is not None and stats.periods >= traj.n_samples - 1
        assert stats.overruns == 0 and stats.to_dict()["overruns"] == 0
