"""Actuator and joint limits of a cable-driven trajectory, and the cable model's re-exports.

The cable-length model itself (lengths from joint angles and back) is part of the
robot model: :mod:`scdm.model.cables`. The drum rotation is one more actuator,
numbered after the 3N cables.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np

from scdm.model.cables import (
    cable_lengths_to_joint_angles,
    joint_angles_to_cable_lengths,
)
from scdm.model.cables import check_angles as _check_angles
from scdm.scene.cable_geometry import (
    CABLES_PER_SEGMENT,
    CableGeometry,
    geometry_problems,
    parse_cable_geometry,
)
from scdm.tolerances import ROUNDING_RTOL


@dataclasses.dataclass(frozen=True)
class LimitViolation:
    """A limit broken along a trajectory: which actuator or joint, how badly, when.

    Attributes:
        quantity: what is over its limit.
        index: actuator number (cables 0 .. 3N-1, drum 3N) or joint number.
        name: readable name, e.g. ``"cable 7 (segment 2, hole 1)"``.
        first_time: time (s) of the first sample over the limit.
        worst_time: time (s) of the worst sample.
        worst_value: the worst value (signed; mm/s, mm/s^2, rad/s, rad/s^2 or rad).
        limit: the limit (same unit, positive).
        samples: how many samples are over the limit.
    """

    quantity: Literal["speed", "acceleration", "joint angle"]
    index: int
    name: str
    first_time: float
    worst_time: float
    worst_value: float
    limit: float
    samples: int

    def __str__(self) -> str:
        unit = _UNITS[(self.quantity, self.name == "drum")]
        scale = math.degrees(1.0) if self.quantity == "joint angle" else 1.0
        return (
            f"{self.name}: {self.quantity} {self.worst_value * scale:.4g} {unit} exceeds "
            f"{self.limit * scale:.4g} {unit} at t={self.worst_time:.3f} s "
            f"(first at t={self.first_time:.3f} s, {self.samples} samples)"
        )


_UNITS = {
    ("speed", False): "mm/s",
    ("speed", True): "rad/s",
    ("acceleration", False): "mm/s^2",
    ("acceleration", True): "rad/s^2",
    ("joint angle", False): "deg",
}


def actuator_name(index: int, n_segments: int) -> str:
    """Readable name of actuator ``index`` of a chain of ``n_segments``."""
    if index == CABLES_PER_SEGMENT * n_segments:
        return "drum"
    seg, hole = divmod(index, CABLES_PER_SEGMENT)
    return f"cable {index} (segment {seg}, hole {hole})"


def check_actuator_limits(
    cable_lengths: np.ndarray,
    drum_angle: np.ndarray,
    *,
    period: float,
    geometry: CableGeometry,
    start_time: float = 0.0,
) -> list[LimitViolation]:
    """Cable and drum speeds and accelerations along a trajectory against the limits.

    Speeds are forward differences at the control period (assigned to the
    later sample, where the move must be finished), accelerations the
    differences of those speeds.

    Args:
        cable_lengths: (T, 3N) lengths (mm) at the control samples.
        drum_angle: (T,) drum angles (rad).
        period: control period (s).
        geometry: limits.
        start_time: time of sample 0 (s).

    Returns:
        One violation per actuator and quantity over its limit, in actuator order.
    """
    positions = np.column_stack([np.asarray(cable_lengths, float), np.asarray(drum_angle, float)])
    n = (positions.shape[1] - 1) // CABLES_PER_SEGMENT
    speed = np.diff(positions, axis=0) / period
    accel = np.diff(speed, axis=0) / period
    found = _violations(
        "speed", speed, geometry.actuator_speed_limits(n), start_time + period, period, n
    )
    found += _violations(
        "acceleration",
        accel,
        geometry.actuator_acceleration_limits(n),
        start_time + period,
        period,
        n,
    )
    return sorted(found, key=lambda v: (v.index, v.quantity))


def check_joint_limits(
    joint_angles: np.ndarray, *, geometry: CableGeometry, period: float, start_time: float = 0.0
) -> list[LimitViolation]:
    """Joint angles (T, N, 2) against the joint limit: one violation per joint over it."""
    angles = _check_angles(joint_angles)
    t_count, n = angles.shape[0], angles.shape[1]
    flat = angles.reshape(t_count, 2 * n)
    limit = np.full(2 * n, geometry.joint_limit + ROUNDING_RTOL)
    found = _violations("joint angle", flat, limit, start_time, period, n)
    return [
        dataclasses.replace(
            v,
            index=v.index // 2,
            name=f"joint {v.index // 2} {'alpha' if v.index % 2 == 0 else 'beta'}",
            limit=geometry.joint_limit,
        )
        for v in found
    ]


def _violations(
    quantity: Literal["speed", "acceleration", "joint angle"],
    values: np.ndarray,
    limits: np.ndarray,
    first_sample_time: float,
    period: float,
    n_segments: int,
) -> list[LimitViolation]:
    over = np.abs(values) > limits[None, :]
    out: list[LimitViolation] = []
    for index in np.flatnonzero(over.any(axis=0)):
        column = values[:, index]
        worst = int(np.argmax(np.abs(column)))
        out.append(
            LimitViolation(
                quantity=quantity,
                index=int(index),
                name=actuator_name(int(index), n_segments),
                first_time=first_sample_time + period * int(np.argmax(over[:, index])),
                worst_time=first_sample_time + period * worst,
                worst_value=float(column[worst]),
                limit=float(limits[index]),
                samples=int(over[:, index].sum()),
            )
        )
    return out


# CableGeometry and its parser are the robot's data (scdm.scene) and the cable model is the
# robot model's (scdm.model); they are re-exported here because every user of the limits needs them.
__all__ = [
    "CABLES_PER_SEGMENT",
    "CableGeometry",
    "LimitViolation",
    "actuator_name",
    "cable_lengths_to_joint_angles",
    "check_actuator_limits",
    "check_joint_limits",
    "geometry_problems",
    "joint_angles_to_cable_lengths",
    "parse_cable_geometry",
]
