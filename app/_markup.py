"""Text from a file or a client, made safe to put into the panels' markdown.

viser renders markdown with raw HTML enabled (``rehypeRawDom``: no
sanitising), so a scene name holding ``<span style="position:fixed...">``
would be live markup in every browser, able to cover the EMERGENCY STOP
button. Everything that did not come from this package's own source (scene
and obstacle names, file names, error messages, a device's reason text) goes
through :func:`md_text` before it is placed in markdown. Notifications take
plain text (viser shows them as text), so they need no escaping.
"""

from __future__ import annotations

import html
import re

MAX_TEXT_CHARS = 160
"""Longest piece of outside text shown in a panel."""

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]+")
_MARKDOWN = re.compile(r"([\\`*_{}\[\]()#+!|~$])")
_FILENAME_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def md_text(text: object, *, limit: int = MAX_TEXT_CHARS) -> str:
    """``text`` as literal text inside markdown: one line, at most ``limit`` characters.

    Control characters and line breaks become spaces (a name cannot start a
    table or a heading), markdown punctuation is backslash-escaped and
    ``& < > " '`` become HTML entities, so no tag, link or emphasis survives.
    Characters that cannot be sent (lone surrogates) are shown as escapes.
    """
    value = str(text).encode("utf-8", "backslashreplace").decode("utf-8")
    value = _CONTROL.sub(" ", value)
    if len(value) > limit:
        value = value[: limit - 3] + "..."
    return html.escape(_MARKDOWN.sub(r"\\\1", value), quote=True)


def file_stem(text: str, *, default: str = "scene") -> str:
    """A safe file name stem for a download: letters, digits, ``. _ -`` only."""
    stem = _FILENAME_UNSAFE.sub("_", text).strip("._")[:80]
    return stem or default


__all__ = ["MAX_TEXT_CHARS", "file_stem", "md_text"]
