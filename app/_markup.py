"""Text from a file or a client, made safe to put into the panels' markdown.

viser renders markdown with raw HTML enabled (``rehypeRawDom``: no
sanitising), so a scene name holding ``<span style="position:fixed...">``
would be live markup in every browser, able to cover the EMERGENCY STOP
button; and it autolinks (GFM): ``www.evil.example``, ``https://...`` and
``a@b.c`` in a name became clickable links. Everything that did not come
from this package's own source (scene and obstacle names, file names, error
messages, a device's reason text) goes through :func:`md_text`, in this one
place, before it is placed in markdown. Notifications take plain text (viser
shows them as text), so they need no escaping.
"""

from __future__ import annotations

import re

MAX_TEXT_CHARS = 160
"""Longest piece of outside text shown in a panel."""

WORD_JOINER = "\u2060"
"""Invisible, zero width, neither space nor punctuation. viser's GFM finds autolinks in
the decoded text (so entities cannot stop them); this joiner inside ``www.``, before the
``:`` of ``http: https: mailto: xmpp:`` and before ``@`` breaks every pattern it knows
without changing what the reader sees."""

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]+")
# Markdown's and HTML's syntax characters; ``. : - ,`` stay as they are (readable raw).
_SYNTAX = re.compile(r"[\\`*_{}\[\]()#+!|~$<>&\"'=]")
_AUTOLINK = re.compile(
    r"(?i)(?<=www)(?=\.)|(?<=https)(?=:)|(?<=http)(?=:)|(?<=mailto)(?=:)|(?<=xmpp)(?=:)|(?=@)"
)
_FILENAME_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def md_text(text: object, *, limit: int = MAX_TEXT_CHARS) -> str:
    """``text`` as literal text inside markdown: one line, at most ``limit`` characters.

    Control characters and line breaks become spaces (a name cannot start a
    table or a heading). Markdown's and HTML's syntax characters become
    numeric character references (``_`` is ``&#95;``, ``<`` is ``&#60;``),
    which markdown and HTML both show as the character itself, so no tag,
    emphasis, table cell or link survives and, unlike a backslash escape,
    nothing is left on screen inside an HTML span either. A
    :data:`WORD_JOINER` goes where an autolink would start, so none forms.
    Characters that cannot be sent (lone surrogates) are shown as escapes.
    """
    value = str(text).encode("utf-8", "backslashreplace").decode("utf-8")
    value = _CONTROL.sub(" ", value)
    if len(value) > limit:
        value = value[: limit - 3] + "..."
    value = _SYNTAX.sub(lambda m: f"&#{ord(m.group())};", value)
    return _AUTOLINK.sub(WORD_JOINER, value)


def shown_text(markdown_text: str) -> str:
    """What a reader sees of :func:`md_text`'s output: the characters as typed (tests)."""
    import html

    return html.unescape(markdown_text).replace(WORD_JOINER, "")


def file_stem(text: str, *, default: str = "scene") -> str:
    """A safe file name stem for a download: letters, digits, ``. _ -`` only."""
    stem = _FILENAME_UNSAFE.sub("_", text).strip("._")[:80]
    return stem or default


__all__ = ["MAX_TEXT_CHARS", "WORD_JOINER", "file_stem", "md_text", "shown_text"]
