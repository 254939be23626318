"""The message log: every notification the app shows, kept in a panel that stays.

Notifications close after a few seconds and the browser keeps none of them;
a refused send or an unusable upload must still be readable afterwards. The
log keeps the last :data:`LOG_ENTRIES` messages (newest first) in a markdown
element, each with its UTC time and, for errors, a mark. Texts are escaped
(:func:`~scdm_app._markup.md_text`): titles and bodies may carry file names
or port names a browser sent.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time

import viser

from .._markup import md_text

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


class MessageLog:
    """The log and its panel (build it inside the GUI container it belongs to).

    Args:
        gui: the server's GUI API.
    """

    def __init__(self, gui: viser.GuiApi) -> None:
        self._lock = threading.Lock()
        self.entries: collections.deque[LogEntry] = collections.deque(maxlen=LOG_ENTRIES)
        self.clear = gui.add_button("Clear the log", icon=viser.Icon.TRASH)
        self.view = gui.add_markdown("No messages yet.")
        self.clear.on_click(lambda _: self.reset())

    def add(self, title: str, body: str, *, error: bool = False) -> None:
        """Append one message and redraw the panel (any thread)."""
        entry = LogEntry(time.time(), str(title), str(body)[:MAX_BODY_CHARS], bool(error))
        with self._lock:
            self.entries.append(entry)
            self.view.content = _render(tuple(self.entries))

    def reset(self) -> None:
        """Forget every message."""
        with self._lock:
            self.entries.clear()
            self.view.content = "No messages yet."

    def texts(self) -> list[str]:
        """The logged messages as ``title: body`` lines, oldest first (tests, the verdict)."""
        with self._lock:
            return [f"{e.title}: {e.body}" for e in self.entries]


def _render(entries: tuple[LogEntry, ...]) -> str:
    lines = []
    for e in reversed(entries):
        stamp = time.strftime("%H:%M:%S", time.gmtime(e.time))
        mark = '<span style="color:#d22">&#9888;</span> ' if e.error else ""
        body = "  \n".join(md_text(line, limit=MAX_BODY_CHARS) for line in e.body.splitlines())
        lines.append(f"{mark}`{stamp}` **{md_text(e.title)}**  \n{body}")
    return "\n\n".join(lines)


__all__ = ["LOG_ENTRIES", "LogEntry", "MessageLog"]
