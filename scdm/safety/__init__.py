"""Safety: the control region of Section II-B and clearance checks against obstacles.

Owns the exact distance kernels, the region and the reports. May import
:mod:`scdm.errors`, :mod:`scdm.tolerances`, :mod:`scdm.scene`,
:mod:`scdm.model`, :mod:`scdm.scp` and :mod:`scdm.motion`; never
:mod:`scdm.hardware`.
"""

from __future__ import annotations

from scdm.safety.checks import (
    BodyContact,
    BodyReport,
    RegionContact,
    RegionExit,
    RegionExitReport,
    RegionReport,
    check_body,
    check_body_in_region,
    check_region,
    grown_contacts,
    safety_report,
)
from scdm.safety.contact import MotionContact, contact_check, first_contact, obstacle_free_span
from scdm.safety.region import ControlRegion, Shell, stack_shells

__all__ = [
    "BodyContact",
    "BodyReport",
    "ControlRegion",
    "MotionContact",
    "RegionContact",
    "RegionExit",
    "RegionExitReport",
    "RegionReport",
    "Shell",
    "check_body",
    "check_body_in_region",
    "check_region",
    "contact_check",
    "first_contact",
    "stack_shells",
    "grown_contacts",
    "obstacle_free_span",
    "safety_report",
]
