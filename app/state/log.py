"""The app's log: every message it showed, kept after the notification closed (no viser here).

Notifications close after a few seconds and the browser keeps none of them;
a refused send, an unusable upload, an e-stop or a dead-man brake must still
be readable afterwards, with its time. The log keeps the last
:data:`LOG_ENTRIES` messages; the Log panel draws them.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
from collections.abc import Callable

LOG_ENTRIES = 200
"""Messages kept (older ones are dropped)."""
MAX_BODY_CHARS = 600
"""Characters of a message body kept in the log."""


@dataclasses.dataclass(frozen=True)
class LogEntry:
    """One logged message.

    Attributes:
        time: when it was logged (``time.time()``, s).
        title: the notification's title.
        body: its body (cut to :data:`MAX_BODY_CHARS`).
        error: it was shown as an error.
    """

    time: float
    title: str
    body: str
    error: bool


Listener = Callable[[tuple[LogEntry, ...]], None]


class EventLog:
    """The last :data:`LOG_ENTRIES` messages, oldest first (any thread).

    Args:
        on_change: called with every entry (oldest first) after each change,
            under the log's lock, so that whoever draws it draws the changes in order.
        clock: the wall clock stamping entries.
    """

    def __init__(
        self, *, on_change: Listener | None = None, clock: Callable[[], float] = time.time
    ) -> None:
        self._lock = threading.Lock()
        self._entries: collections.deque[LogEntry] = collections.deque(maxlen=LOG_ENTRIES)
        self._on_change = on_change
        self._clock = clock

    @property
    def entries(self) -> tuple[LogEntry, ...]:
        """Every kept entry, oldest first."""
        with self._lock:
            return tuple(self._entries)

    def add(self, title: str, body: str, *, error: bool = False) -> None:
        """Append one message."""
        entry = LogEntry(self._clock(), str(title), str(body)[:MAX_BODY_CHARS], bool(error))
        with self._lock:
            self._entries.append(entry)
            self._changed()

    def reset(self) -> None:
        """Forget every message."""
        with self._lock:
            self._entries.clear()
            self._changed()

    def texts(self) -> list[str]:
        """The logged messages as ``title: body`` lines, oldest first."""
        return [f"{e.title}: {e.body}" for e in self.entries]

    def _changed(self) -> None:
        if self._on_change is not None:
            self._on_change(tuple(self._entries))


__all__ = ["LOG_ENTRIES", "MAX_BODY_CHARS", "EventLog", "LogEntry"]
