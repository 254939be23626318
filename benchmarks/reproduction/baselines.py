"""The two baselines of Table I, on SCP's interfaces: a solver and head lengths in, joints out.

Both follow the *control polyline* (``solver.control_points``: the base
control points, then the path), whose arc length at the head is the base
polyline's length plus L_H, exactly where SCP's head is; joint j's
follow-the-leader target is the polyline's point (N - j) L of arc behind
the head's, j = 0 (tail) .. N (head).

GS, Gradient Search: search-based following ([19], [20], [23])
    An optimisation over the joint angles of the whole body. The tail joint
    J_0 is where the base puts it (its target, the feed), with the tail
    frame T_1 along the link behind it, which follows the leader too (from
    the polyline point L of arc behind J_0's target to that target; Y
    towards the drum axis or the feeder's ``up``, as
    :meth:`scdm.scene.robot.Robot.initial_tail_frame`);
    the free variables are all N pairs (alpha_i, beta_i), and J_1 .. J_N,
    the head included, follow from them by forward kinematics (Eq. 1). The
    cost is the sum of squared distances of J_1 .. J_N to their targets,
    divided by L^2; the head is not pinned to the path, its tip error is part
    of the cost. The joint limits |alpha_i|, |beta_i| <= joint limit are box
    bounds. Each control cycle runs a fixed budget of projected
    Levenberg-Marquardt iterations (analytic Jacobian: d J_k / d q_i is the
    joint axis crossed with J_k - J_i; a step is clipped to the bounds and
    kept only if it lowers the cost), warm-started from the previous cycle's
    angles. Targets L of arc apart are closer than L across a bend, so no
    configuration meets them all: tip and path errors are those of the best
    compromise found within the budget, and nothing keeps the links in the
    control region, so they cut corners (the collisions of Table I).

SEG, geometry-based ([21], [22])
    Each joint is found backwards from the head: J_j is the intersection of
    the sphere of radius L around J_{j+1} with the polyline, the one nearest
    behind J_{j+1} along the polyline. Every link is exactly L long and every
    joint on the polyline; the motion may jump where the nearest
    intersection changes line.

Timing (Table I's time column, the same for every method): :func:`run_timed`
runs a method's whole sequence of cycles, one cycle at a time as a
controller would, and returns the wall time of the whole run.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np

from scdm.model.kinematics import inverse_kinematics
from scdm.rotations import frame_from_direction
from scdm.scene.robot import PointsBase
from scdm.scp.solver import SlidingControlPoints


@dataclasses.dataclass(frozen=True)
class _Polyline:
    """The control polyline with its arc lengths and segment data."""

    points: np.ndarray
    arc: np.ndarray
    start: np.ndarray
    direction: np.ndarray
    length: np.ndarray
    base_length: float

    @staticmethod
    def of(solver: SlidingControlPoints) -> _Polyline:
        pts = solver.control_points
        d = np.diff(pts, axis=0)
        length = np.linalg.norm(d, axis=1)
        arc = np.concatenate([[0.0], np.cumsum(length)])
        return _Polyline(pts, arc, pts[:-1], d, length, float(arc[solver.n_links]))

    def point_at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points at arc lengths ``s`` and the segment each lies on."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.arc[-1])
        seg = np.clip(np.searchsorted(self.arc, s, side="right") - 1, 0, self.length.size - 1)
        frac = (s - self.arc[seg]) / self.length[seg]
        return self.start[seg] + frac[..., None] * self.direction[seg], seg


class GradientSearch:
    """GS: a bounded Levenberg-Marquardt search over all joint angles, per cycle (module doc).

    Args:
        solver: the SCP solver (its control polyline, base, N and L).
        iterations: the budget of LM iterations per control cycle (each one
            forward kinematics evaluation; fewer when a step no longer moves).
        joint_limit: bound of |alpha_i| and |beta_i| (radians); default the
            solver's robot's, else 30 degrees.
        damping: the first cycle's LM damping (relative to diag(J^T J)); it
            adapts (x 1/3 on a kept step, x 4 on a rejected one) and carries
            over between cycles with the warm start.
    """

    def __init__(
        self,
        solver: SlidingControlPoints,
        *,
        iterations: int = 10,
        joint_limit: float | None = None,
        damping: float = 1e-3,
    ) -> None:
        if not (isinstance(iterations, int) and iterations >= 1):
            raise ValueError(f"iterations must be a positive integer, got {iterations!r}")
        self.solver = solver
        self.poly = _Polyline.of(solver)
        self.n, self.big_l = solver.n_links, solver.link_length
        robot = solver.robot
        limit = robot.joint_limit if robot is not None and joint_limit is None else joint_limit
        self.joint_limit = math.radians(30.0) if limit is None else float(limit)
        if not 0.0 < self.joint_limit <= math.pi / 2:
            raise ValueError(f"joint_limit must be in (0, pi/2], got {self.joint_limit!r}")
        base = robot.base if robot is not None else None
        if solver.drum is not None:
            self.up = np.asarray(solver.drum.axis, dtype=float)
        elif isinstance(base, PointsBase):
            self.up = np.asarray(base.up, dtype=float)
        else:
            self.up = np.array([0.0, 0.0, 1.0])
        self.iterations, self.damping = iterations, float(damping)
        self._q: np.ndarray | None = None
        self._lam = self.damping
        #: The last cycle's joint angles (N, 2) and cost (sum of squared errors / L^2).
        self.angles = np.zeros((self.n, 2))
        self.cost = math.nan

    def reset(self) -> None:
        """Forget the warm start."""
        self._q, self._lam = None, self.damping

    def targets(self, head_length: float) -> np.ndarray:
        """(N + 1, 3) follow-the-leader targets: the polyline every L of arc behind the head."""
        s = self.poly.base_length + head_length - self.big_l * np.arange(self.n, -1, -1)
        return self.poly.point_at(s)[0]

    def tail_frame(self, head_length: float) -> np.ndarray:
        """Frame T_1 at the tail: X along the link behind it, itself following the leader.

        That link runs from the polyline point L of arc behind the tail's
        target (the polyline continued straight before its start) to the
        tail's target, so the frame turns continuously with L_H, as the
        body's own last link would; Y is nearest the drum axis or ``up``.
        """
        s = self.poly.base_length + head_length - self.big_l * self.n
        tail = self.poly.point_at(np.array(s))[0]
        behind = s - self.big_l
        if behind >= 0.0:
            back = self.poly.point_at(np.array(behind))[0]
        else:
            first = self.poly.direction[0] / self.poly.length[0]
            back = self.poly.points[0] + behind * first
        return frame_from_direction(tail - back, self.up)

    def step(self, head_length: float) -> np.ndarray:
        """Joint points (N + 1, 3) for one cycle, warm-started from the previous one."""
        target = self.targets(head_length)
        frame = self.tail_frame(head_length)
        lim = self.joint_limit
        if self._q is None:
            q = np.clip(inverse_kinematics(target, base_rotation=frame), -lim, lim)
        else:
            q = self._q
        pts, axes = self._forward(q, target[0], frame)
        res = (pts[1:] - target[1:]).ravel() / self.big_l
        cost = float(res @ res)
        lam = self._lam
        for _ in range(self.iterations):
            jac = self._jacobian(pts, axes)
            grad = jac.T @ res
            hess = jac.T @ jac
            diag = np.diag(hess) + 1e-12
            q_new = np.clip(
                q - np.linalg.solve(hess + lam * np.diag(diag), grad).reshape(self.n, 2), -lim, lim
            )
            moved = float(np.abs(q_new - q).max())
            pts_new, axes_new = self._forward(q_new, target[0], frame)
            res_new = (pts_new[1:] - target[1:]).ravel() / self.big_l
            cost_new = float(res_new @ res_new)
            if cost_new < cost:
                q, pts, axes, res, cost = q_new, pts_new, axes_new, res_new, cost_new
                lam = max(lam / 3.0, 1e-9)
            else:
                lam = min(lam * 4.0, 1e9)
            if moved < 1e-12:
                break
        self._q, self._lam = q, lam
        self.angles, self.cost = q, cost
        return pts

    def follow(self, head_lengths: np.ndarray) -> np.ndarray:
        """(T, N + 1, 3) for the cycles in order (warm-started along them)."""
        return np.array([self.step(float(h)) for h in np.atleast_1d(head_lengths)])

    def _forward(
        self, q: np.ndarray, tail: np.ndarray, frame: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Joint points (N + 1, 3) by Eq. (1) and the world axes of alpha_i, beta_i (N, 2, 3)."""
        ca, sa = np.cos(q[:, 0]), np.sin(q[:, 0])
        cb, sb = np.cos(q[:, 1]), np.sin(q[:, 1])
        z = np.zeros_like(ca)
        # Rot(Z, a) Rot(Y, b) for every joint at once, and the Y axis of Rot(Z, a).
        rzy = np.stack(
            [
                np.stack([ca * cb, -sa, ca * sb], -1),
                np.stack([sa * cb, ca, sa * sb], -1),
                np.stack([-sb, z, cb], -1),
            ],
            -2,
        )
        y_after_a = np.stack([-sa, ca, z], -1)
        axes = np.empty((self.n, 2, 3))
        dirs = np.empty((self.n, 3))
        f = frame
        for i in range(self.n):
            axes[i, 0] = f[:, 2]  # alpha_i turns about the parent frame's Z ...
            axes[i, 1] = f @ y_after_a[i]  # ... beta_i about the Y axis after alpha_i
            f = f @ rzy[i]
            dirs[i] = f[:, 0]
        pts = np.vstack([tail[None], tail[None] + self.big_l * np.cumsum(dirs, axis=0)])
        return pts, axes

    def _jacobian(self, pts: np.ndarray, axes: np.ndarray) -> np.ndarray:
        """d(J_k - target_k) / L for k = 1..N by (alpha_i, beta_i): axis x (J_k - J_i), k > i."""
        n = self.n
        rel = pts[None, 1:, :] - pts[:-1, None, :]  # (i, k - 1, 3): J_k - J_i
        cols = np.cross(axes[:, :, None, :], rel[:, None, :, :])  # (i, a|b, k - 1, 3)
        mask = np.arange(1, n + 1)[None, :] > np.arange(n)[:, None]  # k > i
        cols = cols * mask[:, None, :, None]
        return cols.reshape(2 * n, 3 * n).T / self.big_l


class GeometricSegmentation:
    """SEG: each joint where the sphere of radius L around the next one meets the polyline."""

    def __init__(self, solver: SlidingControlPoints) -> None:
        self.solver = solver
        self.poly = _Polyline.of(solver)
        self.n, self.big_l = solver.n_links, solver.link_length

    def follow(self, head_lengths: np.ndarray) -> np.ndarray:
        """(T, N + 1, 3) joint points, all cycles at once."""
        h = np.atleast_1d(np.asarray(head_lengths, dtype=float))
        poly = self.poly
        head, _ = poly.point_at(poly.base_length + h)
        joints = np.empty((h.size, self.n + 1, 3))
        joints[:, -1] = head
        arc = poly.base_length + h
        for j in range(self.n - 1, -1, -1):
            joints[:, j], arc = self._behind(joints[:, j + 1], arc)
        return joints

    def step(self, head_length: float) -> np.ndarray:
        """Joint points (N + 1, 3) for one cycle."""
        return self.follow(np.array([head_length]))[0]

    def _behind(self, center: np.ndarray, arc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sphere-polyline intersection nearest behind arc length ``arc`` (T,)."""
        poly = self.poly
        a, d, seg_len = poly.start, poly.direction, poly.length
        rel = a[None] - center[:, None]  # (T, M, 3)
        qa = np.einsum("ij,ij->i", d, d)[None]
        qb = 2.0 * np.einsum("tij,ij->ti", rel, d)
        qc = np.einsum("tij,tij->ti", rel, rel) - self.big_l**2
        disc = qb * qb - 4.0 * qa * qc
        root = np.sqrt(np.maximum(disc, 0.0))
        best = np.full(center.shape[0], -np.inf)
        for sign in (-1.0, 1.0):
            t = (-qb + sign * root) / (2.0 * qa)
            ok = (disc >= 0.0) & (t >= -_T_TOL) & (t <= 1.0 + _T_TOL)  # vertices: both sides
            s = poly.arc[:-1][None] + np.clip(t, 0.0, 1.0) * seg_len[None]
            ok &= s < arc[:, None] - 1e-9 * self.big_l
            best = np.maximum(best, np.where(ok, s, -np.inf).max(axis=1))
        best = np.where(np.isfinite(best), best, 0.0)  # none: the polyline's start
        return poly.point_at(best)[0], best


_T_TOL = 1e-9


def run_timed(
    step: Callable[[float], np.ndarray], head_lengths: np.ndarray
) -> tuple[np.ndarray, float]:
    """Joints (T, N + 1, 3) from ``step`` called once per cycle, and the run's wall time (s).

    The one timing of Table I's GS, SEG and SCP rows: the whole run, one
    cycle at a time in order (so warm starts carry over), timed as a whole;
    the table divides it by the cycles.
    """
    h = np.atleast_1d(np.asarray(head_lengths, dtype=float))
    t0 = time.perf_counter()
    out = [step(float(x)) for x in h]
    seconds = time.perf_counter() - t0
    return np.array(out), seconds


__all__ = ["GeometricSegmentation", "GradientSearch", "run_timed"]
