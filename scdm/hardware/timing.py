"""The control loop's period: what each period cost the host, and which periods overran.

A loop that drives a robot must keep its period: target k is due at
``t0 + k T``. The streaming controller wakes at each deadline, does the
period's work (the caller's next sample, the guard, the send, a
measurement), and sleeps until the next deadline. When the work ends after
that deadline, the next target goes out late and the drives, which were
told to arrive in T, stand still in between: stop-and-go motion that no
planner bounded. Such a period is an *overrun*; it is counted here and
reported (the run's report, the app's status), never silently absorbed.
The schedule then restarts from the late moment, as ros2_control's loop
does: catching up would send the next targets back to back, faster than
the plan's timing, so the run is longer by exactly the time lost, which the
figures say (``lost``).

Work is measured per period in wall time (what decides an overrun) and in
the loop thread's CPU time (what the host spends, whatever else runs).
Lateness is measured on the controller's own clock, so a virtual clock
(a simulation stepped as fast as possible) never overruns.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time

import numpy as np

KEPT_PERIODS = 65_536
"""Per-period work figures kept for the statistics (the newest ones; about 22 min at 50 Hz)."""


@dataclasses.dataclass(frozen=True)
class PeriodStats:
    """What the periods of one run cost and how many overran.

    Attributes:
        period: the control period T (s).
        periods: periods measured (each from a wake-up to the next sleep).
        overruns: periods whose work ended after the next target was due.
        worst_late: the most a target was sent after it was due (s; 0 if none).
        lost: the time all overruns added to the run (s): their lateness summed.
        work_median, work_p99, work_max: wall time of a period's work (s).
        cpu_median, cpu_p99, cpu_max: the loop thread's CPU time per period (s).
    """

    period: float
    periods: int
    overruns: int
    worst_late: float
    lost: float
    work_median: float
    work_p99: float
    work_max: float
    cpu_median: float
    cpu_p99: float
    cpu_max: float

    def __str__(self) -> str:
        ms = 1e3
        late = (
            f" (worst {self.worst_late * ms:.1f} ms late, {self.lost * ms:.1f} ms lost in all)"
            if self.overruns
            else ""
        )
        return (
            f"{self.periods} periods of {self.period * ms:g} ms: host work median "
            f"{self.work_median * ms:.2f} ms, p99 {self.work_p99 * ms:.2f} ms, max "
            f"{self.work_max * ms:.2f} ms; {self.overruns} overruns{late}"
        )

    def to_dict(self) -> dict[str, float | int]:
        """The figures in milliseconds, for JSON reports."""
        ms = 1e3
        return {
            "period_ms": self.period * ms,
            "periods": self.periods,
            "overruns": self.overruns,
            "worst_late_ms": self.worst_late * ms,
            "lost_ms": self.lost * ms,
            "work_median_ms": self.work_median * ms,
            "work_p99_ms": self.work_p99 * ms,
            "work_max_ms": self.work_max * ms,
            "cpu_median_ms": self.cpu_median * ms,
            "cpu_p99_ms": self.cpu_p99 * ms,
            "cpu_max_ms": self.cpu_max * ms,
        }


class PeriodMeter:
    """Per-period work and overruns of one loop (thread-safe to read while the loop runs).

    The loop calls :meth:`woke` right after each sleep and :meth:`next_deadline`
    when its work is done, before it sleeps again.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.reset(0.0)

    def reset(self, period: float) -> None:
        """Forget every period (a new run with control period ``period``)."""
        with self._lock:
            self._period = period
            self._work: collections.deque[float] = collections.deque(maxlen=KEPT_PERIODS)
            self._cpu: collections.deque[float] = collections.deque(maxlen=KEPT_PERIODS)
            self._overruns = 0
            self._worst_late = 0.0
            self._lost = 0.0
            self._woke: tuple[float, float] | None = None

    def woke(self) -> None:
        """A period's work begins now."""
        self._woke = (time.perf_counter(), time.thread_time())

    def next_deadline(self, deadline: float, period: float, now: float) -> float:
        """When the next target is due, after the one due at ``deadline``; counts an overrun.

        Args:
            deadline: when the period that just ended began (controller clock, s).
            period: its length (s).
            now: the controller clock now, with the period's work done.

        Returns:
            ``deadline + period``, or ``now`` when that has passed already (an
            overrun: counted, its lateness added to ``lost``, and the schedule
            restarts from now rather than send the next targets back to back).
        """
        due = deadline + period
        late = now - due
        woke, self._woke = self._woke, None
        with self._lock:
            if woke is not None:
                self._work.append(time.perf_counter() - woke[0])
                self._cpu.append(time.thread_time() - woke[1])
            if late > 0.0:
                self._overruns += 1
                self._worst_late = max(self._worst_late, late)
                self._lost += late
        return now if late > 0.0 else due

    @property
    def overruns(self) -> int:
        with self._lock:
            return self._overruns

    @property
    def worst_late(self) -> float:
        with self._lock:
            return self._worst_late

    def stats(self) -> PeriodStats | None:
        """The figures so far; None before the first measured period."""
        with self._lock:
            if not self._work:
                return None
            work, cpu = np.array(self._work), np.array(self._cpu)
            overruns, worst, period = self._overruns, self._worst_late, self._period
            lost = self._lost
        w50, w99 = np.percentile(work, [50.0, 99.0])
        c50, c99 = np.percentile(cpu, [50.0, 99.0])
        return PeriodStats(
            period=period,
            periods=int(work.size),
            overruns=overruns,
            worst_late=worst,
            lost=lost,
            work_median=float(w50),
            work_p99=float(w99),
            work_max=float(work.max()),
            cpu_median=float(c50),
            cpu_p99=float(c99),
            cpu_max=float(cpu.max()),
        )


__all__ = ["KEPT_PERIODS", "PeriodMeter", "PeriodStats"]
