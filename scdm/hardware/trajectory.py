"""What a planned motion looks like to the actuators, and the limits it must keep.

A :class:`ControllerTrajectory` is the plan sampled at the control period
(joint angles, drum angle, planned joint points and the base frame for forward
kinematics). :func:`trajectory_targets` turns it into actuator targets (3N
cable lengths and the drum angle per sample) and :func:`check_trajectory`
lists every joint, speed or acceleration limit it breaks, so a controller can
refuse it before anything moves.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scdm.errors import Problem
from scdm.hardware.cables import (
    CableGeometry,
    LimitViolation,
    check_actuator_limits,
    check_joint_limits,
    joint_angles_to_cable_lengths,
)
from scdm.hardware.errors import ControllerError
from scdm.model.kinematics import forward_kinematics


@dataclasses.dataclass(frozen=True)
class ControllerTrajectory:
    """A planned motion sampled at the control period, as a controller needs it.

    Attributes:
        t: (T,) sample times (s), ``t[k] = t[0] + k * period``.
        joint_angles: (T, N, 2) joint angles (alpha, beta), radians, tail first.
        drum_angle: (T,) drum rotation (rad).
        joints: (T, N + 1, 3) planned joint points (mm), tail first.
        period: control period (s).
        link_length: L (mm).
        base_position: (T, 3) or (3,) tail joint position for forward kinematics.
        base_rotation: (T, 3, 3) or (3, 3) tail frame T_1 (columns x, y, z).
        cables: cable geometry and actuator limits.
        drum_center: (3,) drum centre, or None. With the axis, it lets the
            measured drum angle move the base frame (the tail turns with the
            drum), so drum tracking errors show in the joint points.
        drum_axis: (3,) unit drum axis, or None.
    """

    t: np.ndarray
    joint_angles: np.ndarray
    drum_angle: np.ndarray
    joints: np.ndarray
    period: float
    link_length: float
    base_position: np.ndarray
    base_rotation: np.ndarray
    cables: CableGeometry = CableGeometry()
    drum_center: np.ndarray | None = None
    drum_axis: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        n_samples = t.shape[0] if t.ndim == 1 else 0
        fields = {
            "t": t,
            "joint_angles": np.asarray(self.joint_angles, dtype=float),
            "drum_angle": np.asarray(self.drum_angle, dtype=float),
            "joints": np.asarray(self.joints, dtype=float),
            "base_position": np.array(
                np.broadcast_to(self.base_position, (n_samples, 3)), dtype=float
            )
            if np.shape(self.base_position) in ((3,), (n_samples, 3))
            else np.asarray(self.base_position, dtype=float),
            "base_rotation": np.array(
                np.broadcast_to(self.base_rotation, (n_samples, 3, 3)), dtype=float
            )
            if np.shape(self.base_rotation) in ((3, 3), (n_samples, 3, 3))
            else np.asarray(self.base_rotation, dtype=float),
        }
        if self.drum_center is not None:
            fields["drum_center"] = np.asarray(self.drum_center, dtype=float)
        if self.drum_axis is not None:
            axis = np.asarray(self.drum_axis, dtype=float)
            fields["drum_axis"] = axis / np.linalg.norm(axis)
        for name, value in fields.items():
            object.__setattr__(self, name, value)
        problems = _trajectory_problems(self)
        if problems:
            raise ControllerError(problems)

    @property
    def n_samples(self) -> int:
        """T, the number of control samples."""
        return int(self.t.shape[0])

    @property
    def n_links(self) -> int:
        """N, the number of links (and joints)."""
        return int(self.joint_angles.shape[1])

    @property
    def n_cables(self) -> int:
        """3N cable actuators (the drum comes on top)."""
        return 3 * self.n_links


def trajectory_from_angles(
    joint_angles: np.ndarray,
    *,
    period: float,
    link_length: float,
    base_position: np.ndarray,
    base_rotation: np.ndarray,
    drum_angle: np.ndarray | None = None,
    start_time: float = 0.0,
    cables: CableGeometry | None = None,
    drum_center: np.ndarray | None = None,
    drum_axis: np.ndarray | None = None,
) -> ControllerTrajectory:
    """A trajectory from joint angles (T, N, 2), with planned joints by forward kinematics.

    The base frame may be fixed ((3,), (3, 3)) or per sample ((T, 3), (T, 3, 3));
    the drum angle defaults to zero throughout.
    """
    angles = np.asarray(joint_angles, dtype=float)
    t_count = angles.shape[0]
    joints = forward_kinematics(
        angles,
        base_position=np.asarray(base_position, dtype=float),
        base_rotation=np.asarray(base_rotation, dtype=float),
        link_length=link_length,
    )
    return ControllerTrajectory(
        t=start_time + period * np.arange(t_count),
        joint_angles=angles,
        drum_angle=np.zeros(t_count) if drum_angle is None else drum_angle,
        joints=joints,
        period=period,
        link_length=link_length,
        base_position=base_position,
        base_rotation=base_rotation,
        cables=CableGeometry() if cables is None else cables,
        drum_center=drum_center,
        drum_axis=drum_axis,
    )


def _trajectory_problems(traj: ControllerTrajectory) -> list[Problem]:
    where = "trajectory"
    t_count = traj.t.shape[0] if traj.t.ndim == 1 else -1
    if t_count < 1:
        return [Problem(f"{where}.t", f"expected a non-empty (T,) array, got {traj.t.shape}")]
    n = traj.joint_angles.shape[1] if traj.joint_angles.ndim == 3 else -1
    expected = {
        "joint_angles": (t_count, n, 2),
        "drum_angle": (t_count,),
        "joints": (t_count, n + 1, 3),
        "base_position": (t_count, 3),
        "base_rotation": (t_count, 3, 3),
    }
    problems = [
        Problem(f"{where}.{name}", f"expected shape {shape}, got {getattr(traj, name).shape}")
        for name, shape in expected.items()
        if n < 1 or getattr(traj, name).shape != shape
    ]
    for name in ("drum_center", "drum_axis"):
        value = getattr(traj, name)
        if value is not None and value.shape != (3,):
            problems.append(Problem(f"{where}.{name}", f"expected shape (3,), got {value.shape}"))
    if (traj.drum_center is None) != (traj.drum_axis is None):
        problems.append(Problem(where, "give both drum_center and drum_axis, or neither"))
    if not traj.period > 0:
        problems.append(Problem(f"{where}.period", f"must be positive, got {traj.period!r}"))
    elif t_count > 1 and not np.allclose(np.diff(traj.t), traj.period, rtol=1e-6, atol=1e-9):
        problems.append(Problem(f"{where}.t", f"samples are not {traj.period} s apart"))
    if not traj.link_length > 0:
        problems.append(Problem(f"{where}.link_length", "must be positive"))
    for name in ("t", "joint_angles", "drum_angle", "joints"):
        if not np.all(np.isfinite(getattr(traj, name))):
            problems.append(Problem(f"{where}.{name}", "contains NaN or infinite values"))
    return problems


@dataclasses.dataclass(frozen=True)
class ActuatorTargets:
    """Actuator positions per control sample.

    Attributes:
        t: (T,) sample times (s).
        positions: (T, 3N + 1) cable lengths (mm), then the drum angle (rad).
        period: control period (s).
    """

    t: np.ndarray
    positions: np.ndarray
    period: float

    @property
    def cable_lengths(self) -> np.ndarray:
        """(T, 3N) cable lengths (mm)."""
        return self.positions[:, :-1]

    @property
    def drum_angle(self) -> np.ndarray:
        """(T,) drum angles (rad)."""
        return self.positions[:, -1]


def trajectory_targets(trajectory: ControllerTrajectory) -> ActuatorTargets:
    """Cable lengths and drum angle for every sample of ``trajectory``."""
    lengths = joint_angles_to_cable_lengths(trajectory.joint_angles, geometry=trajectory.cables)
    positions = np.column_stack([lengths, trajectory.drum_angle])
    return ActuatorTargets(t=trajectory.t, positions=positions, period=trajectory.period)


def check_trajectory(
    trajectory: ControllerTrajectory, *, targets: ActuatorTargets | None = None
) -> list[LimitViolation]:
    """Every joint, actuator speed and actuator acceleration limit ``trajectory`` breaks."""
    targets = trajectory_targets(trajectory) if targets is None else targets
    geometry, period, t0 = trajectory.cables, trajectory.period, float(trajectory.t[0])
    found = check_joint_limits(
        trajectory.joint_angles, geometry=geometry, period=period, start_time=t0
    )
    found += check_actuator_limits(
        targets.cable_lengths,
        targets.drum_angle,
        period=period,
        geometry=geometry,
        start_time=t0,
    )
    return found


__all__ = [
    "ActuatorTargets",
    "ControllerTrajectory",
    "check_trajectory",
    "trajectory_from_angles",
    "trajectory_targets",
]
