"""Typed numbers apply once: a browser's value is committed when its field goes quiet.

viser 1.1.1's client sends a number, vector or slider input's whole value on
every change (``setValue`` in its ``GuiComponentContextProvider``): each
keystroke of a typed number ("1", "10", "105", "1050"), each arrow step and
each step of a slider drag, at most one message per 50 ms (its throttled
sender keeps the latest). It sends nothing when a field loses focus or Enter
is pressed: there is no commit signal to wait for. So the rule is:

- A value from a browser is *pending* until that browser has sent no newer
  value for the same input for :data:`QUIET_S` seconds; then its latest value
  is applied, once (one undo step for an edit).
- Another request that needs the state (a click, a selection, a drag) first
  commits what is pending (:meth:`Commits.flush`), as a field losing focus
  does in a desktop toolkit, so a button acts on what was typed.
- A value the server sets itself (no client) is applied at once.
- :meth:`Commits.submit` also tells whether values arrive as a *stream*
  (less than :data:`STREAM_GAP_S` apart: a slider being dragged, sent at the
  throttle's pace, which no one types at); the caller may show such values
  at once as a preview when that commits nothing (the head in edit mode),
  and must not when it would (a Live target for the robot).

The step-move inputs (step length, alpha, beta) apply nothing when they
change: "Append step" reads them, so they need no commit.

While a value is pending the server must not write that input (a redraw
would overwrite what the person is typing): see :meth:`Commits.pending`.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

from scdm.hardware import SteppedClock, clock_reading

QUIET_S = 0.6
"""Seconds without a newer value after which a typed value is committed.

Longer than the pause between keystrokes of someone typing a number, short
enough to feel like Enter."""
STREAM_GAP_S = 0.1
"""Values closer than this come from a drag (viser sends one per 50 ms while dragging)."""


@dataclasses.dataclass
class _Pending:
    value: Any
    apply: Callable[[Any], None]
    due: float


class Commits:
    """Pending browser values of the app's inputs, each applied once when committed.

    Args:
        quiet: seconds of quiet that commit a value.
        on_error: called with the exception when applying a value raises
            (applying runs on this object's thread, where nothing may raise).
        clock: time the quiet on this virtual clock (a test moves it), not the
            wall clock. Its thread then waits on the clock for the next value due
            and leaves it while nothing is pending.
    """

    def __init__(
        self,
        *,
        quiet: float = QUIET_S,
        on_error: Callable[[Exception], None] | None = None,
        clock: SteppedClock | None = None,
    ) -> None:
        self.quiet = quiet
        self._on_error = on_error
        self._clock = clock
        self._cond = threading.Condition()
        self._applying = threading.RLock()  # a flush waits for a commit being applied
        self._pending: dict[tuple[str, object], _Pending] = {}
        self._last: dict[tuple[str, object], float] = {}
        self._thread: threading.Thread | None = None
        self._closed = False

    def now(self) -> float:
        """The reading of the clock the quiet is timed on (s)."""
        return clock_reading(self._clock)

    def submit(self, name: str, client: object, value: Any, apply: Callable[[Any], None]) -> bool:
        """Record ``client``'s latest ``value`` of input ``name``; ``apply(value)`` once it commits.

        Returns:
            True when this value follows the previous one of the same input
            and client by less than :data:`STREAM_GAP_S` (a drag).
        """
        key = (name, client)
        now = self.now()
        with self._cond:
            if self._closed:
                return False
            last = self._last.get(key)
            self._last[key] = now
            self._pending[key] = _Pending(value, apply, now + self.quiet)
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._run, name="scdm-app-commits", daemon=True
                )
                self._thread.start()
            self._cond.notify_all()
        return last is not None and now - last < STREAM_GAP_S

    def pending(self, name: str) -> bool:
        """True while some browser's value of input ``name`` waits to be committed."""
        with self._cond:
            return any(key[0] == name for key in self._pending)

    def flush(self, *names: str) -> None:
        """Commit now every pending value (of the inputs ``names``; all when none are given)."""
        with self._applying:
            with self._cond:
                keys = [k for k in self._pending if not names or k[0] in names]
                items = sorted((self._pending.pop(k) for k in keys), key=lambda p: p.due)
            self._apply(items)

    def close(self) -> None:
        """Forget what is pending and stop the thread."""
        with self._cond:
            self._closed = True
            self._pending.clear()
            self._cond.notify_all()
        if self._clock is not None:
            self._clock.wake()
        if self._thread is not None:
            self._thread.join(2.0)

    def _run(self) -> None:
        while True:
            due = self._next_due()
            if due is None:
                return
            self._wait_until(due)
            if self._clock is not None and self._clock.closed:
                return  # the virtual time is over: nothing comes due any more
            with self._applying:
                with self._cond:
                    if self._closed:
                        return
                    now = self.now()
                    keys = [k for k, p in self._pending.items() if p.due <= now]
                    items = sorted((self._pending.pop(k) for k in keys), key=lambda p: p.due)
                self._apply(items)

    def _next_due(self) -> float | None:
        """The earliest due time, once something is pending; None once closed."""
        with self._cond:
            while not self._closed and not self._pending:
                if self._clock is not None:
                    self._clock.leave()  # nothing to wait for on it until the next submit
                self._cond.wait()
            if self._closed:
                return None
            return min(p.due for p in self._pending.values())

    def _wait_until(self, due: float) -> None:
        # On the wall clock every submit wakes the wait and the earliest due is taken
        # again: a quiet shortened meanwhile makes a later value due sooner. On a virtual
        # clock the quiet is the same for the wait (a later submit is due later still);
        # a flush leaves nothing due, and the loop then waits for what is pending next.
        if self._clock is not None:
            self._clock.wait_until(due, stop=lambda: self._closed)
            return
        with self._cond:
            while not self._closed:
                due = min((p.due for p in self._pending.values()), default=due)
                left = due - time.monotonic()
                if left <= 0:
                    return
                self._cond.wait(left)

    def _apply(self, items: list[_Pending]) -> None:
        for item in items:
            try:
                item.apply(item.value)
            except Exception as exc:  # reported, never raised into the thread's death
                if self._on_error is not None:
                    self._on_error(exc)


__all__ = ["QUIET_S", "STREAM_GAP_S", "Commits"]
