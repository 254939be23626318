"""``--baud`` of ``scdm send`` and ``scdm teleop``: a line speed that carries the scene's robot.

Both commands refuse, before connecting, a baud rate whose worst control
period (one with telemetry) would take more than 70 % of the period on the
line (:mod:`scdm.hardware.wire`), and say what would fit. The serial
controller refuses it again when a plan is loaded or a run streamed; saying
it here names the option and spares the connection.

``--baud`` takes one of the standard rates (:data:`scdm.hardware.wire.STANDARD_BAUDS`)
and nothing else: argparse refuses any other value with a message naming the
option and listing the rates, exit status 2, before anything is opened.
"""

from __future__ import annotations

import argparse

from scdm.errors import InputError
from scdm.hardware.wire import (
    BAUD_RATES_TEXT,
    DEFAULT_BAUD,
    DEFAULT_TELEMETRY_EVERY,
    baud_rate,
    wire_problems,
)
from scdm.scene.scene_file import Scene


def add_baud_argument(parser: argparse.ArgumentParser) -> None:
    """Register ``--baud`` (default :data:`scdm.hardware.wire.DEFAULT_BAUD`)."""
    parser.add_argument(
        "--baud",
        type=baud_rate,
        default=DEFAULT_BAUD,
        metavar="B",
        help=f"baud rate, one of {BAUD_RATES_TEXT} (default {DEFAULT_BAUD}); a rate the line "
        "cannot carry at the scene's control period is refused, saying what would fit",
    )


def check_line(scene: Scene, baud: int) -> None:
    """Refuse a baud rate the line cannot carry for ``scene``'s robot at its control period.

    Raises:
        InputError: naming ``--baud``, with the line use and what would fit.
    """
    problems = wire_problems(
        n_links=scene.robot.n_links,
        baud=baud,
        period=scene.limits.period,
        telemetry_every=DEFAULT_TELEMETRY_EVERY,
        field="--baud",
    )
    if problems:
        raise InputError(problems)
