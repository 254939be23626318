"""The approach move: from where the actuators are to a plan's first sample, within limits.

A plan starts at rest at its first sample, but the robot may be a little
off it (measurement noise, a located head length, a held pause). The
controller closes that gap with an approach move before the plan's first
target: a straight line in actuator space (3N cable lengths and the drum
angle), sampled once per control period, with a trapezoidal speed profile
that starts and ends at rest. Between consecutive targets every actuator
stays within a share of its speed limit, and the change of speed from one
target to the next within the same share of its acceleration limit, as
:func:`scdm.hardware.cables.check_actuator_limits` measures them.
"""

from __future__ import annotations

import math

import numpy as np

from scdm.errors import InputError, Problem

APPROACH_SHARE = 0.5
"""Share of the actuator speed and acceleration limits an approach uses.

The measured start is never exactly at rest nor exactly where the drives
are, so the approach leaves half of each limit for the drives' own lag.
"""


def approach_targets(
    start: np.ndarray,
    goal: np.ndarray,
    *,
    speed_limits: np.ndarray,
    acceleration_limits: np.ndarray,
    period: float,
    share: float = APPROACH_SHARE,
) -> np.ndarray:
    """Targets, one per control period, from ``start`` (at rest) to ``goal`` (at rest).

    The path is the straight line from ``start`` to ``goal`` in actuator
    space. Its progress s (0 to 1) advances by increments that rise by at
    most ``share`` times the tightest acceleration limit per period (times
    the period squared), never exceed ``share`` times the tightest speed
    limit (times the period), and fall back the same way: the discrete
    trapezoid with the fewest periods, scaled down to end exactly at 1.

    Args:
        start: (n,) actuator positions now (mm for cables, rad for the drum).
        goal: (n,) positions to reach.
        speed_limits: (n,) speed limits (per s), positive.
        acceleration_limits: (n,) acceleration limits (per s^2), positive.
        period: control period (s), positive.
        share: share of the limits used, in (0, 1].

    Returns:
        (k, n) targets, k >= 1; the last row is ``goal`` exactly. Sending
        each for one period from ``start`` moves every actuator within the
        shared limits, including the speed change from rest to the first
        target and from the last target to rest.

    Raises:
        InputError: shapes differ, a value is not finite, or a limit,
            the period or the share is out of range.
    """
    start, goal = _vector("start", start), _vector("goal", goal)
    speed = _vector("speed_limits", speed_limits)
    accel = _vector("acceleration_limits", acceleration_limits)
    _check(start, goal, speed, accel, period, share)
    distance = np.abs(goal - start)
    moving = distance > 0.0
    if not moving.any():
        return goal[None].copy()
    # Progress s per period: at most v_step, changing by at most a_step (from rest, to rest).
    v_step = share * float(np.min(speed[moving] / distance[moving])) * period
    a_step = share * float(np.min(accel[moving] / distance[moving])) * period**2
    increments = _trapezoid(v_step, a_step)
    progress = np.cumsum(increments) / increments.sum()
    targets = start + progress[:, None] * (goal - start)
    targets[-1] = goal
    return targets


def _trapezoid(v_step: float, a_step: float) -> np.ndarray:
    """The shortest increments min(a i, v, a (k + 1 - i)), i = 1..k, that sum to at least 1."""
    ramp = max(1, math.floor(v_step / a_step))  # periods to reach the speed cap
    ramped = a_step * ramp * (ramp + 1)  # progress of a full ramp up and down
    if ramped >= 1.0:  # a triangle: the speed cap is never reached
        k = max(1, 2 * math.ceil(math.sqrt(1.0 / a_step)) - 1)
    else:
        k = 2 * ramp + math.ceil((1.0 - ramped) / v_step)
    while True:
        i = np.arange(1, k + 1, dtype=float)
        increments = np.minimum(np.minimum(a_step * i, v_step), a_step * (k + 1 - i))
        if increments.sum() >= 1.0:
            return increments
        k += 1  # rounding left the sum a hair short


def _vector(field: str, value: np.ndarray) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim != 1:
        raise InputError(Problem(field, f"expected a vector, got shape {array.shape}"))
    if not np.all(np.isfinite(array)):
        raise InputError(Problem(field, "has a value that is not finite"))
    return array


def _check(
    start: np.ndarray,
    goal: np.ndarray,
    speed: np.ndarray,
    accel: np.ndarray,
    period: float,
    share: float,
) -> None:
    problems = [
        Problem(field, f"expected shape {start.shape}, got {array.shape}")
        for field, array in (
            ("goal", goal),
            ("speed_limits", speed),
            ("acceleration_limits", accel),
        )
        if array.shape != start.shape
    ]
    problems += [
        Problem(field, "must be positive")
        for field, array in (("speed_limits", speed), ("acceleration_limits", accel))
        if array.shape == start.shape and not np.all(array > 0.0)
    ]
    if not (math.isfinite(period) and period > 0.0):
        problems.append(Problem("period", f"must be a positive time, got {period!r}"))
    if not (math.isfinite(share) and 0.0 < share <= 1.0):
        problems.append(Problem("share", f"must be in (0, 1], got {share!r}"))
    if problems:
        raise InputError(problems)


__all__ = ["APPROACH_SHARE", "approach_targets"]
