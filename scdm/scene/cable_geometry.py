"""Where a robot's cables run and how fast their actuators may move: plain data of the robot.

The scene's optional ``robot.cables`` section, validated. The cable-length
model that uses it (lengths from joint angles and back) is the robot model's,
:mod:`scdm.model.cables`; the actuator limit checks are hardware,
:mod:`scdm.hardware.cables`.

A field the scene leaves out follows the robot's body
(:func:`default_cable_geometry`): the values of :class:`CableGeometry` are
those of a 200 mm link of 40 mm diameter, scaled to the link's diameter and
length, so a thin robot's scene needs no ``robot.cables`` section of its own.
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

    The class defaults suit a 200 mm link of 40 mm diameter (the reference
    body); :func:`default_cable_geometry` gives the defaults of another body.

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
            In a scene it is the robot's ``robot.joint_limit_deg``, never a
            field of ``robot.cables``.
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


REFERENCE_LINK_LENGTH = 200.0
"""Link length L (mm) the class defaults of :class:`CableGeometry` were chosen for."""
REFERENCE_LINK_DIAMETER = 40.0
"""Link diameter d (mm) the class defaults of :class:`CableGeometry` were chosen for."""
HOLE_SPREAD_SHARE = 0.75
"""Largest share of ``h_before + h_after`` a default hole radius may reach across a joint bent
to its limit (``radius * tan(limit)``): the rest keeps the discs apart there, so that three
lengths still fix the bend (:func:`geometry_problems` refuses a share of 1)."""


def default_cable_geometry(
    *,
    link_length: float,
    link_diameter: float,
    joint_limit_deg: float = 30.0,
    given: Mapping[str, float] | None = None,
) -> CableGeometry:
    """The cables of a body of ``link_length`` x ``link_diameter``: ``given`` fields, the rest
    following the body.

    The class defaults of :class:`CableGeometry` are those of the reference body (200 mm
    links of 40 mm diameter) and are kept exactly there; for another body:

    - ``radius`` = 3/8 of the diameter (15 of 40 mm), so the holes stay inside the body,
      at most :data:`HOLE_SPREAD_SHARE` of ``(h_before + h_after) / tan(joint limit)`` so
      that the holes never meet across a joint bent to its limit (a short, thick link or a
      wide joint limit);
    - ``h_before`` = ``h_after`` = L / 20 each (10 of 200 mm), so the discs of a link stay
      a tenth of it apart and never cross;
    - ``max_cable_speed`` and ``max_cable_acceleration`` in proportion to the hole radius
      (50 mm/s and 500 mm/s^2 at 15 mm): a cable's rate is the hole radius times the
      joint's angular rate, so the same joint rates need proportionally faster cables on
      wider holes (and slower ones on narrower holes);
    - ``max_drum_speed`` and ``max_drum_acceleration`` stay 0.5 rad/s and 2 rad/s^2: the
      drum's rate is its motor's and gearing's, which the link's size does not tell (the
      feed it gives is the drum radius times it, and the drum is the scene's own);
    - ``offset_deg`` and ``stagger_deg`` stay 0.

    A default follows the given fields it depends on (a given radius sets the cable
    limits, given disc distances the radius's bound). Nothing is checked here:
    :func:`parse_robot_cables` refuses given values that do not fit.

    Args:
        link_length: L (mm), positive.
        link_diameter: d (mm), positive.
        joint_limit_deg: the robot's joint limit (degrees), below 90.
        given: fields the scene gives (name to value); they are kept as they are.

    Returns:
        The complete geometry, its joint limit ``joint_limit_deg``.
    """
    fields = dict(given or {})
    reference = CableGeometry()
    fields.setdefault("h_before", link_length / REFERENCE_LINK_LENGTH * reference.h_before)
    fields.setdefault("h_after", link_length / REFERENCE_LINK_LENGTH * reference.h_after)
    if "radius" not in fields:
        inside = link_diameter / REFERENCE_LINK_DIAMETER * reference.radius
        gap = fields["h_before"] + fields["h_after"]
        apart = HOLE_SPREAD_SHARE * gap / math.tan(math.radians(joint_limit_deg))
        fields["radius"] = min(inside, apart)
    # A cable moves by radius x the joint's angle (the cable model's lengths), so its
    # limits scale with the radius for the same joint rates; the ratio is 1 exactly at 15 mm.
    scale = fields["radius"] / reference.radius
    fields.setdefault("max_cable_speed", scale * reference.max_cable_speed)
    fields.setdefault("max_cable_acceleration", scale * reference.max_cable_acceleration)
    fields["joint_limit_deg"] = joint_limit_deg
    return CableGeometry(**fields)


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
    """Read a ``cables`` section on its own (its ``joint_limit_deg`` included).

    A scene's ``robot.cables`` section is read by :func:`parse_robot_cables`,
    which also checks it against the robot.

    Args:
        value: the section as loaded (a mapping of field name to number), or
            None when there is no such section (defaults apply).
        location: where the section is, for problem messages.

    Returns:
        The geometry (defaults stand in for fields with problems) and the
        problems found: unknown fields, non-numbers, non-positive sizes or
        limits, holes outside the joint's reach.
    """
    fields, problems = _parse_fields(value, location=location, known=_POSITIVE_FIELDS)
    geometry = CableGeometry(**fields)
    if not problems:
        problems = geometry_problems(geometry, location=location)
    return geometry, problems


def parse_robot_cables(
    value: object,
    *,
    joint_limit_deg: float | None,
    link_length: float,
    link_diameter: float,
    location: str = "robot.cables",
) -> tuple[CableGeometry, list[Problem]]:
    """Read a scene's ``robot.cables`` section and check it against the robot it is part of.

    The joint limit is the robot's (``robot.joint_limit_deg``), so the section
    may not give one of its own; the holes must lie inside the body
    (``radius`` below ``link_diameter / 2``), the discs of one link must not
    cross (``h_before + h_after`` below ``link_length``), and the holes must
    not meet across a joint bent to the robot's limit (:func:`geometry_problems`).
    A field the section leaves out follows the body
    (:func:`default_cable_geometry`), which always fits it.

    Args:
        value: the section as loaded, or None when the scene has none.
        joint_limit_deg: the robot's joint limit (degrees), or None if it is
            itself unusable (then nothing is checked against it).
        link_length: the robot's link length L (mm).
        link_diameter: the robot's body diameter (mm).
        location: where the section is, for problem messages.

    Returns:
        The geometry with the robot's joint limit (defaults stand in for fields
        with problems) and every problem found.
    """
    known = tuple(k for k in _POSITIVE_FIELDS if k != "joint_limit_deg")
    fields, problems = _parse_fields(value, location=location, known=known)
    given = value if isinstance(value, Mapping) else {}
    if "joint_limit_deg" in given:
        problems.append(
            Problem(
                f"{location}.joint_limit_deg",
                "the joint limit is robot.joint_limit_deg (one limit for the robot and its "
                "cables): give it there and remove this field",
            )
        )
    geometry = default_cable_geometry(
        link_length=link_length,
        link_diameter=link_diameter,
        joint_limit_deg=30.0 if joint_limit_deg is None else joint_limit_deg,
        given=fields,
    )
    if problems:
        return geometry, problems
    problems += _size_problems(
        geometry, given, link_length=link_length, link_diameter=link_diameter, location=location
    )
    if joint_limit_deg is not None:
        problems += geometry_problems(
            geometry, location=location, limit_location="robot.joint_limit_deg"
        )
    return geometry, problems


def _parse_fields(
    value: object, *, location: str, known: tuple[str, ...]
) -> tuple[dict[str, float], list[Problem]]:
    if value is None:
        return {}, []
    if not isinstance(value, Mapping):
        return {}, [Problem(location, f"expected a mapping, got {_kind(value)}")]
    problems: list[Problem] = []
    fields: dict[str, float] = {}
    for key, item in value.items():
        where = f"{location}.{key}"
        if key == "joint_limit_deg" and key not in known:
            continue  # the caller says where the joint limit belongs
        if key not in known and key not in _ANY_FIELDS:
            names = ", ".join(known + _ANY_FIELDS)
            problems.append(Problem(where, f"unknown field (known: {names})"))
        elif (number := finite_float(item)) is None or abs(number) > MAX_COORDINATE:
            problems.append(
                Problem(
                    where,
                    f"expected a finite number within +-{MAX_COORDINATE:g}, got {excerpt(item)}",
                )
            )
        elif key in known and number <= 0:
            problems.append(Problem(where, f"must be positive, got {excerpt(item)}"))
        else:
            fields[key] = number
    return fields, problems


def _size_problems(
    geometry: CableGeometry,
    given: Mapping,
    *,
    link_length: float,
    link_diameter: float,
    location: str,
) -> list[Problem]:
    """Holes outside the body, or discs of one link that cross."""

    def said(name: str, value: float) -> str:
        return f"{value:g} mm" if name in given else f"{value:g} mm (the default)"

    problems = []
    if geometry.radius >= link_diameter / 2.0:
        problems.append(
            Problem(
                f"{location}.radius",
                f"the cable holes at radius {said('radius', geometry.radius)} are not inside "
                f"the body: must be below link_diameter / 2 = {link_diameter / 2.0:g} mm",
            )
        )
    gap = geometry.h_before + geometry.h_after
    if gap >= link_length:
        problems.append(
            Problem(
                f"{location}.h_before",
                f"h_before + h_after ({said('h_before', geometry.h_before)} + "
                f"{said('h_after', geometry.h_after)}) must be below link_length "
                f"{link_length:g} mm: the discs of one link would cross",
            )
        )
    return problems


def geometry_problems(
    geometry: CableGeometry,
    *,
    location: str = "robot.cables",
    limit_location: str | None = None,
) -> list[Problem]:
    """What makes ``geometry`` unusable: a joint limit of 90 degrees or more, or holes so
    far out that the discs would meet at the joint limit (``radius * tan(limit)`` reaching
    ``h_before + h_after``), where three lengths no longer fix the bend reliably.

    ``limit_location`` names where the joint limit was given, for the messages
    (``location.joint_limit_deg`` if None).
    """
    limit_at = f"{location}.joint_limit_deg" if limit_location is None else limit_location
    if geometry.joint_limit_deg >= 90.0:
        return [Problem(limit_at, "must be below 90 degrees")]
    reach = geometry.radius * math.tan(geometry.joint_limit)
    gap = geometry.h_before + geometry.h_after
    if reach >= gap:
        return [
            Problem(
                location,
                f"holes at radius {geometry.radius:g} mm meet across a joint bent to "
                f"{geometry.joint_limit_deg:g} deg (the joint limit, {limit_at}): "
                f"h_before + h_after ({gap:g} mm) must exceed radius * tan(limit) "
                f"({reach:.3g} mm)",
            )
        ]
    return []


def _kind(value: object) -> str:
    return type(value).__name__


__all__ = [
    "CABLES_PER_SEGMENT",
    "HOLE_SPREAD_SHARE",
    "REFERENCE_LINK_DIAMETER",
    "REFERENCE_LINK_LENGTH",
    "CableGeometry",
    "default_cable_geometry",
    "geometry_problems",
    "parse_cable_geometry",
    "parse_robot_cables",
]
