"""The whole-path results: limits broken, by control point, and obstacles met, by obstacle."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.scp import Violation

from .motion import Motion

ANGLE_TOLERANCE_DEG = 0.01
"""Angles this little past a limit count as on it, not over it.

The demo path's first corner sits on the working range's edge to the
precision the authors gave it (the solver sees 210.0002 to 210.0037
degrees there); that must not block the display or fill the problem list.
"""


@dataclasses.dataclass(frozen=True)
class PointProblem:
    """The limits broken near one path control point over the whole path.

    Attributes:
        index: path control point index.
        kind: the violation kind (``control_angle``, ``planning_angle``, ...).
        worst: the worst value (degrees or mm).
        limit: the limit it breaks.
        first_head: first head length where it happens (mm).
        last_head: last head length where it happens (mm).
        count: head lengths sampled where it happens.
        joints: the joints concerned (empty for control angles).
        worst_head: head length of the worst sample (mm; NaN when unknown).
        at_base: the joints are at the base (leaving it, or wound on the drum):
            path[0] is fixed, so the point given is path[1], which sets the
            direction the body leaves the base in.
    """

    index: int
    kind: str
    worst: float
    limit: float
    first_head: float
    last_head: float
    count: int
    joints: tuple[int, ...]
    worst_head: float = math.nan
    at_base: bool = False

    @property
    def worst_text(self) -> str:
        """The worst value against its limit, in words ("" off the control line: no value)."""
        if self.kind == "control_angle":
            return f"{self.worst:.1f} deg (180 +- {self.limit:.0f})"
        if self.kind == "off_control_line":
            return ""
        return f"{self.worst:.1f} deg (limit {self.limit:.0f})"

    @property
    def where(self) -> str:
        """The joints concerned, in words (``joint 3``, ``joints 0-11``, ``joints 2, 5``)."""
        if not self.joints:
            return ""
        j = self.joints
        if len(j) == 1:
            return f"joint {j[0]}"
        if j == tuple(range(j[0], j[-1] + 1)):
            return f"joints {j[0]}-{j[-1]}"
        return "joints " + ", ".join(str(x) for x in j)


@dataclasses.dataclass(frozen=True)
class ObstacleProblem:
    """One obstacle the body meets over the whole path.

    Attributes:
        obstacle: its index in the scene's obstacles.
        name: its name in the scene.
        point: the movable path control point nearest the deepest contact.
        links: the links that meet it (tail first).
        first_head: first sampled head length where a link meets it (mm).
        last_head: last one (mm).
        worst_head: head length of the deepest contact (mm).
        depth: the deepest penetration (mm, > 0).
        count: sampled head lengths where it is met.
    """

    obstacle: int
    name: str
    point: int
    links: tuple[int, ...]
    first_head: float
    last_head: float
    worst_head: float
    depth: float
    count: int


@dataclasses.dataclass(frozen=True)
class Analysis:
    """The whole-path results of one path version.

    Attributes:
        version: the path version analysed.
        motion: the head sliding at ``v_max`` over the samples (None when the
            path cannot be solved); the R-SCP motion is planned separately.
        error: why there is no motion, else None.
        problems: limits broken, grouped by control point, worst first.
        point_status: (K,) status codes of the control points over the path.
        body_collisions: head lengths sampled where a link meets an obstacle.
        obstacle_problems: the obstacles met, in order of first contact.
    """

    version: int
    motion: Motion | None
    error: str | None
    problems: tuple[PointProblem, ...]
    point_status: np.ndarray
    body_collisions: int
    obstacle_problems: tuple[ObstacleProblem, ...] = ()


def obstacle_problems(
    joints: np.ndarray,
    heads: np.ndarray,
    clearance: np.ndarray,
    nearest: np.ndarray,
    path: np.ndarray,
    names: tuple[str, ...],
) -> tuple[ObstacleProblem, ...]:
    """The obstacles the body meets, one row each, in order of first contact.

    Args:
        joints: (T, N + 1, 3) sampled configurations (mm).
        heads: (T,) their head lengths (mm).
        clearance: (T, N) each link's clearance to its nearest obstacle (mm).
        nearest: (T, N) that obstacle's index.
        path: (K, 3) the control points.
        names: the obstacles' names.
    """
    rows, links = np.nonzero(clearance < 0.0)
    out = []
    for ob in np.unique(nearest[rows, links]):
        mine = nearest[rows, links] == ob
        r, ln = rows[mine], links[mine]
        deepest = int(np.argmin(clearance[r, ln]))
        t, link = int(r[deepest]), int(ln[deepest])
        middle = (joints[t, link] + joints[t, link + 1]) / 2
        out.append(
            ObstacleProblem(
                obstacle=int(ob),
                name=names[int(ob)] if 0 <= ob < len(names) else f"obstacle[{int(ob)}]",
                point=point_near(path, middle),
                links=tuple(int(x) for x in np.unique(ln)),
                first_head=float(heads[r].min()),
                last_head=float(heads[r].max()),
                worst_head=float(heads[t]),
                depth=float(-clearance[t, link]),
                count=int(len(np.unique(r))),
            )
        )
    out.sort(key=lambda p: (p.first_head, p.obstacle))
    return tuple(out)


def point_near(path: np.ndarray, where: np.ndarray) -> int:
    """The movable path control point nearest ``where`` (mm).

    A joint near path[0] (leaving the base, or still wound on the drum) is
    bent by the first segment's direction, which path[1] sets: path[0] is
    fixed where the head leaves the base, so it is never the answer.
    """
    if len(path) < 2 or not np.isfinite(where).all():
        return min(1, len(path) - 1)
    return max(_nearest_point(path, where), 1)


def _nearest_point(path: np.ndarray, where: np.ndarray) -> int:
    return int(np.argmin(np.linalg.norm(path - where, axis=1)))


def significant(violation: Violation) -> bool:
    """False for an angle past its limit by no more than :data:`ANGLE_TOLERANCE_DEG`."""
    if violation.fatal:
        return True
    return violation.excess > ANGLE_TOLERANCE_DEG


def group_problems(
    violations: list[Violation],
    joints: np.ndarray,
    heads: np.ndarray,
    path: np.ndarray,
    n_links: int,
) -> tuple[PointProblem, ...]:
    """Limits broken over the path, grouped by (control point, kind), worst first.

    Control-angle violations name their control point; joint-located ones
    (planning and joint angles) are given to the path control point nearest
    the joint at that head length.
    """
    groups: dict[tuple[int, str, bool], list[Violation]] = {}
    row = {float(h): i for i, h in enumerate(heads)}
    for v in violations:
        if (v.fatal and v.kind != "off_control_line") or not significant(v):
            continue
        located = _violation_point(v, joints, row, path, n_links)
        if located is not None:
            groups.setdefault((located[0], v.kind, located[1]), []).append(v)
    out = [
        PointProblem(
            index=index,
            kind=kind,
            worst=max(items, key=lambda v: v.excess).value,
            limit=items[0].limit,
            first_head=min(v.head_length for v in items),
            last_head=max(v.head_length for v in items),
            count=len(items),
            joints=tuple(sorted({v.index for v in items if v.kind in _JOINT_KINDS})),
            worst_head=max(items, key=lambda v: v.excess).head_length,
            at_base=at_base,
        )
        for (index, kind, at_base), items in groups.items()
    ]
    out.sort(key=lambda p: (p.index, p.kind))
    return tuple(out)


_JOINT_KINDS = ("planning_angle", "joint_angle")


def _violation_point(
    v: Violation, joints: np.ndarray, row: dict[float, int], path: np.ndarray, n_links: int
) -> tuple[int, bool] | None:
    """The control point a violation is given to, and whether its joint is at the base.

    A joint nearest path[0] is at the base (wound on the drum or leaving
    it): the row names path[1], the point that can change its bend.
    """
    if v.control_point is not None:
        return v.control_point, False
    if v.kind in ("planning_angle", "joint_angle") and v.head_length in row:
        point = joints[row[v.head_length], min(max(v.index, 0), n_links)]
        if np.isfinite(point).all() and len(path) >= 2:
            return point_near(path, point), _nearest_point(path, point) == 0
    return None


__all__ = [
    "ANGLE_TOLERANCE_DEG",
    "Analysis",
    "ObstacleProblem",
    "PointProblem",
    "group_problems",
    "obstacle_problems",
    "point_near",
    "significant",
]
