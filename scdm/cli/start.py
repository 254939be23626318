"""``--from MM|current`` and ``--start-tolerance MM`` of ``scdm send`` and ``scdm teleop``:
where the robot starts, and how far from the plan's start it may be."""

from __future__ import annotations

import argparse
import math

from scdm.errors import InputError, Problem
from scdm.hardware.approach import START_TOLERANCE
from scdm.hardware.locate import locate_head
from scdm.hardware.streaming import StreamingController
from scdm.scene.scene_file import Scene


def add_start_argument(parser: argparse.ArgumentParser) -> None:
    """Register ``--from`` (a head length in mm, or ``current``; default 0)."""
    parser.add_argument(
        "--from",
        dest="start",
        default="0",
        metavar="MM|current",
        help="head length the robot is at (mm), or 'current': located from the actuators the "
        "device measures (refused when the pose fits no length, or several); default 0",
    )
    parser.add_argument(
        "--start-tolerance",
        type=float,
        default=START_TOLERANCE,
        metavar="MM",
        help="refuse to move when the measured body is farther than this from the plan's "
        "first body (the largest joint distance, mm; 'inf' for no bound); default "
        f"{START_TOLERANCE:g}",
    )


def start_tolerance(args: argparse.Namespace) -> float:
    """``--start-tolerance``: a positive distance in mm (``inf`` for no bound).

    Raises:
        InputError: not positive (or NaN).
    """
    value = float(getattr(args, "start_tolerance", START_TOLERANCE))
    if not value > 0:
        raise InputError(
            Problem("--start-tolerance", f"must be a positive distance in mm, got {value:g}")
        )
    return value


def parse_start(value: str | float) -> float | None:
    """``--from``: a finite head length in mm, or ``current`` (None)."""
    text = str(value)
    if text.strip().lower() == "current":
        return None
    try:
        length = float(text)
    except ValueError:
        raise InputError(
            Problem("--from", f"must be a head length in mm or 'current', got {text[:40]!r}")
        ) from None
    if not math.isfinite(length):
        raise InputError(Problem("--from", f"must be a finite head length, got {text[:40]!r}"))
    return length


def start_head_length(
    controller: StreamingController, scene: Scene, start: float | None
) -> tuple[float, float | None]:
    """The head length to start from, and the fit error (mm) when it was located.

    Raises:
        InputError: ``current`` on a controller without a measured pose, or a
            pose that fits no head length (or several).
        ControllerError: the device did not answer the measurement.
    """
    if start is not None:
        return start, None
    positions = controller.measured_positions()
    if positions is None:
        raise InputError(
            Problem("--from", "current: the controller has no measured pose yet; give a length")
        )
    estimate = locate_head(scene, positions)
    return estimate.head_length, estimate.error


__all__ = ["add_start_argument", "parse_start", "start_head_length", "start_tolerance"]
