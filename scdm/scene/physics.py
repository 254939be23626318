"""The scene's optional ``physics`` section: masses, cables, drum servo and step, validated.

Plain data of the scene, checked when the scene loads; the physical robot that uses it
is :mod:`scdm.physics`'s. Every field has a documented default, so a scene without the
section simulates as the reference body (200 mm links of 40 mm diameter, 0.3 kg each). Units
follow the scene file: millimetres, seconds, kilograms, newtons; ``gravity``
is in mm/s^2 along the scene's axes (-Z is down in every bundled scene).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, Literal

from scdm.errors import Problem, SceneError

CableMode = Literal["inextensible", "elastic"]
CABLE_MODES: tuple[CableMode, ...] = ("inextensible", "elastic")


@dataclasses.dataclass(frozen=True)
class PhysicsParams:
    """How the physical robot is built and stepped.

    Attributes:
        link_mass: mass of each link (kg); its inertia is the link capsule's.
        gravity: (3,) gravity (mm/s^2).
        timestep: the simulation step (s). 1 ms is stable; 2 ms only marginally.
        cables: ``"inextensible"``: a cable is a one-sided length limit at the
            commanded length (it only pulls); ``"elastic"``: a spring of
            stiffness ``cable_ea / length`` beyond the commanded length, with
            damping and a tension cap.
        cable_ea: E A of the cables (N), for elastic cables.
        cable_damping: damping of an elastic cable (N s/m).
        tension_cap: the largest tension an elastic cable's drive gives (N).
        pretension: pull on every taut cable (N), in both modes: its drive's preload.
            A slack cable (one shorter than commanded) pulls nothing. Without it one
            cable of a segment is slack whenever the other two hold the bend.
        joint_damping: viscous damping of every hinge (N m s/rad).
        joint_armature: rotor inertia added to every hinge (kg m^2); steadies
            the stiff chain at the 1 ms step.
        drum_mass: mass of the drum (kg), a disc of the drum's radius.
        drum_stiffness: the drum servo's stiffness (N m/rad).
        drum_damping: the drum servo's damping (N m s/rad); the command is fed
            forward by the planned drum speed, so damping adds no lag.
        joint_overrun_deg: how far a hinge may pass the joint limit (degrees)
            before the simulation reports a fault (MuJoCo's limits are soft).
        buckle_deg: a joint this far from its planned angle (degrees) means the
            body buckled (its cables no longer hold its shape).
    """

    link_mass: float = 0.3
    gravity: tuple[float, float, float] = (0.0, 0.0, -9810.0)
    timestep: float = 0.001
    cables: CableMode = "inextensible"
    cable_ea: float = 2.0e6
    cable_damping: float = 200.0
    tension_cap: float = 2000.0
    pretension: float = 5.0
    joint_damping: float = 0.05
    joint_armature: float = 1.0e-3
    drum_mass: float = 5.0
    drum_stiffness: float = 2.0e5
    drum_damping: float = 2.0e3
    joint_overrun_deg: float = 2.0
    buckle_deg: float = 5.0

    def with_cables(self, mode: CableMode) -> PhysicsParams:
        """The same parameters with another cable mode."""
        return dataclasses.replace(self, cables=mode)


_POSITIVE = (
    "link_mass",
    "timestep",
    "cable_ea",
    "drum_mass",
    "drum_stiffness",
    "tension_cap",
    "joint_overrun_deg",
    "buckle_deg",
)
_NON_NEGATIVE = (
    "cable_damping",
    "pretension",
    "joint_damping",
    "joint_armature",
    "drum_damping",
)
MAX_TIMESTEP = 0.005
"""The longest step accepted (s): past it the stiff chain diverges."""
MAX_GRAVITY = 1.0e6
"""|gravity| bound (mm/s^2): about 100 g."""


def parse_physics(section: object, *, where: str = "physics") -> PhysicsParams:
    """Validate a scene's ``physics`` section; every problem is reported with its field.

    Raises:
        SceneError: a field is unknown, of the wrong kind or out of range.
    """
    params, problems = physics_problems(section, where=where)
    if problems or params is None:
        raise SceneError(problems)
    return params


def physics_problems(
    section: object, *, where: str = "physics"
) -> tuple[PhysicsParams | None, list[Problem]]:
    """The parameters of a ``physics`` section and every problem of it (None when any)."""
    if section is None:
        return PhysicsParams(), []
    if not isinstance(section, Mapping):
        return None, [Problem(where, f"expected an object, got {type(section).__name__}")]
    known = {f.name for f in dataclasses.fields(PhysicsParams)}
    problems = [
        Problem(f"{where}.{key}", f"unknown field (known: {', '.join(sorted(known))})")
        for key in section
        if key not in known
    ]
    values: dict[str, Any] = {}
    for name in _POSITIVE + _NON_NEGATIVE:
        if name in section:
            value = _number(section[name], f"{where}.{name}", problems)
            if value is not None and (value <= 0 if name in _POSITIVE else value < 0):
                kind = "positive" if name in _POSITIVE else "zero or more"
                problems.append(Problem(f"{where}.{name}", f"must be {kind}, got {value!r}"))
            elif value is not None:
                values[name] = value
    if "timestep" in values and values["timestep"] > MAX_TIMESTEP:
        problems.append(
            Problem(f"{where}.timestep", f"at most {MAX_TIMESTEP} s, got {values['timestep']}")
        )
    if "cables" in section:
        if section["cables"] in CABLE_MODES:
            values["cables"] = section["cables"]
        else:
            problems.append(
                Problem(
                    f"{where}.cables", f"one of {', '.join(CABLE_MODES)}, got {section['cables']!r}"
                )
            )
    if "gravity" in section:
        gravity = _gravity(section["gravity"], f"{where}.gravity", problems)
        if gravity is not None:
            values["gravity"] = gravity
    if problems:
        return None, problems
    return PhysicsParams(**values), []


def _number(value: object, where: str, problems: list[Problem]) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        problems.append(Problem(where, f"expected a finite number, got {value!r:.40}"))
        return None
    if abs(value) > 1e12:
        problems.append(Problem(where, f"out of range: {value!r}"))
        return None
    return float(value)


def _gravity(
    value: object, where: str, problems: list[Problem]
) -> tuple[float, float, float] | None:
    if not isinstance(value, list | tuple) or len(value) != 3:
        problems.append(Problem(where, "expected [x, y, z] in mm/s^2"))
        return None
    found = [_number(v, f"{where}[{i}]", problems) for i, v in enumerate(value)]
    if any(v is None for v in found):
        return None
    x, y, z = (float(v) for v in found if v is not None)
    if math.hypot(x, y, z) > MAX_GRAVITY:
        problems.append(Problem(where, f"|gravity| at most {MAX_GRAVITY:g} mm/s^2"))
        return None
    return (x, y, z)


__all__ = ["CABLE_MODES", "CableMode", "PhysicsParams", "parse_physics", "physics_problems"]
