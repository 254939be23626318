"""The Log panel: draws the app's :class:`~scdm_app.state.log.EventLog`, newest first.

Each entry shows its UTC time and, for errors, a mark. Texts are escaped
(:func:`~scdm_app._markup.md_text`): titles and bodies may carry file names
or port names a browser sent.
"""

from __future__ import annotations

import time

import viser

from .._markup import md_text
from ..state.log import MAX_BODY_CHARS, EventLog, LogEntry

EMPTY = "No messages yet."


class MessageLog:
    """The log and its panel (build it inside the GUI container it belongs to).

    Args:
        gui: the server's GUI API.
    """

    def __init__(self, gui: viser.GuiApi) -> None:
        self.clear = gui.add_button("Clear the log", icon=viser.Icon.TRASH)
        self.view = gui.add_markdown(EMPTY)
        self.events = EventLog(on_change=self._draw)
        self.clear.on_click(lambda _: self.reset())

    @property
    def entries(self) -> tuple[LogEntry, ...]:
        """Every kept entry, oldest first."""
        return self.events.entries

    def add(self, title: str, body: str, *, error: bool = False) -> None:
        """Append one message (any thread); the panel redraws."""
        self.events.add(title, body, error=error)

    def reset(self) -> None:
        """Forget every message."""
        self.events.reset()

    def texts(self) -> list[str]:
        """The logged messages as ``title: body`` lines, oldest first (tests, the verdict)."""
        return self.events.texts()

    def _draw(self, entries: tuple[LogEntry, ...]) -> None:
        self.view.content = _render(entries) if entries else EMPTY


def _render(entries: tuple[LogEntry, ...]) -> str:
    lines = []
    for e in reversed(entries):
        stamp = time.strftime("%H:%M:%S", time.gmtime(e.time))
        mark = '<span style="color:#d22">&#9888;</span> ' if e.error else ""
        body = "  \n".join(md_text(line, limit=MAX_BODY_CHARS) for line in e.body.splitlines())
        lines.append(f"{mark}`{stamp}` **{md_text(e.title)}**  \n{body}")
    return "\n\n".join(lines)


__all__ = ["MessageLog"]
