"""The robot: a chain of equal links fed from a base (a rotating drum or a fixed feeder).

The C-CDHRM of the paper coils its body on a drum: the joints still wound lie
on the drum circle, one chord L apart, so a wound joint bends by
``2 asin(L / 2r)``. A feeder base instead gives the base control points
explicitly (a straight or curved guide).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.rotations import axis_angle_matrix, frame_from_direction
from scdm.scene.cable_geometry import CableGeometry, default_cable_geometry
from scdm.tolerances import ROUNDING_RTOL


def _same_arrays(a: object, b: object, names: tuple[str, ...]) -> bool:
    return type(a) is type(b) and all(np.array_equal(getattr(a, n), getattr(b, n)) for n in names)


@dataclasses.dataclass(frozen=True, eq=False)
class DrumBase:
    """A rotating drum the body is wound on (coiled feeding).

    Attributes:
        center: (3,) centre of the drum circle.
        radius: radius of the circle the joints lie on when wound.
        axis: (3,) unit rotation axis. Uncoiling turns the drum positively
            about it (right-hand rule).
    """

    center: np.ndarray
    radius: float
    axis: np.ndarray

    def __post_init__(self) -> None:
        axis = np.asarray(self.axis, dtype=float)
        object.__setattr__(self, "center", np.asarray(self.center, dtype=float))
        object.__setattr__(self, "axis", axis / np.linalg.norm(axis))

    def __eq__(self, other: object) -> bool:
        return _same_arrays(self, other, ("center", "radius", "axis"))

    __hash__ = None  # type: ignore[assignment]

    def angle_step(self, link_length: float) -> float:
        """Angle between neighbouring wound joints, 2 asin(L / 2r)."""
        return 2.0 * math.asin(link_length / (2.0 * self.radius))

    def plane_axes(self, exit_point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """In-plane axes (e1, e2): e1 points at ``exit_point``, angles grow towards the tail."""
        rel = np.asarray(exit_point, dtype=float) - self.center
        e1 = rel - np.dot(rel, self.axis) * self.axis
        e1 /= np.linalg.norm(e1)
        return e1, np.cross(e1, self.axis)

    def circle_error(self, point: np.ndarray) -> float:
        """Distance (mm) from ``point`` to the drum circle."""
        rel = np.asarray(point, dtype=float) - self.center
        axial = float(np.dot(rel, self.axis))
        radial = float(np.linalg.norm(rel - axial * self.axis))
        return math.hypot(axial, radial - self.radius)

    def circle_points(self, exit_point: np.ndarray, angles: np.ndarray | float) -> np.ndarray:
        """Points on the circle at ``angles`` (...,) measured from ``exit_point`` -> (..., 3)."""
        e1, e2 = self.plane_axes(exit_point)
        angles = np.asarray(angles, dtype=float)[..., None]
        return self.center + self.radius * (np.cos(angles) * e1 + np.sin(angles) * e2)

    def base_points(self, exit_point: np.ndarray, n_links: int, link_length: float) -> np.ndarray:
        """The N + 1 base control points on the circle, tail first, the last at ``exit_point``.

        They sit one chord L apart at growing angle from the exit point
        (the head-most point of the coiled body), as in the authors' demo.
        """
        step = self.angle_step(link_length)
        points = self.circle_points(exit_point, step * np.arange(n_links, -1, -1))
        points[-1] = exit_point
        return points

    def circle(self, exit_point: np.ndarray, link_length: float) -> DrumCircle:
        """The drum circle with its in-plane axes fixed at ``exit_point`` (for fast queries)."""
        e1, e2 = self.plane_axes(exit_point)
        return DrumCircle(self.center, self.radius, e1, e2, link_length)

    def rotation_matrix(self, rotation: np.ndarray) -> np.ndarray:
        """Drum rotation matrices (..., 3, 3) for rotation angles (...,) about the axis."""
        return axis_angle_matrix(self.axis, rotation)


@dataclasses.dataclass(frozen=True)
class DrumCircle:
    """A drum circle with fixed in-plane axes: angle 0 at the exit, growing towards the tail."""

    center: np.ndarray
    radius: float
    e1: np.ndarray
    e2: np.ndarray
    link_length: float

    @property
    def step(self) -> float:
        """Angle between neighbouring wound joints, 2 asin(L / 2r)."""
        return 2.0 * math.asin(self.link_length / (2.0 * self.radius))

    def points(self, angles: np.ndarray) -> np.ndarray:
        a = np.asarray(angles, dtype=float)[..., None]
        return self.center + self.radius * (np.cos(a) * self.e1 + np.sin(a) * self.e2)

    def behind(self, anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Angle of the circle point one link behind ``anchor`` (...,3), on the wound side.

        Solves |c + r u(phi) - anchor| = L for phi, taking the root towards the
        tail. Returns ``(phi, feasible)``; where no root exists (the anchor is
        too far from the circle) phi is the closest angle and feasible is False.
        """
        rel = np.asarray(anchor, dtype=float) - self.center
        a1, a2 = rel @ self.e1, rel @ self.e2
        rho = np.hypot(a1, a2)
        r = self.radius
        q = (r * r + np.einsum("...i,...i->...", rel, rel) - self.link_length**2) / (2.0 * r)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = q / rho
        feasible = np.abs(ratio) <= 1.0 + ROUNDING_RTOL
        return np.arctan2(a2, a1) + np.arccos(np.clip(ratio, -1.0, 1.0)), feasible

    def behind_scalar(self, x: float, y: float, z: float) -> float | None:
        """:meth:`behind` for one anchor in plain floats; None where no root exists."""
        cx, cy, cz = self.center
        rx, ry, rz = x - cx, y - cy, z - cz
        e1, e2 = self.e1, self.e2
        a1 = rx * e1[0] + ry * e1[1] + rz * e1[2]
        a2 = rx * e2[0] + ry * e2[1] + rz * e2[2]
        r = self.radius
        q = (r * r + rx * rx + ry * ry + rz * rz - self.link_length**2) / (2.0 * r)
        rho = math.hypot(a1, a2)
        if rho == 0.0 or abs(q / rho) > 1.0 + ROUNDING_RTOL:
            return None
        return math.atan2(a2, a1) + math.acos(max(-1.0, min(1.0, q / rho)))


@dataclasses.dataclass(frozen=True, eq=False)
class PointsBase:
    """Explicit base control points: a fixed straight or curved feeder.

    Attributes:
        points: (N + 1, 3) base control points, tail first, one link apart;
            the last one is where the head starts (``path[0]``).
        up: (3,) hint for the tail frame's Y axis (the axis of beta).
    """

    points: np.ndarray
    up: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", np.asarray(self.points, dtype=float))
        object.__setattr__(self, "up", np.asarray(self.up, dtype=float))

    def __eq__(self, other: object) -> bool:
        return _same_arrays(self, other, ("points", "up"))

    __hash__ = None  # type: ignore[assignment]


Base = DrumBase | PointsBase

_FOLLOW_THE_BODY = CableGeometry()
"""Stands for "no cables given" in :class:`Robot` (compared by identity, so that a
``CableGeometry()`` someone passes is kept as given)."""


@dataclasses.dataclass(frozen=True)
class Robot:
    """A snake-like manipulator of ``n_links`` equal links.

    Attributes:
        n_links: N_J, the number of links (there are N_J + 1 joint points).
        link_length: L, distance between neighbouring joint centres (mm).
        link_diameter: d_max, the body's diameter (mm).
        joint_limit: limit of |alpha| and |beta| (radians).
        planning_limit: limit of the planning angle gamma (radians). By
            Eq. (11) gamma bounds both joint angles, so gamma <= joint_limit
            is a sufficient condition for the joint limits.
        base: the drum or feeder the body comes from.
        cables: where the three cables of each segment run and the actuators'
            limits (the scene's optional ``robot.cables`` section). Left out, they
            follow the body (:func:`~scdm.scene.cable_geometry.default_cable_geometry`
            of this link length, diameter and joint limit), so a thin robot built
            in code gets holes inside its body; given, they are kept as given.
    """

    n_links: int
    link_length: float
    link_diameter: float
    base: Base
    joint_limit: float = math.radians(30.0)
    planning_limit: float = math.radians(30.0)
    cables: CableGeometry = dataclasses.field(default_factory=lambda: _FOLLOW_THE_BODY)

    def __post_init__(self) -> None:
        if self.cables is _FOLLOW_THE_BODY:  # left out (never a geometry someone gave)
            follow = default_cable_geometry(
                link_length=self.link_length,
                link_diameter=self.link_diameter,
                joint_limit_deg=math.degrees(self.joint_limit),
            )
            object.__setattr__(self, "cables", follow)

    def cable_geometry(self) -> CableGeometry:
        """The cables with this robot's own joint limit: what the actuators are driven by.

        ``cables`` comes from the scene's ``robot.cables`` section (hole
        radius, disc offsets, actuator limits); its joint limit is the robot's.
        """
        if math.radians(self.cables.joint_limit_deg) == self.joint_limit:
            return self.cables
        return dataclasses.replace(self.cables, joint_limit_deg=math.degrees(self.joint_limit))

    def base_points(self, head_start: np.ndarray) -> np.ndarray:
        """The N + 1 base control points (tail first) for a path starting at ``head_start``."""
        if isinstance(self.base, DrumBase):
            return self.base.base_points(head_start, self.n_links, self.link_length)
        return self.base.points

    def initial_tail_frame(self, base_points: np.ndarray) -> np.ndarray:
        """Frame T_1 of the tail at L_H = 0 (columns x, y, z).

        Drum: X along the chord arriving at the tail from the next wound slot,
        Y along the drum axis, so a wound joint has alpha = 0 and
        beta = 2 asin(L / 2r). Feeder: X along the feeder's first line.
        """
        if isinstance(self.base, DrumBase):
            step = self.base.angle_step(self.link_length)
            behind = self.base.circle_points(base_points[-1], step * (self.n_links + 1))
            return frame_from_direction(base_points[0] - behind, self.base.axis)
        return frame_from_direction(base_points[1] - base_points[0], self.base.up)
