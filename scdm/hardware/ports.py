"""Which serial port names scdm opens: device paths, and what the operator allows.

pyserial's ``serial_for_url`` opens far more than serial devices: ``socket://``
connects to any TCP address, ``rfc2217://`` to a network port server,
``spy://...?file=PATH`` writes a file of the caller's choosing, ``hwgrep://``
searches devices. A port name typed into the app or given to ``scdm send``
is hostile input, so only device paths are accepted:

* ``/dev/tty*`` and ``/dev/cu.*`` (one name, no further ``/``), ``/dev/pts/N``,
* ``/dev/serial/by-id/NAME`` and ``/dev/serial/by-path/NAME``,
* ``COMn`` (Windows, also written ``\\\\.\\COMn``),

and anything matching a pattern the operator allows at start-up
(``--allow-port PATTERN``, shell-style: ``loop://`` for tests,
``socket://127.0.0.1:7000`` for a bench device).
"""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Sequence

from scdm.errors import Problem

DEVICE_PATTERNS: tuple[re.Pattern[str], ...] = (
    re.compile(r"/dev/tty[A-Za-z0-9._-]*"),
    re.compile(r"/dev/cu\.[A-Za-z0-9._-]+"),
    re.compile(r"/dev/pts/[0-9]+"),
    re.compile(r"/dev/serial/by-(id|path)/[A-Za-z0-9._:+-]+"),
    re.compile(r"(\\\\\.\\)?COM[0-9]+", re.IGNORECASE),
)
"""Device paths accepted without the operator's say-so (whole-name matches)."""
MAX_PORT_CHARS = 200


def port_problems(
    port: object, *, allowed: Sequence[str] = (), where: str = "port"
) -> list[Problem]:
    """Why ``port`` may not be opened (empty when it may).

    Args:
        port: the port name as given.
        allowed: shell-style patterns the operator allowed on top of device paths.
        where: the field named in problems (``port``, ``--port``).
    """
    if not isinstance(port, str) or not port.strip():
        return [Problem(where, "must name a serial device, e.g. /dev/ttyUSB0")]
    if len(port) > MAX_PORT_CHARS or any(ord(c) < 32 for c in port):
        return [Problem(where, "is not a serial device path")]
    if any(p.fullmatch(port) for p in DEVICE_PATTERNS):
        return []
    if any(fnmatch.fnmatchcase(port, pattern) for pattern in allowed):
        return []
    shown = port if len(port) <= 60 else port[:57] + "..."
    if "://" in port:
        scheme = port.split("://", 1)[0]
        reason = f"pyserial URLs such as {scheme[:20]}:// are not opened"
    else:
        reason = "it is not a serial device path"
    return [
        Problem(
            where,
            f"{shown!r} refused: {reason}; use /dev/tty*, /dev/pts/N, /dev/serial/by-id/... "
            "or COMn, or start with --allow-port PATTERN to allow another",
        )
    ]


__all__ = ["DEVICE_PATTERNS", "port_problems"]
