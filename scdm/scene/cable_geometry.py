"""Where a robot's cables run and how fast their actuators may move: plain data of the robot.

The scene's optional ``robot.cables`` section, validated. The cable-length
model that uses it (lengths from joint angles and back, actuator limit
checks) is hardware: :mod:`scdm.hardware.cables`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from scdm.errors import Problem
from scdm.scene.bounds import MAX_COORDINATE, excerpt, finite_float

CABLES_PER_SEGMENT = 3


@dataclasses.dataclass(frozen=True)
class CableGeometry:
    """Where the cables run and how fast their actuators may move.

    Defaults suit a 200 mm link of 40 mm diameter.

    Attributes:
        radius: r_c, radius of the cable holes on the discs (mm).
        h_before: h1, distance of the disc before a joint from its centre (mm).
        h_after: h2, distance of the disc after a joint from its centre (mm).
        offset_deg: angle of the first hole from the link's +Y axis (degrees);
            the other two follow at +120 and +240.
        stagger_deg: extra turn of the holes per segment (degrees), so that
            the cables of segment s sit at ``offset + s * stagger``. Zero puts
            all segments' cables at the same three angles.
        max_cable_speed: actuator limit on |dl/dt| (mm/s).
        max_cable_acceleration: actuator limit on |d2l/dt2| (mm/s^2).
        max_drum_speed: limit on the drum's angular speed (rad/s).
        max_drum_acceleration: limit on the drum's angular acceleration (rad/s^2).
        joint_limit_deg: limit of |alpha| and |beta| (degrees), 30 in the paper.
    """

    radius: float = 15.0
    h_before: float = 10.0
    h_after: float = 10.0
    offset_deg: float = 0.0
    stagger_deg: float = 0.0
    max_cable_speed: float = 50.0
    max_cable_acceleration: float = 500.0
    max_drum_speed: float = 0.5
    max_drum_acceleration: float = 2.0
    joint_limit_deg: float = 30.0

    @property
    def joint_limit(self) -> float:
        """Joint limit in radians."""
        return math.radians(self.joint_limit_deg)

    def hole_angles(self, n_segments: int) -> np.ndarray:
        """Angles phi (radians) of every segment's three holes, (N, 3)."""
        seg = np.arange(n_segments)[:, None] * self.stagger_deg
        return np.radians(self.offset_deg + seg + 120.0 * np.arange(3)[None, :])

    def actuator_speed_limits(self, n_segments: int) -> np.ndarray:
        """Speed limits of the 3N cables and the drum, (3N + 1,)."""
        return _per_actuator(n_segments, self.max_cable_speed, self.max_drum_speed)

    def actuator_acceleration_limits(self, n_segments: int) -> np.ndarray:
        """Acceleration limits of the 3N cables and the drum, (3N + 1,)."""
        return _per_actuator(n_segments, self.max_cable_acceleration, self.max_drum_acceleration)

    def straight_lengths(self, n_segments: int) -> np.ndarray:
        """Cable lengths (3N,) of a straight chain: (s + 1)(h1 + h2) for segment s."""
        seg = np.repeat(np.arange(1, n_segments + 1), CABLES_PER_SEGMENT)
        return seg * (self.h_before + self.h_after)


def _per_actuator(n_segments: int, cable: float, drum: float) -> np.ndarray:
    return np.append(np.full(CABLES_PER_SEGMENT * n_segments, cable), drum)


_POSITIVE_FIELDS = (
    "radius",
    "h_before",
    "h_after",
    "max_cable_speed",
    "max_cable_acceleration",
    "max_drum_speed",
    "max_drum_acceleration",
    "joint_limit_deg",
)
_ANY_FIELDS = ("offset_deg", "stagger_deg")


def parse_cable_geometry(
    value: object, *, location: str = "robot.cables"
) -> tuple[CableGeometry, list[Problem]]:
    """Read the optional ``cables`` section of a scene.

    Args:
        value: the section as loaded (a mapping of field name to number), or
            None when the scene has no such section (defaults apply).
        location: where the section is, for problem messages.

    Returns:
        The geometry (defaults stand in for fields with problems) and the
        problems found: unknown fields, non-numbers, non-positive sizes or
        limits, holes outside the joint's reach.
    """
    if value is None:
        return CableGeometry(), []
    if not isinstance(value, Mapping):
        return CableGeometry(), [Problem(location, f"expected a mapping, got {_kind(value)}")]
    problems: list[Problem] = []
    fields: dict[str, float] = {}
    for key, item in value.items():
        where = f"{location}.{key}"
        if key not in _POSITIVE_FIELDS and key not in _ANY_FIELDS:
            known = ", ".join(_POSITIVE_FIELDS + _ANY_FIELDS)
            problems.append(Problem(where, f"unknown field (known: {known})"))
        elif (number := finite_float(item)) is None or abs(number) > MAX_COORDINATE:
            problems.append(
                Problem(
                    where,
                    f"expected a finite number within +-{MAX_COORDINATE:g}, got {excerpt(item)}",
                )
            )
        elif key in _POSITIVE_FIELDS and number <= 0:
            problems.append(Problem(where, f"must be positive, got {excerpt(item)}"))
        else:
            fields[key] = number
    geometry = CableGeometry(**fields)
    if not problems:
        problems = geometry_problems(geometry, location=location)
    return geometry, problems


def geometry_problems(geometry: CableGeometry, *, location: str = "robot.cables") -> list[Problem]:
    """What makes ``geometry`` unusable: a joint limit of 90 degrees or more, or holes so
    far out that the discs would meet at the joint limit (``radius * tan(limit)`` reaching
    ``h_before + h_after``), where three lengths no longer fix the bend reliably."""
    if geometry.joint_limit_deg >= 90.0:
        return [Problem(f"{location}.joint_limit_deg", "must be below 90 degrees")]
    reach = geometry.radius * math.tan(geometry.joint_limit)
    gap = geometry.h_before + geometry.h_after
    if reach >= gap:
        return [
            Problem(
                location,
                f"holes at radius {geometry.radius:g} mm meet across a joint bent to "
                f"{geometry.joint_limit_deg:g} deg: h_before + h_after ({gap:g} mm) must "
                f"exceed radius * tan(limit) ({reach:.3g} mm)",
            )
        ]
    return []


def _kind(value: object) -> str:
    return type(value).__name__


__all__ = ["CABLES_PER_SEGMENT", "CableGeometry", "geometry_problems", "parse_cable_geometry"]
