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
from scdm.model.cables import joint_angles_to_cable_lengths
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
from scdm.scene.cable_geometry import CABLES_PER_SEGMENT, CableGeometry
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


# ---------------------------------------------------------------------------- actuators

CHUNK_JOINT_POINTS = 250_000
"""Joint points (poses x (N + 1)) whose actuator positions are computed at once (6 MB per
intermediate array), so that a plan's grid of millions of joint points fits in memory."""


def actuator_positions(
    solver: SlidingControlPoints, answer: Answer, geometry: CableGeometry
) -> np.ndarray:
    """(K, 3N + 1) cable lengths and drum angle of the solver's answers, as a controller has them.

    The joint angles are those of the trajectory (the tail frame turned with
    the drum, :func:`inverse_kinematics`), the lengths the cable model's
    (:func:`scdm.model.cables.joint_angles_to_cable_lengths`), and a feeder's
    drum angle is 0 (``np.nan_to_num``), exactly as
    :func:`scdm.hardware.plans.controller_trajectory` builds what the
    controllers check.
    """
    joints, drum = answer.joints, answer.drum_rotation
    n = joints.shape[1] - 1
    out = np.empty((joints.shape[0], CABLES_PER_SEGMENT * n + 1))
    # Poses in chunks: the kinematics' and the cable model's intermediates are a few arrays
    # of the chunk's joint points each, not of a whole plan's (each pose's row is its own).
    step = max(1, CHUNK_JOINT_POINTS // (n + 1))
    for start in range(0, joints.shape[0], step):
        part = slice(start, start + step)
        frames = solver.tail_frames(drum[part])
        angles = inverse_kinematics(joints[part], base_rotation=frames)
        out[part] = actuator_positions_of_angles(angles, drum[part], geometry)
    return out


def actuator_positions_of_angles(
    joint_angles: np.ndarray, drum_rotation: np.ndarray, geometry: CableGeometry
) -> np.ndarray:
    """(K, 3N + 1) cable lengths and drum angle from joint angles (K, N, 2) and drum rotations."""
    lengths = joint_angles_to_cable_lengths(joint_angles, geometry=geometry)
    drum = np.nan_to_num(np.asarray(drum_rotation, dtype=float))
    return np.concatenate([lengths, drum.reshape(-1, 1)], axis=1)


def actuator_excess(
    positions: np.ndarray, geometry: CableGeometry, period: float
) -> tuple[np.ndarray, np.ndarray]:
    """Worst ratio value / limit of the cable and drum limits, per cycle and per sample.

    The same finite differences as
    :func:`scdm.hardware.cables.check_actuator_limits` (speeds the forward
    differences over each cycle, accelerations the differences of those at
    the interior samples; the first and last sample have none) against the
    same limits: a limit holds where the ratio is at most 1.

    Args:
        positions: (K + 1, 3N + 1) cable lengths and drum angle (:func:`actuator_positions`).
        geometry: the limits.
        period: T (s).

    Returns:
        ``(over_v, over_a)`` of shapes (K,) and (K + 1,).
    """
    n = (positions.shape[1] - 1) // 3
    speed = np.diff(positions, axis=0) / period
    accel = np.diff(speed, axis=0) / period
    over_v = (np.abs(speed) / geometry.actuator_speed_limits(n)).max(axis=1, initial=0.0)
    over_a = np.zeros(positions.shape[0])
    over_a[1:-1] = (np.abs(accel) / geometry.actuator_acceleration_limits(n)).max(
        axis=1, initial=0.0
    )
    return over_v, over_a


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
    checks.drum = res.drum_rotation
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
    actuators: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Worst ratio value / limit of every time-scaling limit, per cycle and per sample.

    Returns ``(over_v, over_a)``: (K,) the largest speed-type ratio over each
    cycle (joint speeds, head speed, planning-angle rate, cable and drum
    speeds) and (K + 1,) the largest acceleration-type ratio at each sample.
    A limit holds where the ratio is at most 1 (+ :data:`LIMIT_RTOL`; the
    actuators' check, like the controllers', has no tolerance).

    Args:
        joints: (K + 1, N + 1, 3) joint points.
        head_lengths: (K + 1,) head sliding lengths.
        limits: the limits.
        gamma: (K + 1, N - 1) planning angles, needed for their rate limits.
        actuators: (K + 1, 3N + 1) cable lengths and drum angle
            (:func:`actuator_positions`), needed when ``limits.actuators`` is set.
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
    if limits.actuators is not None and actuators is not None and head_lengths.size > 1:
        av, aa = actuator_excess(actuators, limits.actuators, t)
        over_v, over_a = np.maximum(over_v, av), np.maximum(over_a, aa)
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
        self.drum = np.full(h.size, np.nan)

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
        if lim.actuators is not None and self.h.size > 1:
            self._actuators(lim.actuators)
        self._geometry()
        self.issues.sort(key=lambda i: (i.first_sample, i.kind, i.index))
        return self.issues, self.status

    def _actuators(self, geometry: CableGeometry) -> None:
        """Cable and drum speeds and accelerations, as the controllers check them (no tolerance)."""
        t = self.limits.period
        positions = actuator_positions_of_angles(self.angles, self.drum, geometry)
        speed = np.abs(np.diff(positions, axis=0)) / t
        accel = np.zeros(positions.shape)
        accel[1:-1] = np.abs(np.diff(positions, n=2, axis=0)) / (t * t)
        checks: tuple[tuple[IssueKind, np.ndarray, float, str, bool, Callable[[int], str]], ...] = (
            ("cable_speed", speed[:, :-1], geometry.max_cable_speed, "mm/s", True, _cable),
            (
                "cable_accel",
                accel[:, :-1],
                geometry.max_cable_acceleration,
                "mm/s^2",
                False,
                _cable,
            ),
            ("drum_speed", speed[:, -1:], geometry.max_drum_speed, "rad/s", True, _drum),
            ("drum_accel", accel[:, -1:], geometry.max_drum_acceleration, "rad/s^2", False, _drum),
        )
        for kind, values, limit, unit, interval, where in checks:
            self._motion(kind, values, limit, unit, interval=interval, where=where, rtol=0.0)

    def _motion(
        self,
        kind: IssueKind,
        values: np.ndarray,
        limit: float,
        unit: str,
        *,
        interval: bool,
        where: Callable[[int], str],
        rtol: float = LIMIT_RTOL,
    ) -> None:
        over = values > limit * (1.0 + rtol)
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
        theta = solver.windows().theta_at(self.window)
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


def _cable(i: int) -> str:
    return f"cable {i} (segment {i // 3}, hole {i % 3})"


def _drum(_: int) -> str:
    return "drum"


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
    "actuator_excess",
    "actuator_positions",
    "actuator_positions_of_angles",
    "breakpoints",
    "evaluate",
    "motion_excess",
]
