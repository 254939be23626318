"""One compute thread where the latest request wins.

GUI callbacks never compute: they change the editing state under the app's
lock and call :meth:`LatestWorker.poke`. The worker thread wakes, takes a
snapshot of the state and draws it. Pokes that arrive while it computes
collapse into one, so a fast drag never queues work: after each frame the
worker draws the newest state, skipping every state in between.

When nothing is pending, the worker runs the *background* job (the
whole-path analysis for the plots and the problem list); the job gets a
``should_stop`` function and returns early once a new poke arrives.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable

FrameJob = Callable[[], None]
BackgroundJob = Callable[[Callable[[], bool]], bool]


class LatestWorker:
    """A daemon thread running ``frame`` after every burst of pokes, ``background`` when idle.

    Args:
        frame: draws the current state; called once per burst of pokes.
        background: called while no poke is pending, with a ``should_stop``
            function; returns True when it has more to do (it is called again),
            False when it is done until the next poke.
        on_error: called with the traceback text when a job raises (the
            worker keeps running).
        name: the thread's name.
    """

    def __init__(
        self,
        *,
        frame: FrameJob,
        background: BackgroundJob | None = None,
        on_error: Callable[[str], None] | None = None,
        name: str = "scdm-app-worker",
    ) -> None:
        self._frame = frame
        self._background = background
        self._on_error = on_error
        self._cond = threading.Condition()
        self._pending = False
        self._busy = False
        self._background_done = True
        self._in_frame = False
        self._stopped = False
        self.pokes = 0
        self.frames = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def poke(self) -> None:
        """Ask for a new frame of the current state (cheap; never blocks on compute)."""
        with self._cond:
            self.pokes += 1
            self._pending = True
            self._background_done = False
            self._cond.notify_all()

    def pending(self) -> bool:
        """True when a poke arrived that no frame has answered yet."""
        return self._pending or self._stopped

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until every poke is answered and the background job is done (for tests)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._pending or self._busy or not self._background_done:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stopped:
                    return False
                self._cond.wait(remaining)
        return True

    def wait_frame(self, timeout: float = 10.0) -> bool:
        """Block until every poke so far is answered by a frame (background may still run)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._pending or (self._busy and self._in_frame):
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stopped:
                    return False
                self._cond.wait(remaining)
        return True

    def stop(self, timeout: float = 5.0) -> None:
        """End the thread (after the job it is running)."""
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    # -- thread ----------------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._stopped and not self._pending and self._background_done:
                    self._cond.wait()
                if self._stopped:
                    return
                run_frame = self._pending
                self._pending = False
                self._busy = True
                self._in_frame = run_frame
            more = False
            if run_frame:
                self._guarded(self._frame)
                self.frames += 1
                more = True
            elif self._background is not None:
                more = bool(self._guarded(lambda: self._background(self.pending)))  # type: ignore[misc]
            with self._cond:
                self._busy = False
                self._in_frame = False
                if run_frame:
                    # A frame may have changed what the background works on (a new path, a
                    # new scene): it runs again, even if it finished while the poke arrived.
                    self._background_done = self._background is None
                else:
                    self._background_done = not more or self._background is None
                self._cond.notify_all()

    def _guarded(self, job: Callable[[], object]) -> object:
        try:
            return job()
        except Exception:
            text = traceback.format_exc()
            if self._on_error is not None:
                try:
                    self._on_error(text)
                except Exception:
                    traceback.print_exc()
            else:
                traceback.print_exc()
            return False
