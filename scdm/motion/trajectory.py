"""The planned motion as a value: samples, the limits it was checked against, what broke.

A :class:`Trajectory` is what R-SCP (:func:`scdm.motion.plan`) returns: the
head sliding lengths at every control period and everything the body does
there, with every limit checked *on the samples themselves* (see
:func:`finite_differences` for the exact definition) and every broken limit
reported with where it happens (:class:`MotionIssue`). The checking itself
is :mod:`scdm.motion.limits`; this module holds only the values and their
CSV/JSON forms.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import pathlib
from typing import Any, Literal

import numpy as np

from scdm.errors import InputError, Problem
from scdm.scene.cable_geometry import CableGeometry
from scdm.scene.scene_file import Scene

IssueKind = Literal[
    "velocity",
    "acceleration",
    "head_speed",
    "planning_rate",
    "planning_accel",
    "planning_angle",
    "joint_angle",
    "control_angle",
    "cable_speed",
    "cable_accel",
    "drum_speed",
    "drum_accel",
]
"""What a :class:`MotionIssue` is about. The planning and geometry angles (``planning_angle``,
``joint_angle``, ``control_angle``) are properties of the path, reported where they occur;
every other kind can be fixed by time scaling."""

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
    "cable_speed": 256,
    "cable_accel": 512,
    "drum_speed": 1024,
    "drum_accel": 2048,
}
TIME_SCALING_KINDS = frozenset(
    {
        "velocity",
        "acceleration",
        "head_speed",
        "planning_rate",
        "planning_accel",
        "cable_speed",
        "cable_accel",
        "drum_speed",
        "drum_accel",
    }
)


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
        actuators: the robot's cables and drum, whose speed and acceleration
            limits (``max_cable_speed`` ... ``max_drum_acceleration``) the
            motion must hold too, checked on the samples as the controllers
            check them (:func:`scdm.motion.limits.motion_excess`); None: only
            the limits above. :meth:`from_scene` fills it from the robot.
    """

    v_max: float
    a_max: float
    period: float
    head_speed: float | None = None
    planning_rate_max: float | None = None
    planning_accel_max: float | None = None
    actuators: CableGeometry | None = None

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
        act = self.actuators
        if act is not None:
            if not isinstance(act, CableGeometry):
                problems.append(
                    Problem("actuators", f"must be a CableGeometry or None, got {act!r}")
                )
            else:
                for name in _ACTUATOR_FIELDS:
                    value = getattr(act, name)
                    if not _positive(value):
                        problems.append(
                            Problem(
                                f"actuators.{name}", f"must be a positive number, got {value!r}"
                            )
                        )
        if problems:
            raise InputError(problems)
        for name in ("v_max", "a_max", "period"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        *,
        v_max: float | None = None,
        a_max: float | None = None,
        period: float | None = None,
        head_speed: float | None = None,
        planning_rate_max: float | None = None,
        planning_accel_max: float | None = None,
        actuators: bool = True,
    ) -> MotionLimits:
        """The scene's ``limits``, with any value given here taking precedence.

        ``actuators``: hold the robot's cable and drum limits too
        (``scene.robot.cable_geometry()``); False leaves them to a later check.
        """
        lim = scene.limits
        return cls(
            v_max=lim.v_max if v_max is None else v_max,
            a_max=lim.a_max if a_max is None else a_max,
            period=lim.period if period is None else period,
            head_speed=head_speed,
            planning_rate_max=planning_rate_max,
            planning_accel_max=planning_accel_max,
            actuators=scene.robot.cable_geometry() if actuators else None,
        )

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "actuators"
        }
        act = self.actuators
        out["actuators"] = (
            None if act is None else {name: getattr(act, name) for name in _ACTUATOR_FIELDS}
        )
        return out


_ACTUATOR_FIELDS = (
    "max_cable_speed",
    "max_cable_acceleration",
    "max_drum_speed",
    "max_drum_acceleration",
)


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
        control_point: the path control point concerned (control angles), or None.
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
    control_point: int | None = None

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
            "cable_speed": "cable speed",
            "cable_accel": "cable acceleration",
            "drum_speed": "drum speed",
            "drum_accel": "drum acceleration",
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


def staggered_cables(limits: MotionLimits) -> bool:
    """Whether the limits hold cables whose holes are staggered (a cable model of N^2 per pose)."""
    return limits.actuators is not None and limits.actuators.stagger_deg != 0.0


__all__ = [
    "IssueKind",
    "STATUS_BITS",
    "TIME_SCALING_KINDS",
    "MotionIssue",
    "MotionLimits",
    "Trajectory",
    "finite_differences",
    "staggered_cables",
]
