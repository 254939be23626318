"""The online follower's model of one path: the 1-D limits of the head, computed once per path.

:class:`FollowerModel` turns the joint limits into a cap on x = hdot^2 at every
node of a fine grid of the head length h and a bound alpha on |hddot| on every
segment, with the offline method's own model (:mod:`scdm.motion.timescaling`),
and runs the backward pass towards each end of the path (the braking curves).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from scdm.motion.limits import actuator_positions_of_angles, breakpoints
from scdm.motion.timescaling import (
    TimeScaling,
    braking_curves,
    grid,
    grid_step,
    path_channels,
)
from scdm.motion.trajectory import MotionLimits
from scdm.scene.scene_file import Scene
from scdm.scp.solver import SlidingControlPoints
from scdm.tolerances import BREAK_EPS


class FollowerModel:
    """Speed caps, acceleration bounds and braking curves of one control-point set.

    Built once per solver (a few tens of ms on the demo) and shared by every
    follower on that path.

    Attributes:
        solver: the SCP solver.
        limits: the motion limits.
        s: (G,) grid of head lengths, 0 .. path length.
        cap: (G,) cap on x = hdot^2 at every node (speed limits and kinks); inside a
            segment x stays below the larger of its two nodes' caps.
        alpha: (G - 1,) bound on |hddot| on every segment.
        r: (G,) running sum of 2 alpha ds.
        forward: (G,) B_f, the largest x at each node from which the head can
            brake to rest at the path end, holding every cap ahead.
        backward: (G,) B_b, the same towards L_H = 0.
    """

    def __init__(self, solver: SlidingControlPoints, limits: MotionLimits) -> None:
        self.solver, self.limits = solver, limits
        self.path_length = solver.path_length
        big_l = solver.link_length
        step = grid_step(limits, big_l)
        breaks = breakpoints(solver, 0.0, self.path_length)
        self.s = grid(0.0, self.path_length, step=step, breaks=breaks, eps=BREAK_EPS * big_l)
        self.breaks = np.flatnonzero(np.isin(self.s, breaks))
        answer = solver.query().batch(self.s)
        if not (answer.valid.all() and answer.drum_feasible.all()):
            solver.follow(self.s)  # raises where no configuration exists
        channels = path_channels(solver, self.s, limits, answer=answer)
        # The shared model (scdm.motion.timescaling), its rounds judged on the symmetric
        # bound this follower integrates with: one |hddot| bound either way.
        _, bounds = TimeScaling(self.s, self.breaks, channels, limits).fastest(symmetric=True)
        self.cap, self.alpha = bounds.cap, bounds.symmetric
        self.r, self.forward, self.backward = braking_curves(self.cap, self.alpha, np.diff(self.s))
        head = limits.head_speed
        self.head_speed = limits.v_max if head is None else min(head, limits.v_max)
        act = limits.actuators
        n = solver.n_links
        self._act_v = None if act is None else act.actuator_speed_limits(n)
        self._act_a = None if act is None else act.actuator_acceleration_limits(n)
        self._s_list: list[float] = self.s.tolist()
        self._r_list: list[float] = self.r.tolist()
        self._a_list: list[float] = self.alpha.tolist()
        self._f_list: list[float] = self.forward.tolist()
        self._b_list: list[float] = self.backward.tolist()
        self._seg_list: list[float] = np.maximum(self.cap[:-1], self.cap[1:]).tolist()
        self._query = solver.query()
        self._tail = _TailFrames(solver)

    @classmethod
    def from_scene(cls, scene: Scene, limits: MotionLimits | None = None) -> FollowerModel:
        """The model of a scene's path, with the scene's limits unless given."""
        solver = SlidingControlPoints.from_scene(scene)
        return cls(solver, MotionLimits.from_scene(scene) if limits is None else limits)

    # -- the grid as functions of h -------------------------------------------------------

    def segment(self, h: float) -> int:
        """The grid segment containing h (the last one at the path end)."""
        i = bisect.bisect_right(self._s_list, h) - 1
        return min(max(i, 0), len(self._s_list) - 2)

    def r_at(self, h: float) -> float:
        i = self.segment(h)
        return self._r_list[i] + 2.0 * self._a_list[i] * (h - self._s_list[i])

    def brake_curve(self, h: float, direction: int) -> float:
        """The largest x = hdot^2 at h, moving in ``direction``, that can still stop in time."""
        i = self.segment(h)
        if direction > 0:
            return self._f_list[i + 1] + self._r_list[i + 1] - self.r_at(h)
        return self._b_list[i] - self._r_list[i] + self.r_at(h)

    # -- the body -------------------------------------------------------------------------

    def joints(self, h: float) -> np.ndarray:
        """Joint points (N + 1, 3) at one head length (the solver's own answer)."""
        out = self._query.single(h)
        return self.solver.follow(h) if out is None else out

    def joints_batch(self, h: np.ndarray) -> np.ndarray:
        return self._query.batch(h).joints

    def angles(self, joints: np.ndarray, head_length: float) -> tuple[np.ndarray, float]:
        """Joint angles (N, 2) and drum rotation of one body, as ``solver.solve`` has them."""
        return self._tail.angles(joints, head_length)

    def actuators(self, joint_angles: np.ndarray, drum_angle: float) -> np.ndarray | None:
        """(3N + 1,) cable lengths and drum angle of one body, None without actuator limits.

        The cable model on one pose: about 0.1 ms at 12 links, within the period's budget.
        """
        act = self.limits.actuators
        if act is None:
            return None
        return actuator_positions_of_angles(joint_angles[None], np.array([drum_angle]), act)[0]

    def actuator_ratios(
        self, positions: np.ndarray, now: np.ndarray, before: np.ndarray
    ) -> tuple[float, float]:
        """Largest cable or drum speed and acceleration over their limits of a new sample.

        The controllers' finite differences (:func:`scdm.motion.limits.actuator_excess`)
        over the last period and at the current sample, from ``before`` and ``now``.
        """
        assert self._act_v is not None and self._act_a is not None
        t = self.limits.period
        step = positions - now
        bend = step - (now - before)
        return (
            float((np.abs(step) / self._act_v).max()) / t,
            float((np.abs(bend) / self._act_a).max()) / (t * t),
        )

    def tail_frame(self, drum_angle: float) -> np.ndarray:
        """The tail frame T_1 (3, 3) at a drum rotation (NaN: a feeder's fixed frame)."""
        return self._tail.frame(drum_angle)


class _TailFrames:
    """Joint angles and drum rotation of one body in plain floats (the period's hot path).

    Same definitions as :meth:`SlidingControlPoints.solve`: the tail frame
    turns with the drum, whose rotation is how far the tail joint's slot has
    moved along the circle since L_H = 0 (constant once the tail has left).
    """

    def __init__(self, solver: SlidingControlPoints) -> None:
        self.drum = solver.drum
        self.frame0 = solver.tail_frames(np.array([0.0]))[0]
        query = solver.query()
        self.circle = query.circle
        self.released = query.released
        self.release = [] if query.schedule is None else query.schedule.release[:-1].tolist()
        self.n = solver.n_links
        self.axis = None if solver.drum is None else np.asarray(solver.drum.axis, dtype=float)

    def rotation(self, joints: np.ndarray, head_length: float) -> float:
        circle = self.circle
        if circle is None:
            return math.nan
        m = sum(1 for r in self.release if r > head_length)
        if m == 0:
            return self.released  # the tail has left: the drum turns no more
        a = joints[m].tolist()
        phi = circle.behind_scalar(a[0], a[1], a[2])
        if phi is None:
            return math.nan
        # The tail's slot started N steps from the exit; the rotation is how far it moved.
        return self.n * circle.step - (phi + (m - 1) * circle.step)

    def frame(self, rotation: float) -> np.ndarray:
        if self.axis is None or math.isnan(rotation):
            return self.frame0
        k = self.axis
        kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        turn = np.eye(3) + math.sin(rotation) * kx + (1.0 - math.cos(rotation)) * (kx @ kx)
        return turn @ self.frame0

    def angles(self, joints: np.ndarray, head_length: float) -> tuple[np.ndarray, float]:
        rotation = self.rotation(joints, head_length)
        f = self.frame(rotation).tolist()
        p = joints.tolist()
        out = []
        for i in range(self.n):
            d = [p[i + 1][c] - p[i][c] for c in range(3)]
            # p = frame^T d
            x = f[0][0] * d[0] + f[1][0] * d[1] + f[2][0] * d[2]
            y = f[0][1] * d[0] + f[1][1] * d[1] + f[2][1] * d[2]
            z = f[0][2] * d[0] + f[1][2] * d[1] + f[2][2] * d[2]
            alpha = math.atan2(y, x)
            beta = math.atan2(-z, math.hypot(x, y))
            out.append((alpha, beta))
            ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
            # frame = frame @ Rz(alpha) @ Ry(beta), Rz Ry = [[ca cb, -sa, ca sb],
            # [sa cb, ca, sa sb], [-sb, 0, cb]]
            m = ((ca * cb, -sa, ca * sb), (sa * cb, ca, sa * sb), (-sb, 0.0, cb))
            f = [
                [row[0] * m[0][j] + row[1] * m[1][j] + row[2] * m[2][j] for j in range(3)]
                for row in f
            ]
        return np.array(out), rotation


__all__ = ["FollowerModel"]
