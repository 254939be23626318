"""The stepped clock: a paced loop runs exactly the periods its driver asks for."""

from __future__ import annotations

import threading

import pytest

from scdm.hardware import ControllerError, SimController, SteppedClock
from tests._helpers import wait_for

PERIOD = 0.02


def _paced(
    clock: SteppedClock, ticks: list[float], *, stop_after: int | None = None
) -> threading.Thread:
    """A loop waiting for every period's deadline, recording the clock at each wake-up."""

    def run() -> None:
        deadline = clock.now()
        while stop_after is None or len(ticks) < stop_after:
            deadline += PERIOD
            clock.wait_until(deadline)
            if clock.now() < deadline:  # closed
                return
            ticks.append(clock.now())

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    assert wait_for(lambda: clock.waiting() == 1, 10.0)
    return thread


def test_advance_runs_each_period_once_and_ends_on_the_time_asked() -> None:
    clock = SteppedClock()
    ticks: list[float] = []
    _paced(clock, ticks)
    clock.advance(0.1)
    assert ticks == pytest.approx([0.02, 0.04, 0.06, 0.08, 0.1])
    assert clock.now() == pytest.approx(0.1)
    clock.advance(0.013)  # short of the next deadline: nothing runs, the clock moves
    assert len(ticks) == 5 and clock.now() == pytest.approx(0.113)
    clock.advance(0.007)
    assert len(ticks) == 6
    clock.close()


def test_a_loop_that_ends_lets_the_clock_go_on_and_no_loop_moves_it_at_once() -> None:
    clock = SteppedClock()
    ticks: list[float] = []
    thread = _paced(clock, ticks, stop_after=3)
    clock.advance(1.0)  # the loop ends after its third period: the clock does not wait for it
    assert ticks == pytest.approx([0.02, 0.04, 0.06]) and clock.now() == pytest.approx(1.0)
    thread.join(5.0)
    assert not thread.is_alive()
    clock.advance(2.0)
    assert clock.now() == pytest.approx(3.0)


def test_a_loop_that_neither_waits_again_nor_ends_is_a_timeout() -> None:
    clock = SteppedClock()
    release = threading.Event()

    def stuck() -> None:
        clock.wait_until(PERIOD)
        release.wait(10.0)  # busy elsewhere, alive, not waiting on the clock

    threading.Thread(target=stuck, daemon=True).start()
    assert wait_for(lambda: clock.waiting() == 1, 10.0)
    with pytest.raises(TimeoutError, match="did not wait again"):
        clock.advance(0.1, timeout=0.2)
    release.set()


def test_a_simulated_controller_keeps_the_stepped_clocks_time() -> None:
    with pytest.raises(ControllerError, match="clock"):
        SimController(realtime=True, clock=SteppedClock())
    clock = SteppedClock(start=5.0)
    controller = SimController(clock=clock)
    assert controller.now() == pytest.approx(5.0)
    clock.advance(0.5)  # nobody waits: the controller's time moves with the clock's
    assert controller.now() == pytest.approx(5.5)
