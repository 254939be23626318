"""Wire budget of the serial link: how much of each control period the exchanges take on the line.

The host plays one exchange at a time (docs/protocol.md, "Exchanges"): every
control period a SET_TARGETS frame and its ACK, and every ``telemetry_every``
periods also a GET_TELEMETRY request and its TELEMETRY reply. A UART sends
10 bits per byte (8N1: start bit, 8 data bits, stop bit), and the exchanges
follow one another on the line, so a period's wire time is its bytes times
``10 / baud``. The period that carries telemetry is the worst; it must leave
spare time for what the wire time does not count (the device's turnaround, a
USB-serial adapter's latency, the host's scheduling), so the host refuses a
setting whose worst period uses more than :data:`MAX_LINE_USE` of the period.

A pseudo-terminal (the emulator's pty) does not enforce a baud rate, so this
budget is the only place a slow line shows before hardware does: at 115,200
baud the demo robot's worst period needs 32.4 ms of a 20 ms period (162 %).

Frame sizes come from :mod:`scdm.hardware.protocol` (its size functions and
the encoded empty frames), never from numbers written here.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

from scdm.errors import Problem
from scdm.hardware.protocol import (
    ACK_FRAME_SIZE,
    MAX_ACTUATORS,
    MIN_DURATION_US,
    GetTelemetry,
    Heartbeat,
    encode_message,
    set_targets_frame_size,
    telemetry_frame_size,
)

BITS_PER_BYTE = 10
"""Bits a UART sends per byte in 8N1 framing: a start bit, 8 data bits, a stop bit."""

MAX_LINE_USE = 0.7
"""The largest share of a control period the worst period's exchanges may take (30 % spare).

The spare covers what the wire time leaves out: the device's turnaround
between request and reply, a USB-serial adapter's latency timer, the host's
scheduling on a loaded machine.
"""

STANDARD_BAUDS = (
    9_600,
    19_200,
    38_400,
    57_600,
    115_200,
    230_400,
    460_800,
    921_600,
    1_000_000,
    1_500_000,
    2_000_000,
    3_000_000,
)
"""Baud rates USB-serial adapters (FTDI, CP210x, CH340) and microcontroller UARTs commonly run."""

_QUOTED_CHARS = 40  # a refused value is quoted this far

BAUD_RATES_TEXT = ", ".join(str(b) for b in STANDARD_BAUDS)


def baud_rate(text: str) -> int:
    """``--baud``'s value: one of the standard rates, written in ASCII digits.

    Raises:
        argparse.ArgumentTypeError: anything else (argparse names ``--baud`` and exits 2).
    """
    value = int(text) if text.isascii() and text.isdigit() and len(text) <= 8 else None
    if value not in STANDARD_BAUDS:
        raise argparse.ArgumentTypeError(
            f"{ascii(text[:_QUOTED_CHARS])} is not a standard baud rate; "
            f"use one of {BAUD_RATES_TEXT}"
        )
    return value


DEFAULT_BAUD = 460_800
"""The host's and the emulator's default line speed.

At 460,800 baud the demo robot (12 links, telemetry every 5 periods) uses
40 % of a 20 ms period in its worst period, leaving 60 % spare; 115,200
baud (the old default) needs 162 %. It is the lowest standard rate that
fits 12 links with the required 30 % spare, and the lower of the two fast
rates every common USB-serial adapter runs (921,600 is the other), which is
kinder to UART clock error and to long cables. It fits up to 23 links at
50 Hz; more links need 921,600 baud (up to 50) or a longer period.
"""

DEFAULT_TELEMETRY_EVERY = 5
"""Ask for telemetry every this many targets (the serial controller's default).

The rate does not change the worst period (one with telemetry) but sets the
average load: at 12 links and 460,800 baud the line is busy 24 % of the time
on average, against 40 % in a period with telemetry.
"""

GET_TELEMETRY_FRAME_SIZE = len(encode_message(GetTelemetry(), seq=0))
HEARTBEAT_FRAME_SIZE = len(encode_message(Heartbeat(), seq=0))


@dataclasses.dataclass(frozen=True)
class WireBudget:
    """Bytes and wire time per control period of one link setting.

    Attributes:
        n_links: N (3N cables and a drum).
        baud: line speed (bits per second).
        period: control period (s).
        telemetry_every: a telemetry exchange every this many periods.
        target_bytes: one SET_TARGETS frame and its ACK.
        telemetry_bytes: one GET_TELEMETRY frame and its TELEMETRY reply.
        worst_bytes: a period with telemetry (target and telemetry exchanges).
        average_bytes: per period over ``telemetry_every`` periods.
        worst_seconds: the worst period's wire time (s).
        average_seconds: the average period's wire time (s).
        worst_use: ``worst_seconds / period``: the share of the line used.
        average_use: ``average_seconds / period``.
    """

    n_links: int
    baud: int
    period: float
    telemetry_every: int
    target_bytes: int
    telemetry_bytes: int
    worst_bytes: int
    average_bytes: float
    worst_seconds: float
    average_seconds: float
    worst_use: float
    average_use: float

    def fits(self, *, max_use: float = MAX_LINE_USE) -> bool:
        """Whether the worst period uses at most ``max_use`` of the period.

        Within a part in 10^9, so that a setting at exactly the limit (a period
        :func:`what_fits` proposed) is not refused for its last bit of rounding.
        """
        return self.worst_use <= max_use * (1 + 1e-9)

    def describe(self) -> str:
        """One line, e.g. "at 115200 baud, 12 links, telemetry every 5 periods need 32.4 ms ..."."""
        return (
            f"at {self.baud} baud, {self.n_links} links, telemetry every "
            f"{_periods(self.telemetry_every)} need {1e3 * self.worst_seconds:.1f} ms of a "
            f"{_ms(self.period)} ms period ({100 * self.worst_use:.0f} %; "
            f"{100 * self.average_use:.0f} % on average)"
        )


@dataclasses.dataclass(frozen=True)
class WireFit:
    """What would carry a setting that does not fit (see :func:`what_fits`).

    Attributes:
        baud: the smallest standard baud rate that fits at the same period, or
            None if none of :data:`STANDARD_BAUDS` does.
        baud_use: the worst period's line use at ``baud`` (None with it).
        period: the shortest control period (s, rounded up to 0.1 ms) that
            fits at the same baud rate.
    """

    baud: int | None
    baud_use: float | None
    period: float


def wire_budget(*, n_links: int, baud: int, period: float, telemetry_every: int) -> WireBudget:
    """The bytes, wire time and line use per control period.

    Args:
        n_links: N; a frame carries 3N cable lengths and the drum angle.
        baud: line speed (bits per second).
        period: control period (s).
        telemetry_every: a GET_TELEMETRY exchange every this many periods.

    Raises:
        ValueError: a value outside its range (use :func:`wire_problems` for
            user input: it names the field).
    """
    problems = _value_problems(
        n_links=n_links, baud=baud, period=period, telemetry_every=telemetry_every
    )
    if problems:
        raise ValueError("; ".join(str(p) for p in problems))
    n_cables = 3 * n_links
    target = set_targets_frame_size(n_cables) + ACK_FRAME_SIZE
    telemetry = GET_TELEMETRY_FRAME_SIZE + telemetry_frame_size(n_cables)
    worst = target + telemetry
    average = target + telemetry / telemetry_every
    byte_time = BITS_PER_BYTE / baud
    return WireBudget(
        n_links=n_links,
        baud=baud,
        period=period,
        telemetry_every=telemetry_every,
        target_bytes=target,
        telemetry_bytes=telemetry,
        worst_bytes=worst,
        average_bytes=average,
        worst_seconds=worst * byte_time,
        average_seconds=average * byte_time,
        worst_use=worst * byte_time / period,
        average_use=average * byte_time / period,
    )


def what_fits(budget: WireBudget, *, max_use: float = MAX_LINE_USE) -> WireFit:
    """The smallest standard baud rate and the shortest period that carry ``budget``'s robot.

    The telemetry rate is not among the remedies: the worst period holds one
    telemetry exchange whatever the rate, so asking for telemetry less often
    lowers only the average.
    """
    worst_bits = budget.worst_bytes * BITS_PER_BYTE
    limit = max_use * (1 + 1e-9) * budget.period  # as WireBudget.fits
    baud = next((b for b in STANDARD_BAUDS if worst_bits / b <= limit), None)
    shortest = worst_bits / budget.baud / max_use
    # Rounded up to 0.1 ms (to whole nanoseconds first, so 20.0 ms is not 20.1 ms).
    shortest = max(math.ceil(round(shortest * 1e9) / 1e5) / 1e4, MIN_DURATION_US / 1e6)
    return WireFit(
        baud=baud,
        baud_use=None if baud is None else worst_bits / baud / budget.period,
        period=shortest,
    )


def wire_refusal(budget: WireBudget, *, max_use: float = MAX_LINE_USE) -> str | None:
    """Why the line cannot carry ``budget``'s setting and what would, or None when it fits.

    E.g. "at 115200 baud, 12 links, telemetry every 5 periods need 32.4 ms of
    a 20 ms period (162 %; 96 % on average), over the 70 % limit ...: 460800
    baud (40 %) or a period of 46.3 ms would fit ...".
    """
    if budget.fits(max_use=max_use):
        return None
    fit = what_fits(budget, max_use=max_use)
    remedies = []
    if fit.baud is not None and fit.baud_use is not None:
        remedies.append(f"{fit.baud} baud ({100 * fit.baud_use:.0f} %)")
    remedies.append(f"a period of {_ms(fit.period)} ms")
    return (
        f"{budget.describe()}, over the {100 * max_use:.0f} % limit that leaves spare for "
        f"latency: {' or '.join(remedies)} would fit (telemetry less often does not help: a period "
        f"with telemetry needs {1e3 * budget.worst_seconds:.1f} ms whatever the rate)"
    )


def wire_problems(
    *,
    n_links: int,
    baud: int,
    period: float,
    telemetry_every: int,
    field: str = "baudrate",
    max_use: float = MAX_LINE_USE,
) -> list[Problem]:
    """Problems of a link setting: values out of range, or a line that cannot carry it.

    Args:
        n_links, baud, period, telemetry_every: as for :func:`wire_budget`.
        field: the name the over-budget problem is filed under (``"--baud"``
            on the command line, ``"baudrate"`` for the controller).
        max_use: the largest share of the period the worst period may use.
    """
    problems = _value_problems(
        n_links=n_links, baud=baud, period=period, telemetry_every=telemetry_every, field=field
    )
    if problems:
        return problems
    budget = wire_budget(n_links=n_links, baud=baud, period=period, telemetry_every=telemetry_every)
    refusal = wire_refusal(budget, max_use=max_use)
    return [] if refusal is None else [Problem(field, refusal)]


def wire_status(
    *, n_links: int, baud: int, period: float, telemetry_every: int, max_use: float = MAX_LINE_USE
) -> str:
    """One line on the line use of a setting, for status displays (``scdm info``, the app).

    Says whether it fits with the spare and, if not, what would; never raises.
    """
    problems = _value_problems(
        n_links=n_links, baud=baud, period=period, telemetry_every=telemetry_every
    )
    if problems:
        return "; ".join(str(p) for p in problems)
    budget = wire_budget(n_links=n_links, baud=baud, period=period, telemetry_every=telemetry_every)
    refusal = wire_refusal(budget, max_use=max_use)
    if refusal is not None:
        return f"too slow: {refusal}"
    return f"{budget.describe()}: fits (at most {100 * max_use:.0f} %)"


TABLE_LINKS = (12, 50, 85, 100, 200)
TABLE_BAUDS = (115_200, 460_800, 921_600)
TABLE_TELEMETRY = (1, 5, 10)


def wire_table(
    *,
    period: float = 0.02,
    links: tuple[int, ...] = TABLE_LINKS,
    bauds: tuple[int, ...] = TABLE_BAUDS,
    telemetry: tuple[int, ...] = TABLE_TELEMETRY,
    max_use: float = MAX_LINE_USE,
) -> str:
    """A Markdown table of the line use per setting: worst period (average), and what fits.

    Rows are link counts times telemetry rates, columns baud rates; a cell
    reads "40 % (24 %)", bold when the worst period fits with the spare. Link
    counts beyond the protocol's 85 read "n/a".
    """
    head = ["links", "telemetry every", *(f"{b} baud" for b in bauds), "smallest that fits"]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    for n in links:
        for k in telemetry:
            cells = [str(n), str(k)]
            if not 1 <= n <= MAX_ACTUATORS // 3:
                cells += ["n/a"] * len(bauds) + [f"n/a (the protocol carries {MAX_ACTUATORS // 3})"]
                lines.append("| " + " | ".join(cells) + " |")
                continue
            for b in bauds:
                budget = wire_budget(n_links=n, baud=b, period=period, telemetry_every=k)
                cell = f"{100 * budget.worst_use:.0f} % ({100 * budget.average_use:.0f} %)"
                cells.append(f"**{cell}**" if budget.fits(max_use=max_use) else cell)
            # The smallest rate depends on the worst period only, not on the rate asked at.
            any_rate = wire_budget(n_links=n, baud=bauds[0], period=period, telemetry_every=k)
            fit = what_fits(any_rate, max_use=max_use)
            cells.append("none" if fit.baud is None else f"{fit.baud} baud")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _value_problems(
    *, n_links: int, baud: int, period: float, telemetry_every: int, field: str = "baud"
) -> list[Problem]:
    problems = []
    if not 1 <= n_links <= MAX_ACTUATORS // 3:
        problems.append(
            Problem("n_links", f"must be 1..{MAX_ACTUATORS // 3} (the protocol), got {n_links!r}")
        )
    if not baud > 0:
        problems.append(Problem(field, f"must be positive, got {baud!r}"))
    if not (period > 0 and math.isfinite(period)):
        problems.append(Problem("period", f"must be positive and finite, got {period!r}"))
    if not telemetry_every >= 1:
        problems.append(Problem("telemetry_every", f"must be at least 1, got {telemetry_every!r}"))
    return problems


def _periods(k: int) -> str:
    return "period" if k == 1 else f"{k} periods"


def _ms(seconds: float) -> str:
    """Milliseconds without trailing zeros: 20 ms, 46.3 ms."""
    return f"{1e3 * seconds:.1f}".removesuffix(".0")


__all__ = [
    "BAUD_RATES_TEXT",
    "BITS_PER_BYTE",
    "DEFAULT_BAUD",
    "DEFAULT_TELEMETRY_EVERY",
    "GET_TELEMETRY_FRAME_SIZE",
    "HEARTBEAT_FRAME_SIZE",
    "MAX_LINE_USE",
    "STANDARD_BAUDS",
    "TABLE_BAUDS",
    "TABLE_LINKS",
    "TABLE_TELEMETRY",
    "WireBudget",
    "baud_rate",
    "WireFit",
    "wire_budget",
    "wire_problems",
    "wire_refusal",
    "wire_status",
    "wire_table",
    "what_fits",
]
