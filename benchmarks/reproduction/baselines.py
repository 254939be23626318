"""The two baselines of Table I, on SCP's interfaces: a solver and head lengths in, joints out.

Both put the body on the *control polyline* (``solver.control_points``: the
base control points, then the path) behind the head, whose place on it is
the arc length base length + L_H, exactly where SCP's head is.

GS, search-based ([23], [20])
    Each control cycle, the joint points J_0..J_{N-1} (the head J_N is put
    on the polyline at L_H) are found by iterative gradient-based
    optimisation (``scipy.optimize.least_squares``, Levenberg-Marquardt,
    analytic Jacobian), warm-started from the previous cycle's answer, so
    that every joint lies on the polyline behind the head and every link is
    L long: residuals w (|J_{j+1} - J_j| - L) / L and dist(J_j, polyline) / L,
    plus a small damping r |J_j - J_j,prev| / L that picks, among the
    configurations that fit, the one nearest the previous cycle (the fit
    alone leaves the joints free to slide along the polyline). Nothing keeps
    the joints on the right lines, so a link may cut across.

SEG, geometry-based ([21], [22])
    Each joint is found backwards from the head: J_j is the intersection of
    the sphere of radius L around J_{j+1} with the polyline, the one nearest
    behind J_{j+1} along the polyline. Every link is exactly L long and every
    joint on the polyline; the motion may jump where the nearest
    intersection changes line.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from scipy.optimize import least_squares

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
    """GS: joints by warm-started least squares onto the polyline behind the head (module doc).

    Args:
        solver: the SCP solver (its control polyline, N and L).
        link_weight: weight w of the link-length residuals.
        damping: weight r of the pull towards the previous cycle.
        tol: relative tolerance of the solver (xtol and ftol).
        max_nfev: evaluation budget per cycle.
    """

    def __init__(
        self,
        solver: SlidingControlPoints,
        *,
        link_weight: float = 10.0,
        damping: float = 1e-3,
        tol: float = 1e-9,
        max_nfev: int = 50,
    ) -> None:
        self.solver = solver
        self.poly = _Polyline.of(solver)
        self.n, self.big_l = solver.n_links, solver.link_length
        self.link_weight, self.damping = float(link_weight), float(damping)
        self.tol, self.max_nfev = float(tol), int(max_nfev)
        self._x: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the warm start."""
        self._x = None

    def initial_guess(self, head_length: float) -> np.ndarray:
        """Polyline points one L of arc apart behind the head (the first cycle's start)."""
        s = self.poly.base_length + head_length - self.big_l * np.arange(self.n, 0, -1)
        return self.poly.point_at(s)[0]

    def step(self, head_length: float) -> np.ndarray:
        """Joint points (N + 1, 3) for one cycle, warm-started from the previous one."""
        head, seg = self.poly.point_at(self.poly.base_length + head_length)
        behind = self.poly.points[: int(seg) + 1]
        starts = np.vstack([behind[:-1], behind[-1:]])
        ends = np.vstack([behind[1:], head[None]])
        x0 = self.initial_guess(head_length) if self._x is None else self._x
        res = least_squares(
            self._residuals,
            x0.ravel(),
            jac=self._jacobian,
            args=(head, starts, ends, x0.ravel()),
            method="lm",
            max_nfev=self.max_nfev,
            xtol=self.tol,
            ftol=self.tol,
        )
        self._x = res.x.reshape(self.n, 3)
        return np.vstack([self._x, head[None]])

    def follow(self, head_lengths: np.ndarray) -> np.ndarray:
        """(T, N + 1, 3) for the cycles in order (warm-started along them)."""
        return self.follow_timed(head_lengths)[0]

    def follow_timed(self, head_lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joints and the computation time of every cycle (s)."""
        return _timed(self.step, head_lengths)

    # -- least squares ---------------------------------------------------------------------

    def _closest(
        self, joints: np.ndarray, starts: np.ndarray, ends: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        d = ends - starts
        dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
        rel = joints[:, None, :] - starts[None]
        t = np.clip(np.einsum("kij,ij->ki", rel, d) / dd, 0.0, 1.0)
        foot = starts[None] + t[..., None] * d[None]
        dist = np.linalg.norm(joints[:, None, :] - foot, axis=-1)
        k = np.argmin(dist, axis=1)
        rows = np.arange(joints.shape[0])
        return dist[rows, k], foot[rows, k]

    def _residuals(
        self,
        x: np.ndarray,
        head: np.ndarray,
        starts: np.ndarray,
        ends: np.ndarray,
        prev: np.ndarray,
    ) -> np.ndarray:
        joints = x.reshape(self.n, 3)
        chain = np.vstack([joints, head[None]])
        links = np.linalg.norm(np.diff(chain, axis=0), axis=1)
        dist, _ = self._closest(joints, starts, ends)
        return np.concatenate(
            [
                self.link_weight * (links / self.big_l - 1.0),
                dist / self.big_l,
                self.damping * (x - prev) / self.big_l,
            ]
        )

    def _jacobian(
        self,
        x: np.ndarray,
        head: np.ndarray,
        starts: np.ndarray,
        ends: np.ndarray,
        prev: np.ndarray,
    ) -> np.ndarray:
        n, big_l = self.n, self.big_l
        joints = x.reshape(n, 3)
        chain = np.vstack([joints, head[None]])
        d = np.diff(chain, axis=0)
        u = d / np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
        jac = np.zeros((5 * n, 3 * n))
        jac[2 * n :] = np.eye(3 * n) * (self.damping / big_l)
        w = self.link_weight / big_l
        rows = np.arange(n)
        cols = 3 * rows[:, None] + np.arange(3)[None, :]
        jac[rows[:, None], cols] = -w * u  # link j starts at joint j ...
        jac[rows[:-1, None], cols[1:]] = w * u[:-1]  # ... and ends at joint j + 1 (not the head)
        dist, foot = self._closest(joints, starts, ends)
        grad = (joints - foot) / np.maximum(dist, 1e-12)[:, None]
        grad[dist < 1e-12] = 0.0
        jac[n + rows[:, None], cols] = grad / big_l
        return jac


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

    def follow_timed(self, head_lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joints computed one cycle at a time, with each cycle's computation time (s)."""
        return _timed(self.step, head_lengths)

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


def _timed(step, head_lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = np.atleast_1d(np.asarray(head_lengths, dtype=float))
    out = []
    seconds = np.empty(h.size)
    for k, x in enumerate(h):
        t0 = time.perf_counter()
        out.append(step(float(x)))
        seconds[k] = time.perf_counter() - t0
    return np.array(out), seconds


def scp_follow_timed(
    solver: SlidingControlPoints, head_lengths: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """SCP one cycle at a time (``solver.follow(float)``), with each cycle's time (s)."""
    return _timed(solver.follow, head_lengths)


__all__ = ["GeometricSegmentation", "GradientSearch", "scp_follow_timed"]
