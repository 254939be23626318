"""Every limit of a sampled motion, checked on the samples, and where the motion has kinks.

:func:`evaluate` turns head sliding lengths (one per control period) into a
:class:`~scdm.motion.trajectory.Trajectory` whose issues list every limit
broken. Limits a time scaling can fix (joint-point speed and acceleration,
planning-angle rates, the commanded head speed) are the planner's job;
limits of the geometry (a planning or joint angle over its limit, a control
angle outside the working range) are properties of the path and are
reported, never hidden.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from scdm.errors import InputError, Problem
from scdm.model.control_points import WORKING_RANGE_HALF_WIDTH
from scdm.model.kinematics import inverse_kinematics
from scdm.model.planning_angle import planning_angles_from_joints
from scdm.motion.trajectory import (
    STATUS_BITS,
    IssueKind,
    MotionIssue,
    MotionLimits,
    Trajectory,
    finite_differences,
)
from scdm.scp.solver import SlidingControlPoints
from scdm.scp.windows import Answer, validate_lengths
from scdm.tolerances import ANGLE_TOL, LENGTH_RTOL, LIMIT_RTOL

# ---------------------------------------------------------------------------- breakpoints


def breakpoints(solver: SlidingControlPoints, lo: float, hi: float) -> np.ndarray:
    """Head lengths strictly inside (lo, hi) where J(L_H) may not be smooth, sorted.

    These are the window boundaries (J' jumps: the body changes control
    lines) and, on a drum, every joint's release
    (:class:`~scdm.scp.handover.ExitSchedule`). J(L_H) itself is continuous
    everywhere (the exit hand-over), so these are kinks, never steps.
    """
    tiny = LENGTH_RTOL * solver.link_length
    x = solver.windows().x_start[1:]
    schedule = solver.query().schedule
    if schedule is not None:
        x = np.concatenate([x, schedule.breakpoints()])
    return np.unique(x[(x > lo + tiny) & (x < hi - tiny)])


# ---------------------------------------------------------------------------- evaluation


def evaluate(
    solver: SlidingControlPoints,
    head_lengths: np.ndarray,
    *,
    limits: MotionLimits,
    method: str = "none",
    start_time: float = 0.0,
    answer: Answer | None = None,
) -> Trajectory:
    """The trajectory of given head sliding lengths (one per control period), every limit checked.

    Args:
        solver: the SCP solver.
        head_lengths: (K + 1,) head sliding lengths, one per control period.
        limits: the limits to check (and the period).
        method: recorded in the trajectory.
        start_time: time of the first sample (s).
        answer: ``solver.query().batch(head_lengths)`` if already computed.

    Raises:
        SolverError: a length is off the path or has no exact configuration.
    """
    h = np.asarray(head_lengths, dtype=float).ravel()
    if h.size == 0:
        raise InputError(Problem("head_lengths", "needs at least one head sliding length"))
    inside = validate_lengths(h, solver.path_length)
    res = answer
    if res is None and inside.all():
        res = solver.query().batch(np.clip(h, 0.0, solver.path_length))
    if res is None or not (res.valid.all() and res.drum_feasible.all()):
        solver.follow(h)  # raises the solver's own, precise error
        raise AssertionError("unreachable: follow() accepted what batch() rejected")
    joints = res.joints
    frames = solver.tail_frames(res.drum_rotation)
    angles = inverse_kinematics(joints, base_rotation=frames)
    gamma = planning_angles_from_joints(joints)
    checks = _Checks(solver, h, limits, res.window, res.wound, joints, angles, gamma)
    issues, status = checks.run()
    return Trajectory(
        t=start_time + limits.period * np.arange(h.size),
        head_lengths=h,
        joints=joints,
        joint_angles=angles,
        planning_angles=gamma,
        drum_rotation=res.drum_rotation,
        status=status,
        issues=tuple(issues),
        period=limits.period,
        limits=limits,
        method=method,
        tail_frames=frames,
    )


def motion_excess(
    joints: np.ndarray,
    head_lengths: np.ndarray,
    limits: MotionLimits,
    gamma: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Worst ratio value / limit of every time-scaling limit, per cycle and per sample.

    Returns ``(over_v, over_a)``: (K,) the largest speed-type ratio over each
    cycle (joint speeds, head speed, planning-angle rate) and (K + 1,) the
    largest acceleration-type ratio at each sample. A limit holds where the
    ratio is at most 1 (+ :data:`LIMIT_RTOL`).
    """
    t = limits.period
    v, a = finite_differences(joints, t)
    over_v = v.max(axis=1) / limits.v_max
    over_a = a.max(axis=1) / limits.a_max
    if limits.head_speed is not None and head_lengths.size > 1:
        over_v = np.maximum(over_v, np.abs(np.diff(head_lengths)) / t / limits.head_speed)
    if (
        gamma is not None
        and gamma.shape[1]
        and (limits.planning_rate_max or limits.planning_accel_max)
    ):
        gv, ga = finite_differences(gamma[..., None], t)
        if limits.planning_rate_max:
            over_v = np.maximum(over_v, gv.max(axis=1) / limits.planning_rate_max)
        if limits.planning_accel_max:
            over_a = np.maximum(over_a, ga.max(axis=1) / limits.planning_accel_max)
    return over_v, over_a


class _Checks:
    """Every limit of one sampled motion, grouped into runs (used by :func:`evaluate`)."""

    def __init__(
        self,
        solver: SlidingControlPoints,
        h: np.ndarray,
        limits: MotionLimits,
        window: np.ndarray,
        wound: np.ndarray,
        joints: np.ndarray,
        angles: np.ndarray,
        gamma: np.ndarray,
    ) -> None:
        self.solver, self.h, self.limits = solver, h, limits
        self.window, self.wound = window, wound
        self.joints, self.angles, self.gamma = joints, angles, gamma
        self.status = np.zeros(h.size, np.int64)
        self.issues: list[MotionIssue] = []

    def run(self) -> tuple[list[MotionIssue], np.ndarray]:
        lim, t = self.limits, self.limits.period
        v, a = finite_differences(self.joints, t)
        self._motion("velocity", v, lim.v_max, "mm/s", interval=True, where=_joint)
        self._motion("acceleration", a, lim.a_max, "mm/s^2", interval=False, where=_joint)
        if lim.head_speed is not None and self.h.size > 1:
            speed = np.abs(np.diff(self.h))[:, None] / t
            self._motion("head_speed", speed, lim.head_speed, "mm/s", interval=True, where=_head)
        if self.gamma.shape[1] and (lim.planning_rate_max or lim.planning_accel_max):
            gv, ga = finite_differences(self.gamma[..., None], t)
            rates: tuple[tuple[IssueKind, np.ndarray, float | None, str, bool], ...] = (
                ("planning_rate", gv, lim.planning_rate_max, "deg/s", True),
                ("planning_accel", ga, lim.planning_accel_max, "deg/s^2", False),
            )
            for kind, values, limit, unit, interval in rates:
                if limit:
                    self._motion(
                        kind,
                        np.degrees(values),
                        math.degrees(limit),
                        unit,
                        interval=interval,
                        where=_gamma_joint,
                    )
        self._geometry()
        self.issues.sort(key=lambda i: (i.first_sample, i.kind, i.index))
        return self.issues, self.status

    def _motion(
        self,
        kind: IssueKind,
        values: np.ndarray,
        limit: float,
        unit: str,
        *,
        interval: bool,
        where: Callable[[int], str],
    ) -> None:
        over = values > limit * (1.0 + LIMIT_RTOL)
        if not over.any():
            return
        bit = STATUS_BITS[kind]
        rows = np.flatnonzero(over.any(axis=1))
        self.status[rows] |= bit
        if interval:
            self.status[rows + 1] |= bit
        for index, first, last in _runs(over):
            worst = first + int(np.argmax(values[first : last + 1, index]))
            end = last + 1 if interval else last
            self._add(
                kind, where(index), index, first, end, worst, values[worst, index], limit, unit
            )

    def _geometry(self) -> None:
        solver = self.solver
        robot = solver.robot
        joint_limit = robot.joint_limit if robot else math.radians(30.0)
        plan_limit = robot.planning_limit if robot else joint_limit
        over_gamma = self.gamma > plan_limit + ANGLE_TOL
        self._angle_runs("planning_angle", self.gamma, over_gamma, plan_limit, _gamma_joint)
        worst_angle = np.abs(self.angles).max(axis=2)
        over_joint = worst_angle > joint_limit + ANGLE_TOL
        self._angle_runs("joint_angle", worst_angle, over_joint, joint_limit, _joint)
        theta = solver.windows().theta[self.window]
        n = solver.n_links
        dev = np.abs(theta - np.pi)
        used = np.arange(n)[None, :] >= self.wound[:, None]
        over = used & (dev > WORKING_RANGE_HALF_WIDTH + ANGLE_TOL)
        if not over.any():
            return
        self.status[np.flatnonzero(over.any(axis=1))] |= STATUS_BITS["control_angle"]
        # A control point is window point j + 1 of window w: sequence index w + j + 1.
        rows, cols = np.nonzero(over)
        point = self.window[rows] + cols + 1
        for g in np.unique(point):
            sel = point == g
            r, c = rows[sel], cols[sel]
            for first, last in _contiguous(r):
                part = (r >= first) & (r <= last)
                k = int(np.argmax(dev[r[part], c[part]]))
                worst, j = int(r[part][k]), int(c[part][k])
                name, idx, cp = solver.describe_window_point(int(self.window[worst]), j + 1)
                self._add(
                    "control_angle",
                    name,
                    idx,
                    first,
                    last,
                    worst,
                    math.degrees(dev[worst, j]),
                    math.degrees(WORKING_RANGE_HALF_WIDTH),
                    "deg",
                    control_point=cp,
                )

    def _angle_runs(
        self,
        kind: IssueKind,
        values: np.ndarray,
        over: np.ndarray,
        limit: float,
        where: Callable[[int], str],
    ) -> None:
        if not over.any():
            return
        self.status[np.flatnonzero(over.any(axis=1))] |= STATUS_BITS[kind]
        for index, first, last in _runs(over):
            worst = first + int(np.argmax(values[first : last + 1, index]))
            self._add(
                kind,
                where(index),
                index if where is _joint else index + 1,
                first,
                last,
                worst,
                math.degrees(values[worst, index]),
                math.degrees(limit),
                "deg",
            )

    def _add(
        self,
        kind: IssueKind,
        where: str,
        index: int,
        first: int,
        last: int,
        worst: int,
        value: float,
        limit: float,
        unit: str,
        *,
        control_point: int | None = None,
    ) -> None:
        self.issues.append(
            MotionIssue(
                kind=kind,
                where=where,
                index=int(index),
                first_sample=int(first),
                last_sample=int(last),
                head_lengths=(float(self.h[first]), float(self.h[last])),
                worst_sample=int(worst),
                value=float(value),
                limit=float(limit),
                unit=unit,
                control_point=control_point,
            )
        )


def _joint(j: int) -> str:
    return f"joint {j}"


def _gamma_joint(i: int) -> str:
    return f"joint {i + 1}"


def _head(_: int) -> str:
    return "head"


def _runs(mask: np.ndarray) -> list[tuple[int, int, int]]:
    """(column, first row, last row) of every run of True down the columns of ``mask``."""
    padded = np.zeros((mask.shape[0] + 2, mask.shape[1]), np.int8)
    padded[1:-1] = mask
    edges = np.diff(padded, axis=0).T  # (columns, rows + 1)
    cols, starts = np.nonzero(edges == 1)
    _, ends = np.nonzero(edges == -1)
    return [(int(c), int(s), int(e) - 1) for c, s, e in zip(cols, starts, ends, strict=True)]


def _contiguous(rows: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) of every run of consecutive integers in sorted ``rows``."""
    rows = np.unique(rows)
    breaks = np.flatnonzero(np.diff(rows) != 1)
    firsts = np.concatenate([[rows[0]], rows[breaks + 1]])
    lasts = np.concatenate([rows[breaks], [rows[-1]]])
    return [(int(a), int(b)) for a, b in zip(firsts, lasts, strict=True)]


__all__ = [
    "breakpoints",
    "evaluate",
    "motion_excess",
]
