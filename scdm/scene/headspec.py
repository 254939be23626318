"""Parsing of head sliding length specifications given on the command line."""

from __future__ import annotations

import math

import numpy as np

from scdm.errors import InputError, Problem
from scdm.scene.bounds import MAX_HEAD_LENGTHS, excerpt
from scdm.tolerances import LENGTH_RTOL, ROUNDING_RTOL

MAX_LENGTHS = MAX_HEAD_LENGTHS
"""The most head lengths one specification may ask for."""


def parse_head_spec(
    spec: str, *, path_length: float | None = None, max_count: int = MAX_LENGTHS
) -> np.ndarray:
    """Head sliding lengths from ``"0,100,250.5"`` or ``"START:STOP:STEP"`` (STOP included).

    ``end`` may stand for the path length in either form, e.g. ``0:end:10``. At
    most ``max_count`` lengths (:data:`MAX_LENGTHS` by default) are accepted.

    Raises:
        InputError: the text is not a list or range of numbers.
    """

    def number(text: str) -> float:
        text = text.strip()
        if text == "end" and path_length is not None:
            return path_length
        try:
            value = float(text)
        except ValueError:
            raise InputError(Problem("--head", f"{excerpt(text)} is not a number")) from None
        if not math.isfinite(value):
            raise InputError(Problem("--head", f"{excerpt(text)} is not a finite number"))
        return value

    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise InputError(Problem("--head", f"range {excerpt(spec)} must be START:STOP:STEP"))
        start, stop, step = (number(p) for p in parts)
        if step <= 0:
            raise InputError(Problem("--head", f"STEP must be positive, got {step}"))
        ratio = (stop - start) / step * (1 + ROUNDING_RTOL) + LENGTH_RTOL
        if not math.isfinite(ratio) or ratio >= max_count:
            raise InputError(
                Problem("--head", f"range {excerpt(spec)} has more than {max_count} lengths")
            )
        count = math.floor(ratio) + 1
        if count < 1:
            raise InputError(Problem("--head", f"range {excerpt(spec)} is empty"))
        return np.minimum(start + step * np.arange(count), stop)
    items = [s for s in spec.split(",") if s.strip()]
    if not items:
        raise InputError(Problem("--head", "no head lengths given"))
    if len(items) > max_count:
        raise InputError(Problem("--head", f"has {len(items)} lengths, more than {max_count}"))
    return np.array([number(s) for s in items])
