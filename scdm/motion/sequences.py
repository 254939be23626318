"""Head sliding sequences {L_H,t}: the motion request that R-SCP (Algorithm 1) time-scales.

A head sliding sequence is the head sliding length sampled at the control
period T while the head moves at a commanded speed: uncoil from the drum to
the path's end, coil back to the start, or move between any two sliding
lengths. It is the *request*: the head slides at the commanded speed from the
first sample on, with no regard for what the body can do. R-SCP
(:mod:`scdm.motion.optimal`) turns it into a motion every joint can follow; the app's
play button and the controllers consume that.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

from scdm.errors import InputError, Problem
from scdm.tolerances import LENGTH_RTOL, ROUNDING_RTOL


@dataclasses.dataclass(frozen=True)
class HeadSequence:
    """Head sliding lengths sampled at the control period.

    Attributes:
        t: (K + 1,) sample times (s), ``t[k] = k * period``.
        head_lengths: (K + 1,) head sliding lengths L_H,t (mm); the first is
            ``start`` and the last exactly ``stop``.
        period: control period T (s).
        speed: commanded head speed (mm/s); every step but the last covers
            ``speed * period`` (the last covers the remainder).
    """

    t: np.ndarray
    head_lengths: np.ndarray
    period: float
    speed: float

    @property
    def start(self) -> float:
        """First head sliding length (mm)."""
        return float(self.head_lengths[0])

    @property
    def stop(self) -> float:
        """Last head sliding length (mm)."""
        return float(self.head_lengths[-1])

    @property
    def direction(self) -> int:
        """+1 for uncoiling (L_H grows), -1 for coiling back, 0 for no motion."""
        return int(np.sign(self.stop - self.start))

    @property
    def duration(self) -> float:
        """Time from the first to the last sample (s)."""
        return float(self.t[-1] - self.t[0])

    def __len__(self) -> int:
        return int(self.head_lengths.shape[0])


def head_sequence(
    *,
    start: float,
    stop: float,
    speed: float,
    period: float,
    path_length: float | None = None,
) -> HeadSequence:
    """Move the head from ``start`` to ``stop`` at ``speed``, sampled every ``period``.

    Args:
        start: first head sliding length (mm).
        stop: last head sliding length (mm); below ``start`` coils back.
        speed: commanded head speed (mm/s, > 0).
        period: control period T (s, > 0).
        path_length: when given, both lengths must lie in [0, path_length].

    Raises:
        InputError: a value is not finite or positive, or a length is off the path.
    """
    _check_positive("speed", speed)
    _check_positive("period", period)
    for name, value in (("start", start), ("stop", stop)):
        _check_length(name, value, path_length)
    distance = abs(stop - start)
    step = speed * period
    count = math.ceil(distance / step * (1.0 - ROUNDING_RTOL)) if distance > 0 else 0
    direction = 1.0 if stop >= start else -1.0
    heads = start + direction * np.minimum(np.arange(count + 1) * step, distance)
    heads[-1] = stop  # bit-exact end
    return HeadSequence(
        t=period * np.arange(count + 1), head_lengths=heads, period=float(period), speed=speed
    )


def uncoil_sequence(*, path_length: float, speed: float, period: float) -> HeadSequence:
    """Uncoil from the drum (L_H = 0) to the path's end."""
    return head_sequence(
        start=0.0, stop=path_length, speed=speed, period=period, path_length=path_length
    )


def coil_sequence(
    *, path_length: float, speed: float, period: float, start: float | None = None
) -> HeadSequence:
    """Coil back from ``start`` (default the path's end) to L_H = 0."""
    first = path_length if start is None else start
    return head_sequence(start=first, stop=0.0, speed=speed, period=period, path_length=path_length)


def _is_number(value: object) -> bool:
    return (
        isinstance(value, numbers.Real)
        and not isinstance(value, bool)
        and math.isfinite(float(value))
    )


def _check_positive(name: str, value: float) -> None:
    if not (_is_number(value) and value > 0):
        raise InputError(Problem(name, f"must be a positive number, got {value!r}"))


def _check_length(name: str, value: float, path_length: float | None) -> None:
    if not _is_number(value):
        raise InputError(Problem(name, f"must be a finite head sliding length, got {value!r}"))
    if path_length is None:
        return
    tol = LENGTH_RTOL * max(path_length, 1.0)
    if not -tol <= value <= path_length + tol:
        raise InputError(Problem(name, f"L_H={value!r} is outside the path [0, {path_length:.3f}]"))


__all__ = ["HeadSequence", "coil_sequence", "head_sequence", "uncoil_sequence"]
