"""A gizmo's start, updates and end handled in the order the browser sent them.

viser runs a synchronous callback on its pool of 32 threads and does not wait
for it, so the phases of one drag can run at once and out of order: an
update that runs after its drag's end moves the point once the drag is over
(a burst of start, update and end in the hostile-pose test showed it).
:class:`InOrder` gives viser an async callback instead: on the event loop, in
message order, it copies what the event says at that moment (the phase, the
handle's pose, the browser) and queues it; one thread of its own runs the
app's handler on each copy in turn.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from collections.abc import Callable
from typing import Any


@dataclasses.dataclass(frozen=True)
class Pose:
    """A transform handle's pose as one message left it (the handler's ``event.target``)."""

    name: str
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]


@dataclasses.dataclass(frozen=True)
class GizmoEvent:
    """One phase of a drag, as viser's event said it when its message arrived."""

    phase: str
    client_id: int | None
    client: Any
    target: Pose


class InOrder:
    """Run ``handler`` on a transform handle's events one at a time, in arrival order.

    Args:
        handler: called with each :class:`GizmoEvent` on this object's thread.
        name: the thread's name.
    """

    def __init__(self, handler: Callable[[GizmoEvent], None], *, name: str) -> None:
        self._handler = handler
        self._queue: queue.Queue[GizmoEvent | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    async def submit(self, event: Any) -> None:
        """viser's callback (async, so it runs on the event loop in message order)."""
        self.put(event)

    def put(self, event: Any) -> None:
        """Queue ``event`` as it is now (what :meth:`submit` does, for a caller off the loop)."""
        handle = event.target
        pose = Pose(
            name=str(handle.name),
            position=tuple(float(v) for v in handle.position),  # type: ignore[arg-type]
            wxyz=tuple(float(v) for v in handle.wxyz),  # type: ignore[arg-type]
        )
        client_id = getattr(event, "client_id", None)
        client = getattr(event, "client", None)
        self._queue.put(GizmoEvent(str(event.phase), client_id, client, pose))

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until every event queued so far is handled (False on timeout)."""
        deadline = time.monotonic() + timeout
        with self._queue.all_tasks_done:
            while self._queue.unfinished_tasks:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._queue.all_tasks_done.wait(remaining)
        return True

    def close(self) -> None:
        """End the thread once the events queued before are handled."""
        self._queue.put(None)

    def _run(self) -> None:
        while True:
            event = self._queue.get()
            try:
                if event is None:
                    return
                self._handler(event)  # the handler reports its own errors
            finally:
                self._queue.task_done()


__all__ = ["GizmoEvent", "InOrder", "Pose"]
