"""Every numerical tolerance of scdm, with the reason for its value.

Lengths are in millimetres; a tolerance named ``*_RTOL`` is relative (a share
of the link length L, of the path length or of a limit, as its comment says).
All modules take their tolerances from here, so that the scene loader, the
solver and the checks agree on what counts as "the same", "on the line" or
"within the limit": a scene that loads also solves, and a motion the planner
accepts is one the checks accept.

This module imports nothing and may be imported by every stage.
"""

from __future__ import annotations

# ------------------------------------------------------------------ geometry and the solver

LENGTH_RTOL = 1e-9
"""Share of L (or of the path length) below which two lengths are equal: about 1e6 times
double-precision rounding of millimetre values, yet far below anything a robot resolves."""

TAU_TOL = 1e-9
"""How far a joint's position tau on its control line may leave [0, 1] and still count as on
it: rounding of the recursion of Eq. (9) over tens of links stays well below this."""

RELEASE_RTOL = 1e-10
"""Share of L to which a joint's release length (scdm.scp.handover) is found: the body at the
release is then exact to well below a nanometre, so the hand-over shows no step."""

ANGLE_TOL = 1e-9
"""Radians an angle may exceed its limit (joint, planning or control angle) before it counts
as broken, so that a value planned exactly at the limit is not reported for rounding."""

ROUNDING_RTOL = 1e-12
"""Relative guard against floating-point rounding where a count is floored or ceiled or a
ratio is compared with 1 (a few hundred ulps of double precision)."""

DEGENERATE_RTOL = 1e-12
"""Relative size below which a vector product or denominator is treated as zero (a straight
triple, a line through the drum centre): the formulas divide by it otherwise."""

SPACING_RTOL = 1e-6
"""Share of L by which explicit base points may miss one link apart: a file writes them with
about 7 significant digits, and the solver then works with the points as given."""

# ------------------------------------------------------------------ scene files

DRUM_TOLERANCE = 1e-3
"""How far (mm) path[0] may lie from the drum circle: a file rounded to micrometres must
load; the loader then puts the point exactly on the circle."""

DRUM_SNAP = 1e-9
"""Distance (mm) from the drum circle under which path[0] is left as it is (already exact)."""

# ------------------------------------------------------------------ motion

LIMIT_RTOL = 1e-9
"""A motion value breaks its limit when it exceeds it by more than this share of the limit,
so that a planned value exactly at the limit does not fail the check for rounding."""

BREAK_EPS = 1e-7
"""Share of L that the time-scaling grid keeps between a breakpoint of J(L_H) (a window
boundary, a release) and its neighbouring nodes: far above rounding (LENGTH_RTOL), so chord
slopes next to a kink stay reliable, yet far below the grid spacing."""

TINY_MOTION = 1e-9
"""Motions shorter than this share of L take one control period: nothing measurable moves,
and the time-scaling grid cannot be built on a zero-length path."""

V_MARGIN = 1e-3
"""The time-optimal profile plans for (1 - V_MARGIN) v_max: its grid model of J(s) is not
the samples, and this margin keeps the sampled speeds below the limit in practice."""

A_MARGIN = 0.02
"""The time-optimal profile plans for (1 - A_MARGIN) a_max: second differences of the
samples see more of the grid model's error than speeds do, hence a larger margin."""

# ------------------------------------------------------------------ safety

SAFETY_TOL = 1e-6
"""Millimetres by which a body may reach past the control region and still count as inside:
the region's mesh and the exact distance kernels differ by rounding only."""

QUERY_LOOSEN_RTOL = 1e-9
"""Relative (and, in mm, absolute) widening of KD-tree query radii, so that pairs exactly at
the query distance are not lost to rounding before the exact distance is computed."""

__all__ = [
    "ANGLE_TOL",
    "A_MARGIN",
    "DEGENERATE_RTOL",
    "DRUM_SNAP",
    "DRUM_TOLERANCE",
    "LENGTH_RTOL",
    "LIMIT_RTOL",
    "QUERY_LOOSEN_RTOL",
    "ROUNDING_RTOL",
    "SAFETY_TOL",
    "SPACING_RTOL",
    "BREAK_EPS",
    "TAU_TOL",
    "TINY_MOTION",
    "V_MARGIN",
]
