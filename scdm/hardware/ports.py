"""Which serial port names scdm opens: device paths, and what the operator allows.

pyserial's ``serial_for_url`` opens far more than serial devices: ``socket://``
connects to any TCP address, ``rfc2217://`` to a network port server,
``spy://...?file=PATH`` writes a file of the caller's choosing, ``hwgrep://``
searches devices. A port name typed into the app or given to ``scdm send``
is hostile input, so only device paths are accepted:

* ``/dev/tty*`` and ``/dev/cu.*`` (one name, no further ``/``), ``/dev/pts/N``,
* ``/dev/serial/by-id/NAME`` and ``/dev/serial/by-path/NAME``,
* ``COMn`` on Windows only (also written ``\\\\.\\COMn``): elsewhere ``COM1``
  is a relative path, a file or FIFO in the working directory,

and anything matching a pattern the operator allows at start-up
(``--allow-port PATTERN``, shell-style: ``loop://`` for tests,
``socket://127.0.0.1:7000`` for a bench device).

The terminals of the machine itself are never serial links to a robot and
are refused whatever the operator allows: ``/dev/tty`` (the caller's own
terminal), the virtual consoles ``/dev/tty0`` .. ``/dev/tty63`` (any
``/dev/ttyN``) and ``/dev/console``. A HELLO written there lands on a screen.
The serial link checks this again on the path a name resolves to, so a
``/dev/serial/by-id/...`` link to a console is refused as well.
"""

from __future__ import annotations

import fnmatch
import re
import sys
from collections.abc import Sequence

from scdm.errors import Problem

DEVICE_PATTERNS: tuple[re.Pattern[str], ...] = (
    re.compile(r"/dev/tty[A-Za-z0-9._-]*"),
    re.compile(r"/dev/cu\.[A-Za-z0-9._-]+"),
    re.compile(r"/dev/pts/[0-9]+"),
    re.compile(r"/dev/serial/by-(id|path)/[A-Za-z0-9._:+-]+"),
)
"""Device paths accepted without the operator's say-so (whole-name matches)."""
WINDOWS_PATTERN = re.compile(r"(\\\\\.\\)?COM[0-9]+", re.IGNORECASE)
"""Windows serial ports, accepted on Windows only."""
CONSOLE_PATTERN = re.compile(r"/dev/(tty|tty[0-9]+|console)")
"""This machine's own terminals: refused always (whole-name match)."""
MAX_PORT_CHARS = 200


def port_problems(
    port: object,
    *,
    allowed: Sequence[str] = (),
    where: str = "port",
    windows: bool | None = None,
) -> list[Problem]:
    """Why ``port`` may not be opened (empty when it may).

    Args:
        port: the port name as given.
        allowed: shell-style patterns the operator allowed on top of device paths.
        where: the field named in problems (``port``, ``--port``).
        windows: judge as on Windows (``COMn`` names a port) or not; None: this system.
    """
    if not isinstance(port, str) or not port.strip():
        return [Problem(where, "must name a serial device, e.g. /dev/ttyUSB0")]
    if len(port) > MAX_PORT_CHARS or any(ord(c) < 32 for c in port):
        return [Problem(where, "is not a serial device path")]
    shown = port if len(port) <= 60 else port[:57] + "..."
    console = _console_problem(port, shown, where)
    if console is not None:
        return [console]
    on_windows = sys.platform == "win32" if windows is None else windows
    if any(p.fullmatch(port) for p in DEVICE_PATTERNS):
        return []
    if on_windows and WINDOWS_PATTERN.fullmatch(port):
        return []
    if any(fnmatch.fnmatchcase(port, pattern) for pattern in allowed):
        return []
    if "://" in port:
        scheme = port.split("://", 1)[0]
        reason = f"pyserial URLs such as {scheme[:20]}:// are not opened"
    elif WINDOWS_PATTERN.fullmatch(port):
        reason = (
            "COMn names a serial port on Windows only; here it would be a file in the "
            "working directory"
        )
    else:
        reason = "it is not a serial device path"
    ports = "/dev/tty*, /dev/pts/N, /dev/serial/by-id/..." + (" or COMn" if on_windows else "")
    return [
        Problem(
            where,
            f"{shown!r} refused: {reason}; use {ports}, or start with --allow-port PATTERN "
            "to allow another",
        )
    ]


def opened_port_problems(port: str, resolved: str, *, where: str = "port") -> list[Problem]:
    """Why the device path ``port`` resolves to (``resolved``) may not be opened.

    A name that passed :func:`port_problems` may still be a link to one of
    this machine's terminals.
    """
    shown = port if len(port) <= 60 else port[:57] + "..."
    problem = _console_problem(resolved, shown, where)
    return [] if problem is None else [problem]


def _console_problem(path: str, shown: str, where: str) -> Problem | None:
    if not CONSOLE_PATTERN.fullmatch(path):
        return None
    what = path if path == shown else f"{path}, which it leads to,"
    return Problem(
        where,
        f"{shown!r} refused: {what} is a terminal or console of this machine, not a serial "
        "link to a device (a frame written there would land on a screen)",
    )


__all__ = [
    "CONSOLE_PATTERN",
    "DEVICE_PATTERNS",
    "WINDOWS_PATTERN",
    "opened_port_problems",
    "port_problems",
]
