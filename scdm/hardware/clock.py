"""A virtual clock that moves only when told: a real-time loop driven period by period.

A control loop paced by :class:`~scdm.hardware.sim.SimController` on a
:class:`SteppedClock` waits for each deadline as it would on the wall clock,
but the clock stands still until :meth:`SteppedClock.advance` moves it, and
then moves from one waiting deadline to the next, letting the loop run each
period before it goes on. What the loop does over a second of its time is then
the same on an idle machine and on one running six other jobs, and takes no
second of wall time: the way to test a loop's logic (its dead man, its
braking, its limits) without racing the wall clock.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

SETTLE_TIMEOUT = 30.0
"""Wall seconds :meth:`SteppedClock.advance` waits for the loop to reach its next deadline."""


class SteppedClock:
    """Virtual seconds, advanced by a driver, waited for by the loops it paces.

    Args:
        start: the clock's first reading (s).
    """

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)
        self._waiters: list[tuple[float, threading.Thread]] = []
        self._left: set[threading.Thread] = set()  # paced threads done until they wait again
        self._cond = threading.Condition()
        self._closed = False

    def now(self) -> float:
        """The clock's reading (s)."""
        with self._cond:
            return self._now

    @property
    def closed(self) -> bool:
        """True once :meth:`close` released every waiter for good."""
        with self._cond:
            return self._closed

    def waiting(self) -> int:
        """How many loops wait on the clock now (a driver waits for one before advancing)."""
        with self._cond:
            return len(self._waiters)

    def wait_until(self, deadline: float, *, stop: Callable[[], bool] | None = None) -> None:
        """Block the calling (loop) thread until the clock reads ``deadline`` (or is closed).

        Args:
            deadline: the reading to wait for (s).
            stop: also return once this is true, looked at whenever the clock moves
                and on :meth:`wake` (a loop being shut down; it must not take a lock
                that a caller of :meth:`wake` may hold).
        """
        entry = (float(deadline), threading.current_thread())
        with self._cond:
            self._left.discard(entry[1])
            self._waiters.append(entry)
            self._cond.notify_all()
            try:
                while self._now < deadline and not self._closed and not (stop and stop()):
                    self._cond.wait()
            finally:
                self._waiters.remove(entry)
                self._cond.notify_all()

    def advance(self, seconds: float, *, timeout: float = SETTLE_TIMEOUT) -> None:
        """Move the clock on by ``seconds``, one waiting deadline at a time.

        At each deadline reached the loop waiting for it is released, and the
        clock waits (in wall time, up to ``timeout``) until that loop waits
        again for a later deadline, has left the clock (:meth:`leave`: its run
        is over or paused), or its thread has ended, before it goes on. The
        clock then reads exactly its start plus ``seconds``; with no loop
        waiting at all it moves there at once.

        Raises:
            TimeoutError: a released loop neither waited again nor ended within
                ``timeout`` wall seconds.
        """
        with self._cond:
            target = self._now + float(seconds)
            while self._waiters:
                first, thread = min(self._waiters, key=lambda entry: entry[0])
                if first > target:
                    break
                self._now = max(self._now, first)
                self._cond.notify_all()
                if not self._settle(thread, timeout):
                    raise TimeoutError(f"the loop did not wait again after {self._now:.6f} s")
            self._now = max(self._now, target)
            self._cond.notify_all()

    def _settle(self, released: threading.Thread, timeout: float) -> bool:
        """Wait (holding the condition) until every waiter's deadline is later than now and
        the released thread waits again or has ended; False after ``timeout`` wall seconds."""
        deadline = time.monotonic() + timeout

        def settled() -> bool:
            if any(when <= self._now for when, _ in self._waiters):
                return False
            if not released.is_alive() or released in self._left:
                return True
            return any(t is released for _, t in self._waiters)

        while not settled():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self._cond.wait(min(left, 0.005))  # a thread ending notifies no one: look again
        return True

    def leave(self) -> None:
        """Say, from a paced thread, that it will not wait again until its next run."""
        with self._cond:
            self._left.add(threading.current_thread())
            self._cond.notify_all()

    def wake(self) -> None:
        """Have every waiter look at its ``stop`` again (without moving the clock)."""
        with self._cond:
            self._cond.notify_all()

    def close(self) -> None:
        """Release every waiter for good (the clock's loop is being shut down)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()


def clock_reading(clock: SteppedClock | None) -> float:
    """``clock``'s reading (s), or the wall clock's monotonic seconds when there is none."""
    return time.monotonic() if clock is None else clock.now()


__all__ = ["SteppedClock", "clock_reading"]
