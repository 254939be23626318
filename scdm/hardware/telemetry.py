"""What a controller measured: joint points of measured angles, per-sample telemetry, tracking."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.hardware.cables import (
    cable_lengths_to_joint_angles,
)
from scdm.hardware.trajectory import ControllerTrajectory
from scdm.model.kinematics import axis_angle_matrix, forward_kinematics


def actual_joints(
    trajectory: ControllerTrajectory,
    *,
    index: np.ndarray,
    joint_angles: np.ndarray,
    drum_angle: np.ndarray,
) -> np.ndarray:
    """Joint points (K, N + 1, 3) of measured joint angles (K, N, 2) at samples ``index`` (K,).

    The base frame is the planned one at each sample, turned about the drum
    axis by the drum's deviation from plan when the trajectory has a drum.
    """
    index = np.asarray(index, dtype=int)
    position = trajectory.base_position[index]
    rotation = trajectory.base_rotation[index]
    if trajectory.drum_center is not None and trajectory.drum_axis is not None:
        turn = axis_angle_matrix(trajectory.drum_axis, drum_angle - trajectory.drum_angle[index])
        center = trajectory.drum_center
        position = center + np.einsum("kij,kj->ki", turn, position - center)
        rotation = turn @ rotation
    return forward_kinematics(
        joint_angles,
        base_position=position,
        base_rotation=rotation,
        link_length=trajectory.link_length,
    )


@dataclasses.dataclass(frozen=True)
class Telemetry:
    """One measurement turned into the robot's actual shape and its error against the plan.

    Attributes:
        index: the trajectory sample the robot should be at.
        time: that sample's time (s).
        cable_lengths: (3N,) measured cable lengths (mm).
        drum_angle: measured drum angle (rad).
        joint_angles: (N, 2) joint angles from the measured lengths (rad).
        joints: (N + 1, 3) actual joint points by forward kinematics (mm).
        planned_joints: (N + 1, 3) planned joint points at that sample (mm).
        joint_errors: (N + 1,) distance of each actual joint from plan (mm).
    """

    index: int
    time: float
    cable_lengths: np.ndarray
    drum_angle: float
    joint_angles: np.ndarray
    joints: np.ndarray
    planned_joints: np.ndarray
    joint_errors: np.ndarray

    @property
    def tracking_error(self) -> float:
        """Largest joint error (mm)."""
        return float(np.max(self.joint_errors))

    @property
    def tip_error(self) -> float:
        """Error of the head joint (mm)."""
        return float(self.joint_errors[-1])


def telemetry_from_measurements(
    trajectory: ControllerTrajectory,
    *,
    index: np.ndarray,
    positions: np.ndarray,
    initial: np.ndarray | None = None,
) -> list[Telemetry]:
    """Telemetry for measured actuator positions (K, 3N + 1) at samples ``index`` (K,), batched.

    Measured cables need not be consistent (slack, drives lagging unevenly, a
    stuck drive): each joint gets the least-squares bend, and its misfit shows
    in the tracking error rather than ending the run (the following-error
    check against the targets is what faults a run).

    The cable model starts each joint from a warm start, ``initial`` (K, N, 2)
    if given (e.g. the commanded angles), else the planned angles at ``index``:
    a robot that tracks its plan is then a Gauss-Newton step or two from it, and
    the result does not depend on the start (only the time it takes).
    """
    index = np.asarray(index, dtype=int)
    positions = np.asarray(positions, dtype=float)
    warm = trajectory.joint_angles[index] if initial is None else initial
    angles = cable_lengths_to_joint_angles(
        positions[:, :-1], geometry=trajectory.cables, max_residual=math.inf, initial=warm
    )
    joints = actual_joints(
        trajectory, index=index, joint_angles=angles, drum_angle=positions[:, -1]
    )
    planned = trajectory.joints[index]
    errors = np.linalg.norm(joints - planned, axis=-1)
    return [
        Telemetry(
            index=int(k),
            time=float(trajectory.t[k]),
            cable_lengths=positions[i, :-1],
            drum_angle=float(positions[i, -1]),
            joint_angles=angles[i],
            joints=joints[i],
            planned_joints=planned[i],
            joint_errors=errors[i],
        )
        for i, k in enumerate(index)
    ]


@dataclasses.dataclass(frozen=True)
class TrackingSummary:
    """Tracking error over the measurements of one run.

    Attributes:
        samples: number of measurements.
        max_error: the largest joint error seen (mm).
        mean_error: mean over measurements of the largest joint error (mm).
        max_tip_error: the largest head error (mm).
        final_tip_error: head error at the last measurement (mm).
        worst_time: trajectory time of the largest error (s).
        worst_joint: joint of the largest error.
    """

    samples: int
    max_error: float
    mean_error: float
    max_tip_error: float
    final_tip_error: float
    worst_time: float
    worst_joint: int


def summarise_tracking(telemetry: list[Telemetry]) -> TrackingSummary | None:
    """Summary of a run's telemetry, None if there is none."""
    if not telemetry:
        return None
    errors = np.stack([item.joint_errors for item in telemetry])
    worst_sample, worst_joint = np.unravel_index(int(np.argmax(errors)), errors.shape)
    return TrackingSummary(
        samples=len(telemetry),
        max_error=float(errors.max()),
        mean_error=float(errors.max(axis=1).mean()),
        max_tip_error=float(errors[:, -1].max()),
        final_tip_error=float(errors[-1, -1]),
        worst_time=telemetry[int(worst_sample)].time,
        worst_joint=int(worst_joint),
    )


__all__ = [
    "Telemetry",
    "TrackingSummary",
    "actual_joints",
    "summarise_tracking",
    "telemetry_from_measurements",
]
