"""The planned motion as a value: joint points, angles and limit status per control sample.

A :class:`Trajectory` is what R-SCP (:mod:`scdm._rscp`) returns: the head
sliding lengths at every control period and everything the body does there,
with every limit checked *on the samples themselves* (see
:func:`finite_differences` for the exact definition) and every broken limit
reported with where it happens (:class:`MotionIssue`). Limits a time scaling
can fix (joint-point speed and acceleration, planning-angle rates, the
commanded head speed) are the planner's job; limits of the geometry (a
planning or joint angle over its limit, a control angle outside the working
range) are properties of the path and are reported, never hidden.

:func:`plan_for_controller` turns a plan into the
:class:`~scdm._controller.ControllerTrajectory` the controllers play.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import pathlib
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from scdm._control_points import WORKING_RANGE_HALF_WIDTH
from scdm._errors import Problem, ScdmError
from scdm._kinematics import inverse_kinematics
from scdm._planning_angle import planning_angles_from_joints
from scdm._robot import DrumBase
from scdm._scp import Answer, validate_lengths
from scdm._sliding_control_points import SlidingControlPoints

IssueKind = Literal[
    "velocity",
    "acceleration",
    "head_speed",
    "planning_rate",
    "planning_accel",
    "planning_angle",
    "joint_angle",
    "control_angle",
    "step",
]
"""What a :class:`MotionIssue` is about. The first five can be fixed by time scaling.

``step`` is a speed or acceleration over its limit where the solver's joint
points jump (:class:`Step`) by more than the limit allows in one cycle."""

#: Bit of :attr:`Trajectory.status` set for each kind of issue at a sample.
STATUS_BITS: dict[str, int] = {
    "velocity": 1,
    "acceleration": 2,
    "head_speed": 4,
    "planning_rate": 8,
    "planning_accel": 16,
    "planning_angle": 32,
    "joint_angle": 64,
    "control_angle": 128,
    "step": 256,
}
TIME_SCALING_KINDS = frozenset(
    {"velocity", "acceleration", "head_speed", "planning_rate", "planning_accel"}
)
LIMIT_RTOL = 1e-9
"""A motion value breaks its limit when it exceeds it by more than this (relative)."""
_ANGLE_TOL = 1e-9  # radians, as the solver's own checks


@dataclasses.dataclass(frozen=True)
class MotionLimits:
    """Limits a planned motion must hold on its samples.

    Attributes:
        v_max: limit of every joint point's speed (mm/s).
        a_max: limit of every joint point's acceleration (mm/s^2).
        period: control period T (s).
        head_speed: commanded head speed (mm/s): the head never slides faster
            (None: only the joint limits bound it).
        planning_rate_max: limit of |d gamma/dt| at every joint (rad/s), or None.
        planning_accel_max: limit of |d2 gamma/dt2| (rad/s^2), or None.
    """

    v_max: float
    a_max: float
    period: float
    head_speed: float | None = None
    planning_rate_max: float | None = None
    planning_accel_max: float | None = None

    def __post_init__(self) -> None:
        problems = []
        for name in ("v_max", "a_max", "period"):
            value = getattr(self, name)
            if not _positive(value):
                problems.append(Problem(name, f"must be a positive number, got {value!r}"))
        for name in ("head_speed", "planning_rate_max", "planning_accel_max"):
            value = getattr(self, name)
            if value is not None and not _positive(value):
                problems.append(Problem(name, f"must be a positive number or None, got {value!r}"))
        if problems:
            raise ScdmError(problems)
        for name in ("v_max", "a_max", "period"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @classmethod
    def from_scene(
        cls,
        scene: Any,
        *,
        v_max: float | None = None,
        a_max: float | None = None,
        period: float | None = None,
        head_speed: float | None = None,
        planning_rate_max: float | None = None,
        planning_accel_max: float | None = None,
    ) -> MotionLimits:
        """The scene's ``limits``, with any value given here taking precedence."""
        lim = scene.limits
        return cls(
            v_max=lim.v_max if v_max is None else v_max,
            a_max=lim.a_max if a_max is None else a_max,
            period=lim.period if period is None else period,
            head_speed=head_speed,
            planning_rate_max=planning_rate_max,
            planning_accel_max=planning_accel_max,
        )

    def to_dict(self) -> dict[str, float | None]:
        return dataclasses.asdict(self)


def _positive(value: object) -> bool:
    return (
        isinstance(value, int | float | np.floating | np.integer)
        and not isinstance(value, bool)
        and math.isfinite(float(value))
        and float(value) > 0
    )


@dataclasses.dataclass(frozen=True)
class MotionIssue:
    """A limit broken over a run of consecutive samples, and where.

    Attributes:
        kind: what is broken (see :data:`IssueKind`).
        where: the joint or control point, in words (e.g. ``joint 3``,
            ``path control point 1``).
        index: the joint index, planning-angle joint, or control point index.
        first_sample: first sample of the run.
        last_sample: last sample of the run.
        head_lengths: head sliding lengths (mm) at the first and last sample.
        worst_sample: the sample with the largest value.
        value: the largest value (mm/s, mm/s^2, deg/s, deg/s^2 or deg).
        limit: the limit, in the same unit.
        unit: the unit of ``value`` and ``limit``.
    """

    kind: IssueKind
    where: str
    index: int
    first_sample: int
    last_sample: int
    head_lengths: tuple[float, float]
    worst_sample: int
    value: float
    limit: float
    unit: str

    @property
    def fixable(self) -> bool:
        """True when a slower motion could hold the limit (a time-scaling limit)."""
        return self.kind in TIME_SCALING_KINDS

    def __str__(self) -> str:
        what = {
            "velocity": "speed",
            "acceleration": "acceleration",
            "head_speed": "head speed",
            "planning_rate": "planning-angle rate",
            "planning_accel": "planning-angle acceleration",
            "planning_angle": "planning angle",
            "joint_angle": "joint angle",
            "control_angle": "control angle deviation from 180 deg",
            "step": "speed or acceleration at a step of the joint points,",
        }[self.kind]
        a, b = self.head_lengths
        return (
            f"samples {self.first_sample}..{self.last_sample} (L_H {a:.3f}..{b:.3f}): "
            f"{self.where}: {what} {self.value:.4g} {self.unit} over the limit "
            f"{self.limit:.4g} {self.unit}"
        )

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["head_lengths"] = list(self.head_lengths)
        out["fixable"] = self.fixable
        out["message"] = str(self)
        return out


def finite_differences(values: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Speeds and accelerations of sampled points, exactly as every limit is checked.

    With samples x_0..x_K (K + 1 rows, any trailing shape; the last axis is
    the vector dimension) taken every T seconds:

    - v_k = |x_{k+1} - x_k| / T for k = 0..K-1 (the speed over cycle k);
    - a_k = |x_{k+1} - 2 x_k + x_{k-1}| / T^2 for k = 0..K, with
      x_{-1} = x_0 and x_{K+1} = x_K: the robot rests before the first
      sample and after the last, so starting and stopping count too.

    Args:
        values: (K + 1, ..., D) samples; D = 3 for points, 1 for angles.
        period: T (s).

    Returns:
        ``(v, a)`` of shapes (K, ...) and (K + 1, ...).
    """
    x = np.asarray(values, dtype=float)
    padded = np.concatenate([x[:1], x, x[-1:]], axis=0)
    step = padded[2:-1] - padded[1:-2]
    bend = padded[2:] - 2.0 * padded[1:-1] + padded[:-2]
    v = np.sqrt(np.einsum("...i,...i->...", step, step)) / period
    a = np.sqrt(np.einsum("...i,...i->...", bend, bend)) / period**2
    return v, a


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """A planned motion sampled at the control period.

    Its joint points are exactly ``SlidingControlPoints.follow(head_lengths)``.

    Attributes:
        t: (K + 1,) sample times (s), ``t[k] = t[0] + k * period``.
        head_lengths: (K + 1,) head sliding lengths (mm).
        joints: (K + 1, N + 1, 3) joint points (mm), tail first.
        joint_angles: (K + 1, N, 2) joint angles (alpha, beta), radians (Eq. 3).
        planning_angles: (K + 1, N - 1) planning angles gamma, radians (Eq. 14).
        drum_rotation: (K + 1,) drum rotation since L_H = 0 (rad); NaN for a feeder.
        status: (K + 1,) bit mask of the limits broken at each sample
            (:data:`STATUS_BITS`); 0 where every limit holds.
        issues: every limit broken, one entry per run of samples.
        period: control period T (s).
        limits: the limits the motion was planned and checked against.
        method: how it was planned (``optimal``, ``paper`` or ``none``).
        tail_frames: (K + 1, 3, 3) tail frame T_1 per sample (for kinematics).
    """

    t: np.ndarray
    head_lengths: np.ndarray
    joints: np.ndarray
    joint_angles: np.ndarray
    planning_angles: np.ndarray
    drum_rotation: np.ndarray
    status: np.ndarray
    issues: tuple[MotionIssue, ...]
    period: float
    limits: MotionLimits
    method: str
    tail_frames: np.ndarray

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Time from the first to the last sample (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def ok(self) -> bool:
        """True when every limit holds at every sample."""
        return not self.issues

    @property
    def motion_ok(self) -> bool:
        """True when every time-scaling limit (speed, acceleration, rates) holds."""
        return not any(i.fixable for i in self.issues)

    def joint_speeds(self) -> np.ndarray:
        """(K, N + 1) joint-point speeds v_k (mm/s), see :func:`finite_differences`."""
        return finite_differences(self.joints, self.period)[0]

    def joint_accelerations(self) -> np.ndarray:
        """(K + 1, N + 1) joint-point accelerations a_k (mm/s^2)."""
        return finite_differences(self.joints, self.period)[1]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data: times, lengths, joints, angles (degrees) and violations."""
        drum = None if np.isnan(self.drum_rotation).all() else np.degrees(self.drum_rotation)
        return {
            "t": self.t.tolist(),
            "head_lengths": self.head_lengths.tolist(),
            "joints": self.joints.tolist(),
            "joint_angles_deg": np.degrees(self.joint_angles).tolist(),
            "planning_angles_deg": np.degrees(self.planning_angles).tolist(),
            "drum_rotation_deg": None if drum is None else drum.tolist(),
            "status": self.status.tolist(),
            "violations": [i.to_dict() for i in self.issues],
            "ok": self.ok,
            "period": self.period,
            "method": self.method,
            "limits": self.limits.to_dict(),
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    def csv_header(self) -> list[str]:
        n = self.joints.shape[1] - 1
        cols = ["t", "head_length", "drum_rotation_deg", "status"]
        cols += [f"J{j}_{c}" for j in range(n + 1) for c in "xyz"]
        cols += [f"{name}{j}_deg" for j in range(n) for name in ("alpha", "beta")]
        cols += [f"gamma{j + 1}_deg" for j in range(n - 1)]
        return cols

    def to_csv(self, path: str | pathlib.Path) -> None:
        """Write one row per sample: t, L_H, drum rotation, status, joints, angles (degrees)."""
        k = self.n_samples
        table = np.column_stack(
            [
                self.t,
                self.head_lengths,
                np.degrees(self.drum_rotation),
                self.status,
                self.joints.reshape(k, -1),
                np.degrees(self.joint_angles).reshape(k, -1),
                np.degrees(self.planning_angles).reshape(k, -1),
            ]
        )
        with pathlib.Path(path).open("w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(self.csv_header())
            for row in table:
                writer.writerow(
                    ["" if math.isnan(x) else repr(float(x)) for x in row[:3]]
                    + [str(int(row[3]))]
                    + [repr(float(x)) for x in row[4:]]
                )


# ---------------------------------------------------------------------------- steps

STEP_EPS = 1e-7
"""One-sided limits of J(L_H) are taken this share of L away from a breakpoint."""
STEP_TOL = 1e-6
"""A jump larger than this share of L is a step (not the motion over 2 STEP_EPS)."""


@dataclasses.dataclass(frozen=True)
class Step:
    """A jump of the solver's joint points at one head sliding length.

    Where a joint leaves the drum after a padded unit, Algorithm 2's joint
    cuts the exit corner and the physical joint steps (see README, "The
    drum"). No time scaling can make such a jump slower than one cycle, so
    it costs at least ``size / T`` of speed and ``size / T^2`` of
    acceleration; where that is over a limit, the limit cannot be held.

    Attributes:
        head_length: where it happens (mm).
        size: (N + 1,) |J(L_H+) - J(L_H-)| of every joint point (mm).
        gamma_size: (N - 1,) the jump of every planning angle (rad).
    """

    head_length: float
    size: np.ndarray
    gamma_size: np.ndarray


def breakpoints(solver: SlidingControlPoints, lo: float, hi: float) -> np.ndarray:
    """Head lengths strictly inside (lo, hi) where J(L_H) may not be smooth, sorted.

    These are the window boundaries (J' jumps: the body changes control
    lines) and the lengths where a joint leaves the drum (found by bisection
    on the solver's own rule, so they follow it exactly).
    """
    tiny = 1e-9 * solver.link_length
    x = solver.windows().x_start[1:]
    out = [x[(x > lo + tiny) & (x < hi - tiny)]]
    query = solver.query()
    if solver.drum is not None and hasattr(query, "wound"):
        grid = np.linspace(lo, hi, max(2, math.ceil((hi - lo) / (0.25 * solver.link_length)) + 1))
        wound = query.wound(grid)
        cells = np.flatnonzero(wound[1:] != wound[:-1])
        a, b = grid[cells], grid[cells + 1]
        target = wound[cells]
        for _ in range(64):
            mid = 0.5 * (a + b)
            same = query.wound(mid) == target
            a, b = np.where(same, mid, a), np.where(same, b, mid)
        out.append(b[(b > lo + tiny) & (b < hi - tiny)])
    return np.unique(np.concatenate(out))


def find_steps(solver: SlidingControlPoints, points: np.ndarray) -> list[Step]:
    """The breakpoints ``points`` where the joint points jump (see :class:`Step`)."""
    if not points.size:
        return []
    eps = STEP_EPS * solver.link_length
    h = np.clip(np.stack([points - eps, points + eps], axis=1).ravel(), 0, solver.path_length)
    joints = solver.query().batch(h).joints.reshape(points.size, 2, -1, 3)
    size = np.linalg.norm(joints[:, 1] - joints[:, 0], axis=-1)
    gamma = planning_angles_from_joints(joints)
    gamma_size = np.abs(gamma[:, 1] - gamma[:, 0])
    jump = size.max(axis=1) > STEP_TOL * solver.link_length
    return [Step(float(points[i]), size[i], gamma_size[i]) for i in np.flatnonzero(jump)]


def step_floors(step: Step, limits: MotionLimits) -> tuple[float, float]:
    """The least (speed, acceleration) ratio to the limit a step costs: size / T and size / T^2."""
    t = limits.period
    fv = float(step.size.max()) / t / limits.v_max
    fa = float(step.size.max()) / t**2 / limits.a_max
    if step.gamma_size.size:
        g = float(step.gamma_size.max())
        if limits.planning_rate_max:
            fv = max(fv, g / t / limits.planning_rate_max)
        if limits.planning_accel_max:
            fa = max(fa, g / t**2 / limits.planning_accel_max)
    return fv, fa


def step_cycles(steps: list[Step], head_lengths: np.ndarray) -> np.ndarray:
    """(S,) the cycle k (samples k, k + 1) in which each step happens, -1 if none."""
    h = head_lengths
    out = np.full(len(steps), -1)
    for i, st in enumerate(steps):
        across = np.flatnonzero((h[:-1] - st.head_length) * (h[1:] - st.head_length) <= 0)
        if across.size:
            out[i] = int(across[0])
    return out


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
        raise ScdmError(Problem("head_lengths", "needs at least one head sliding length"))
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
    steps = find_steps(solver, breakpoints(solver, float(h.min()), float(h.max())))
    checks = _Checks(solver, h, limits, res.window, res.wound, joints, angles, gamma, steps)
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
        steps: list[Step],
    ) -> None:
        self.solver, self.h, self.limits = solver, h, limits
        self.steps = steps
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
            for kind, values, limit, unit, interval in (
                ("planning_rate", gv, lim.planning_rate_max, "deg/s", True),
                ("planning_accel", ga, lim.planning_accel_max, "deg/s^2", False),
            ):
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
        over = self._split_steps(kind, values, over, limit, unit, interval=interval)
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

    def _split_steps(
        self,
        kind: IssueKind,
        values: np.ndarray,
        over: np.ndarray,
        limit: float,
        unit: str,
        *,
        interval: bool,
    ) -> np.ndarray:
        """Report what a step of the joint points forces as ``step``; return the rest."""
        if not self.steps or kind == "head_speed":
            return over
        over = over.copy()
        gamma = kind.startswith("planning")
        name, step_unit = (_gamma_joint, "deg") if gamma else (_joint, "mm")
        for st, k in zip(self.steps, step_cycles(self.steps, self.h), strict=True):
            if k < 0:
                continue
            size = np.degrees(st.gamma_size) if gamma else st.size
            floor = size / self.limits.period ** (1 if interval else 2)
            # An excess in a cycle where the joint's own position steps is the step's doing
            # (the cycle has to carry the step); joints that do not step stay fixable.
            moves = size > 1e-9 * max(1.0, float(np.max(size)))
            del floor
            for r in [k] if interval else [k, k + 1]:
                last = r + 1 if interval else r
                for j in np.flatnonzero(over[r] & moves):
                    over[r, j] = False
                    self.status[r : last + 1] |= STATUS_BITS["step"]
                    where = (
                        f"{name(int(j))} ({kind}: its position steps {size[j]:.4g} "
                        f"{step_unit} at L_H={st.head_length:.3f})"
                    )
                    self._add("step", where, int(j), r, last, r, values[r, j], limit, unit)
        return over

    def _geometry(self) -> None:
        solver = self.solver
        robot = solver.robot
        joint_limit = robot.joint_limit if robot else math.radians(30.0)
        plan_limit = robot.planning_limit if robot else joint_limit
        over_gamma = self.gamma > plan_limit + _ANGLE_TOL
        self._angle_runs("planning_angle", self.gamma, over_gamma, plan_limit, _gamma_joint)
        worst_angle = np.abs(self.angles).max(axis=2)
        over_joint = worst_angle > joint_limit + _ANGLE_TOL
        self._angle_runs("joint_angle", worst_angle, over_joint, joint_limit, _joint)
        theta = solver.windows().theta[self.window]
        n = solver.n_links
        dev = np.abs(theta - np.pi)
        used = np.arange(n)[None, :] >= self.wound[:, None]
        over = used & (dev > WORKING_RANGE_HALF_WIDTH + _ANGLE_TOL)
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
                name, idx = solver.describe_window_point(int(self.window[worst]), j + 1)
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


# ---------------------------------------------------------------------------- controllers


def plan_for_controller(scene: Any, *, start: float | None, stop: float | None) -> Any:
    """Plan the scene's motion from ``start`` to ``stop`` with R-SCP, as a controller needs it.

    Args:
        scene: a :class:`~scdm.Scene`; its ``limits`` bound the motion.
        start: first head sliding length (mm); None for 0 (coiled).
        stop: last head sliding length (mm); None for the path's end.

    Returns:
        A :class:`~scdm._controller.ControllerTrajectory`: the R-SCP samples'
        joint angles, drum angle, joint points and per-sample tail frame
        (the base of forward kinematics), with the drum's centre and axis.
        Limits the plan could not hold are left for the controller's own
        check (:func:`~scdm._controller.check_trajectory`), which refuses it.

    Raises:
        ScdmError: unusable input (lengths off the path, bad limits).
    """
    from scdm._cables import CableGeometry
    from scdm._controller import ControllerTrajectory
    from scdm._rscp import plan

    traj = plan(scene, start=start, stop=stop)
    robot = scene.robot
    drum = robot.base if isinstance(robot.base, DrumBase) else None
    return ControllerTrajectory(
        t=traj.t,
        joint_angles=traj.joint_angles,
        drum_angle=np.nan_to_num(traj.drum_rotation),
        joints=traj.joints,
        period=traj.period,
        link_length=robot.link_length,
        base_position=traj.joints[:, 0],
        base_rotation=traj.tail_frames,
        cables=CableGeometry(joint_limit_deg=math.degrees(robot.joint_limit)),
        drum_center=None if drum is None else drum.center,
        drum_axis=None if drum is None else drum.axis,
    )


__all__ = [
    "STATUS_BITS",
    "MotionIssue",
    "MotionLimits",
    "Step",
    "Trajectory",
    "breakpoints",
    "find_steps",
    "evaluate",
    "finite_differences",
    "motion_excess",
    "plan_for_controller",
]
