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

The approach is not planned like a motion (it is no follow-the-leader move), so
before anything moves it is checked like one (:func:`checked_approach`):

- Its size is bounded by a start tolerance: the largest distance between a
  joint of the measured body and the same joint of the plan's first body,
  through the cable model and forward kinematics as telemetry computes them.
  Beyond it the robot is not where the plan thinks, and a straight line in
  actuator space there is no motion anyone planned (MoveIt refuses a
  trajectory whose start is beyond its start tolerance for the same reason).
- Its bodies (every approach target's, the measured one first, the plan's
  first last) go through a check the caller who knows the scene gives
  (:data:`ApproachCheck`, e.g. its obstacles: the hardware stage never
  imports :mod:`scdm.safety`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from scdm.errors import InputError, Problem

START_TOLERANCE = 10.0
"""Default start tolerance (mm): the largest joint distance between the measured body and the
plan's first body that an approach may close.

Twice :data:`scdm.hardware.locate.LOCATE_MAX_ERROR` (5 mm, the controllers' default
following-error limit), so a robot at rest that was located (``--from current``) is always
accepted, while one farther off, a twentieth of a 200 mm link or more, is not moved there by
a straight line in actuator space that nobody planned or checked as a motion."""

ApproachCheck = Callable[[np.ndarray], str | None]
"""A check of an approach's bodies: joint points (K, N + 1, 3), the measured body first and
the plan's first body last, to why it must not move (a line naming what it meets), or None."""

ADVICE = "locate the robot and plan from where it is: scdm send --from current"
"""What to do about a refused approach (said at the end of every refusal)."""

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
    with np.errstate(over="ignore"):
        v_step = share * float(np.min(speed[moving] / distance[moving])) * period
        a_step = share * float(np.min(accel[moving] / distance[moving])) * period**2
    if not (math.isfinite(v_step) and math.isfinite(a_step)):
        # A gap so small (subnormal) that its limits overflow: one target is far within them.
        return goal[None].copy()
    increments = _trapezoid(v_step, a_step)
    progress = np.cumsum(increments) / increments.sum()
    targets = start + progress[:, None] * (goal - start)
    targets[-1] = goal
    return targets


def checked_approach(
    measured: np.ndarray,
    first: np.ndarray,
    *,
    first_body: np.ndarray,
    bodies: Callable[[np.ndarray], np.ndarray],
    speed_limits: np.ndarray,
    acceleration_limits: np.ndarray,
    period: float,
    start_tolerance: float = START_TOLERANCE,
    check: ApproachCheck | None = None,
) -> tuple[np.ndarray, str | None]:
    """The approach from ``measured`` to ``first`` (:func:`approach_targets`), or why not.

    Refused, in this order (nothing is computed past the first refusal):

    1. the measured body is farther than ``start_tolerance`` from ``first_body``
       (the largest joint distance, mm);
    2. ``check`` refuses the approach's bodies: the measured body, then every
       target's (the last is ``first``'s).

    Args:
        measured: (n,) actuator positions now (3N cable lengths in mm, the drum in rad).
        first: (n,) the plan's first target.
        first_body: (N + 1, 3) the plan's first joint points (mm).
        bodies: actuator positions (K, n) to joint points (K, N + 1, 3), as telemetry
            computes them (cable model, then forward kinematics from the plan's base).
        speed_limits, acceleration_limits, period: as for :func:`approach_targets`.
        start_tolerance: the start tolerance (mm), positive (``math.inf``: no bound).
        check: the caller's check of the bodies, or None.

    Returns:
        ``(targets, None)`` with the (k, n) targets of :func:`approach_targets`, or
        ``(empty (0, n), refusal)``: one line saying how far or what it meets, the
        tolerance, and what to do (:data:`ADVICE`).
    """
    measured = _vector("measured", measured)
    empty = np.empty((0, measured.shape[0]))
    start = np.asarray(bodies(measured[None]), dtype=float)[0]
    gaps = np.linalg.norm(start - np.asarray(first_body, dtype=float), axis=-1)
    joint = int(np.argmax(np.nan_to_num(gaps, nan=math.inf)))
    distance = float(gaps[joint])
    if not distance <= start_tolerance:  # NaN (no body) is refused too
        return empty, (
            f"refused before moving: the robot is {distance:.1f} mm from the plan's start "
            f"(joint {joint}), beyond the start tolerance of {start_tolerance:g} mm; {ADVICE}"
        )
    targets = approach_targets(
        measured,
        first,
        speed_limits=speed_limits,
        acceleration_limits=acceleration_limits,
        period=period,
    )
    if check is not None:
        path = np.concatenate([start[None], np.asarray(bodies(targets), dtype=float)])
        why = check(path)
        if why is not None:
            return empty, (
                f"refused before moving: the approach from where the robot is to the plan's "
                f"start ({distance:.1f} mm away; start tolerance {start_tolerance:g} mm) "
                f"{why}; {ADVICE}"
            )
    return targets, None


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


__all__ = [
    "ADVICE",
    "APPROACH_SHARE",
    "START_TOLERANCE",
    "ApproachCheck",
    "approach_targets",
    "checked_approach",
]
