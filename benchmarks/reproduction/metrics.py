"""The metrics of Table I (Section V-C) for any following method.

One function, :func:`following_metrics`, for any sequence of joint
configurations with their head sliding lengths, whoever computed them (GS,
SEG, SCP, R-SCP; see :mod:`benchmarks.reproduction.baselines`); :func:`trajectory_metrics`
applies it to an R-SCP :class:`~scdm.motion.trajectory.Trajectory`.

How each column is measured (cycle = one row of the joints array):

time (ms)
    Computation time per control cycle, given by the caller
    (``cycle_seconds``: Table I gives every method its whole run's wall
    time divided by its cycles): mean and max over the cycles.
path error PE and tip error TE (mm)
    The paper's PE = sum_c |p_C(c) - p_J(c)| / n over discrete path
    elements c. Here the body polyline J_N (head) ... J_0 (tail) is cut into
    elements every ``element`` mm of arc length from the head,
    c = 0, e, 2e, ..., N L (n = N L / e + 1 points); p_J(c) is the body's
    point at arc length c from the head, p_C(c) the control path's point at
    the same arc length behind the head's place on it, the control path
    being the control polyline (the base points, then the path:
    ``SlidingControlPoints.control_points``) whose arc length at the head is
    the base polyline's length plus L_H. PE of a cycle is the mean over its
    elements: mean and max over cycles, and separately the largest element
    error of any cycle. TE = |p_C(0) - p_J(0)| = |path point at L_H - head|,
    mean and max over cycles.
velocity (mm per control cycle)
    |J_{k+1} - J_k| of the fastest joint point in each cycle (the first
    cycle has none): mean and max over cycles.
angle (degrees)
    The largest planning angle gamma of each cycle (Eq. 14): mean and max.
collision (%)
    Share of cycles in which any link, a capsule of the robot's diameter
    around the segment between neighbouring joint points, meets an obstacle
    that lies outside the control region (obstacles that touch the region
    itself are the path's fault, not the follower's, and are left out), by
    :func:`scdm.safety.region.check_body` and :func:`scdm.safety.region.check_region`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from scdm.model.planning_angle import planning_angles_from_joints
from scdm.safety import ControlRegion, check_body, check_region
from scdm.scp.solver import SlidingControlPoints


@dataclasses.dataclass(frozen=True)
class Stat:
    """The mean and the largest value of a metric."""

    mean: float
    max: float

    @staticmethod
    def of(values: np.ndarray) -> Stat:
        v = np.asarray(values, dtype=float)
        if not v.size:
            return Stat(math.nan, math.nan)
        return Stat(float(v.mean()), float(v.max()))


@dataclasses.dataclass(frozen=True)
class FollowingMetrics:
    """Table I's columns for one following run (see the module docstring).

    Attributes:
        cycles: number of control cycles.
        time_ms: computation time per cycle (ms), or None when not measured.
        path_error: PE (mm): mean and max over cycles of the cycle's PE.
        element_error_max: the largest single element error (mm).
        tip_error: TE (mm).
        velocity: fastest joint's motion per cycle (mm per cycle).
        angle: largest planning angle per cycle (degrees).
        collision_rate: share of cycles with a link meeting an obstacle
            outside the control region (0..1).
        collision_cycles: how many cycles that is.
    """

    cycles: int
    time_ms: Stat | None
    path_error: Stat
    element_error_max: float
    tip_error: Stat
    velocity: Stat
    angle: Stat
    collision_rate: float
    collision_cycles: int

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def following_metrics(
    joints: np.ndarray,
    head_lengths: np.ndarray,
    *,
    solver: SlidingControlPoints,
    obstacles: Sequence[Any] = (),
    diameter: float,
    cycle_seconds: np.ndarray | float | None = None,
    element: float | None = None,
) -> FollowingMetrics:
    """Table I's metrics of joint configurations (T, N + 1, 3) at head lengths (T,).

    Args:
        joints: (T, N + 1, 3) joint points per cycle, tail first.
        head_lengths: (T,) the head sliding length each cycle was asked for.
        solver: gives the control polyline (the reference path).
        obstacles: the scene's obstacles (:mod:`scdm.scene.obstacles` objects).
        diameter: the links' diameter (mm).
        cycle_seconds: computation time per cycle (T,) or one amortised value.
        element: PE element length (mm); default L / 10.
    """
    joints = np.asarray(joints, dtype=float)
    h = np.asarray(head_lengths, dtype=float)
    pe_cycle, pe_max, te = path_errors(joints, h, solver=solver, element=element)
    steps = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=1)
    gamma = planning_angles_from_joints(joints)
    angle = np.degrees(gamma.max(axis=1)) if gamma.shape[1] else np.zeros(len(joints))
    hits = collisions(joints, solver=solver, obstacles=obstacles, diameter=diameter)
    time_ms = None
    if cycle_seconds is not None:
        seconds = np.broadcast_to(np.asarray(cycle_seconds, dtype=float), (len(joints),))
        time_ms = Stat.of(seconds * 1e3)
    return FollowingMetrics(
        cycles=int(len(joints)),
        time_ms=time_ms,
        path_error=Stat.of(pe_cycle),
        element_error_max=float(pe_max),
        tip_error=Stat.of(te),
        velocity=Stat.of(steps),
        angle=Stat.of(angle),
        collision_rate=float(hits.mean()) if hits.size else 0.0,
        collision_cycles=int(hits.sum()),
    )


def trajectory_metrics(
    trajectory: Any,
    *,
    solver: SlidingControlPoints,
    obstacles: Sequence[Any] = (),
    diameter: float,
    cycle_seconds: np.ndarray | float | None = None,
    element: float | None = None,
) -> FollowingMetrics:
    """:func:`following_metrics` of a :class:`~scdm.motion.trajectory.Trajectory`."""
    return following_metrics(
        trajectory.joints,
        trajectory.head_lengths,
        solver=solver,
        obstacles=obstacles,
        diameter=diameter,
        cycle_seconds=cycle_seconds,
        element=element,
    )


def path_errors(
    joints: np.ndarray,
    head_lengths: np.ndarray,
    *,
    solver: SlidingControlPoints,
    element: float | None = None,
) -> tuple[np.ndarray, float, np.ndarray]:
    """PE per cycle (T,), the largest element error, and TE per cycle (T,) (module docstring)."""
    big_l, n = solver.link_length, solver.n_links
    e = big_l / 10.0 if element is None else float(element)
    c = np.arange(0.0, n * big_l + 1e-9 * big_l, e)  # arc length from the head
    body = joints[:, ::-1]  # head first
    body_arc = np.concatenate(
        [np.zeros((len(joints), 1)), np.cumsum(np.linalg.norm(np.diff(body, axis=1), axis=-1), 1)],
        axis=1,
    )
    p_j = _polyline_points(body, body_arc, np.broadcast_to(c, (len(joints), c.size)))
    control = solver.control_points
    ctrl_arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(control, axis=0), axis=1))])
    base_len = float(ctrl_arc[solver.n_links])
    where = np.clip(base_len + head_lengths[:, None] - c[None, :], 0.0, ctrl_arc[-1])
    p_c = _polyline_points(control[None], ctrl_arc[None], where)
    err = np.linalg.norm(p_c - p_j, axis=-1)
    return err.mean(axis=1), float(err.max(initial=0.0)), err[:, 0]


def _polyline_points(points: np.ndarray, arc: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``at`` (T, K) along polylines (T or 1, M, 3) with arcs (T or 1, M)."""
    t_count, m = at.shape[0], arc.shape[1]
    pts = np.broadcast_to(points, (t_count, m, 3))
    arcs = np.broadcast_to(arc, (t_count, m))
    # One sorted search for all rows: shift row r by r * (span + 1) so rows stay apart.
    shift = (float(arcs.max(initial=0.0)) + 1.0) * np.arange(t_count)[:, None]
    flat = (arcs + shift).ravel()
    seg = np.searchsorted(flat, (at + shift).ravel(), side="right").reshape(at.shape) - 1
    seg = np.clip(seg - m * np.arange(t_count)[:, None], 0, m - 2)
    rows = np.arange(t_count)[:, None]
    a0, a1 = arcs[rows, seg], arcs[rows, seg + 1]
    frac = np.clip((at - a0) / np.where(a1 > a0, a1 - a0, 1.0), 0.0, 1.0)
    p0, p1 = pts[rows, seg], pts[rows, seg + 1]
    return p0 + frac[..., None] * (p1 - p0)


def collisions(
    joints: np.ndarray,
    *,
    solver: SlidingControlPoints,
    obstacles: Sequence[Any],
    diameter: float,
) -> np.ndarray:
    """(T,) cycles in which a link meets an obstacle outside the control region."""
    outside = obstacles_outside_region(solver, obstacles, diameter=diameter)
    if not outside:
        return np.zeros(len(joints), bool)
    report = check_body(joints, outside, diameter=diameter)
    return np.asarray(report.collision.any(axis=1), dtype=bool)


def obstacles_outside_region(
    solver: SlidingControlPoints, obstacles: Sequence[Any], *, diameter: float
) -> list[Any]:
    """The obstacles that do not touch the control region of the whole control polyline."""
    if not obstacles:
        return []
    region = ControlRegion.from_points(solver.control_points, diameter=diameter)
    inside = {c.obstacle_index for c in check_region(region, list(obstacles)).contacts}
    return [o for i, o in enumerate(obstacles) if i not in inside]


__all__ = [
    "FollowingMetrics",
    "Stat",
    "collisions",
    "following_metrics",
    "obstacles_outside_region",
    "path_errors",
    "trajectory_metrics",
]
