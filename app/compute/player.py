"""Playback: uncoiling and coiling back along the planned motion in (scaled) real time.

The player only moves the head: every tick it turns elapsed time into a
head sliding length (along the R-SCP trajectory's timing when there is one,
else at ``v_max``) and hands it to the app like a slider move, so playback,
scrubbing and dragging all go through the same latest-request-wins worker.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Literal

from scdm.hardware import SteppedClock, clock_reading

from .motion import Motion

Direction = Literal["uncoil", "coil back"]
LoopMode = Literal["off", "repeat", "back and forth"]
TICK = 1.0 / 30.0
"""Seconds between playback ticks."""


class Player:
    """A thread that moves the head while playing.

    Args:
        get_motion: the current planned motion, or None while none is planned.
        get_head: the current head sliding length (mm).
        get_limits: ``(path_length, v_max)``, used without a motion.
        set_head: moves the head (mm); called from the player's thread.
        on_stop: called when playback ends by itself (reached an end, no loop).
        clock: tick on this virtual clock (a test moves it), not the wall clock.
    """

    def __init__(
        self,
        *,
        get_motion: Callable[[], Motion | None],
        get_head: Callable[[], float],
        get_limits: Callable[[], tuple[float, float]],
        set_head: Callable[[float], None],
        on_stop: Callable[[], None],
        clock: SteppedClock | None = None,
    ) -> None:
        self._get_motion = get_motion
        self._get_head = get_head
        self._get_limits = get_limits
        self._set_head = set_head
        self._on_stop = on_stop
        self._clock = clock
        self.speed = 1.0
        self.direction: Direction = "uncoil"
        self.loop: LoopMode = "off"
        self._playing = threading.Event()
        self._stopped = False
        self._t: float | None = None
        self._last_set = -1.0
        self._thread = threading.Thread(target=self._run, name="scdm-app-player", daemon=True)
        self._thread.start()

    @property
    def playing(self) -> bool:
        return self._playing.is_set()

    def play(self) -> None:
        """Start from the current head length (from the far end if already there)."""
        length, _ = self._get_limits()
        head = self._get_head()
        if self.direction == "uncoil" and head >= length - 1e-6:
            self._set_head(0.0)
        elif self.direction == "coil back" and head <= 1e-6:
            self._set_head(length)
        self._playing.set()

    def pause(self) -> None:
        self._playing.clear()

    def close(self) -> None:
        self._stopped = True
        self._playing.set()
        if self._clock is not None:
            self._clock.wake()
        self._thread.join(2.0)

    def _now(self) -> float:
        return clock_reading(self._clock)

    def _run(self) -> None:
        last = self._now()
        while True:
            if not self._playing.is_set():
                if self._clock is not None:
                    self._clock.leave()  # paused: not ticking on the clock
                self._playing.wait()
                last = self._now()
            if self._stopped:
                return
            if self._clock is None:
                time.sleep(TICK)
            else:
                self._clock.wait_until(last + TICK, stop=lambda: self._stopped)
            if self._stopped or (self._clock is not None and self._clock.closed):
                return
            now = self._now()
            dt, last = min(now - last, 0.25), now
            if self._playing.is_set():
                self._advance(dt)

    def _advance(self, dt: float) -> None:
        length, v_max = self._get_limits()
        motion = self._get_motion()
        head = min(max(self._get_head(), 0.0), length)
        sign = 1.0 if self.direction == "uncoil" else -1.0
        if motion is not None and motion.duration > 0:
            if self._t is None or abs(head - self._last_set) > 1e-6:
                self._t = motion.time_at(head)  # the user moved the head: follow it
            t0, t1 = float(motion.t[0]), float(motion.t[-1])
            self._t = min(max(self._t + sign * dt * self.speed, t0), t1)
            new = motion.head_at(self._t)
            at_end = self._t >= t1 if sign > 0 else self._t <= t0
        else:
            self._t = None
            new = head + sign * v_max * dt * self.speed
            at_end = new >= length if sign > 0 else new <= 0.0
        new = min(max(new, 0.0), length)
        self._last_set = new
        self._set_head(new)
        if at_end:
            self._at_end()

    def _at_end(self) -> None:
        if self.loop == "back and forth":
            self.direction = "coil back" if self.direction == "uncoil" else "uncoil"
        elif self.loop == "repeat":
            length, _ = self._get_limits()
            self._t = None
            self._set_head(0.0 if self.direction == "uncoil" else length)
        else:
            self._playing.clear()
            self._on_stop()
