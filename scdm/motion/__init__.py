"""Motion in time: head sliding sequences, R-SCP planning, and the trajectory value.

Owns the sampled motion (:class:`Trajectory`), its limit checks, the
time-optimal scaling, the paper's Algorithms 1 and 3, and :func:`plan`.
May import :mod:`scdm.errors`, :mod:`scdm.tolerances`, :mod:`scdm.scene`,
:mod:`scdm.model` and :mod:`scdm.scp`.
"""

from __future__ import annotations

from scdm.motion.commands import Command, Speed, Stop, Target
from scdm.motion.follower_model import FollowerModel
from scdm.motion.limits import breakpoints, evaluate, motion_excess
from scdm.motion.online import OnlineFollower, PathEditError, Sample, follow_to, plan_from_state
from scdm.motion.paper import motion_restriction, planning_angle_slopes
from scdm.motion.plan import Method, plan, rscp
from scdm.motion.sequences import HeadSequence, coil_sequence, head_sequence, uncoil_sequence
from scdm.motion.trajectory import (
    STATUS_BITS,
    IssueKind,
    MotionIssue,
    MotionLimits,
    Trajectory,
    finite_differences,
)

__all__ = [
    "Command",
    "FollowerModel",
    "OnlineFollower",
    "PathEditError",
    "Sample",
    "Speed",
    "Stop",
    "Target",
    "follow_to",
    "plan_from_state",
    "HeadSequence",
    "IssueKind",
    "Method",
    "MotionIssue",
    "MotionLimits",
    "STATUS_BITS",
    "Trajectory",
    "breakpoints",
    "coil_sequence",
    "evaluate",
    "finite_differences",
    "head_sequence",
    "motion_excess",
    "motion_restriction",
    "plan",
    "planning_angle_slopes",
    "rscp",
    "uncoil_sequence",
]
