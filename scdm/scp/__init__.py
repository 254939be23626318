"""Sliding control points (Algorithm 2): joint points for any head sliding length.

Owns the windows of the control sequence, the exit hand-over that makes the
physical body leave a drum continuously, and the exact solver with its
diagnostics. May import :mod:`scdm.errors`, :mod:`scdm.tolerances`,
:mod:`scdm.scene` and :mod:`scdm.model`.
"""

from __future__ import annotations

from scdm.scp.handover import ExitSchedule, exit_schedule
from scdm.scp.solver import SCPSolution, SlidingControlPoints, Violation, ViolationKind
from scdm.scp.windows import Answer, Query, Windows, compute_windows

__all__ = [
    "Answer",
    "ExitSchedule",
    "Query",
    "SCPSolution",
    "SlidingControlPoints",
    "Violation",
    "ViolationKind",
    "Windows",
    "compute_windows",
    "exit_schedule",
]
