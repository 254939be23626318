"""Time-optimal scaling of a head sliding motion (R-SCP's default ``optimal`` method).

J(s) is known along the whole motion (s = head distance travelled), so
joint velocity is J'(s) sdot and acceleration J''(s) sdot^2 + J'(s) sddot.
A forward-backward pass on x = sdot^2 over a fine grid of s (the
phase-plane / TOPP construction) gives the fastest profile those bounds
allow, in closed form and vectorised: with a constant bound on sddot per
grid segment, the backward pass is a reversed running minimum and the
forward pass a running minimum (see :func:`_forward_backward`). Where the
body changes control lines (a window boundary) J'(s) jumps, so the
samples see an acceleration |Delta J'| sdot / T: the profile passes such
a *kink* at sdot <= rho a_max T / |Delta J'| and keeps the remaining
(1 - rho) a_max for the smooth part around it (:data:`KINK_SHARE`). The
profile is then sampled at the control period, and the samples are
checked by finite differences; where a sample overshoots (the grid model
is a model), the profile is lowered locally and the pass repeated, up to
``k_max`` times (the loop of Algorithm 1). J(s) is continuous everywhere
(joints leave a drum through the exit hand-over of
:mod:`scdm.scp.handover`), so every speed and acceleration limit can be held.

The path model here (:class:`PathModel`) is shared with the paper's method
(:mod:`scdm.motion.paper`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.errors import InputError, Problem
from scdm.model.planning_angle import (
    planning_angles_from_joints,
)
from scdm.motion.limits import breakpoints, motion_excess
from scdm.motion.trajectory import MotionLimits
from scdm.scp.solver import SlidingControlPoints
from scdm.scp.windows import Answer
from scdm.tolerances import A_MARGIN, BREAK_EPS, V_MARGIN

KINK_SHARE = 0.85
"""rho: share of a_max a kink may take; the smooth acceleration around it gets the rest."""
GRID_STEP = 0.5
"""Grid spacing in s as a share of v_max T (the head's travel per cycle at full speed)."""
MIN_LOCAL_CAP = 1e-3
"""Paper method: a local limit is never lowered below this share of the full one."""
PAPER_GROWTH = 20
"""Paper method: stop lowering limits once the motion has this many times the request's cycles."""
REPAIR_SHRINK = 0.97
"""A repaired stretch is planned this much below the value that would just hold the limit."""


# ============================================================================ the path model


@dataclasses.dataclass(frozen=True)
class Channel:
    """One family of limited quantities along the grid: joint points, the head, or gammas.

    Attributes:
        name: ``joints``, ``head`` or ``gamma``.
        slope: (G - 1, C) |dY/ds| on every grid segment (chord slopes).
        kink: (G, C, D) jump of dY/ds at every grid node (zero at the ends).
        curvature: (G, C) |d2Y/ds2| at every node (zero at kinks, which are
            handled apart).
        v_limit: limit of |dY/dt|.
        a_limit: limit of |d2Y/dt2|, or None.
    """

    name: str
    slope: np.ndarray
    kink: np.ndarray
    curvature: np.ndarray
    v_limit: float
    a_limit: float | None


class PathModel:
    """The motion's path J(s) on a grid of head distance s, with everything the passes need.

    s runs from 0 to S = |stop - start|, L_H = start + sign * s. The grid is
    uniform (:data:`GRID_STEP` of v_max T) plus every breakpoint in between
    (window boundaries, joints leaving the drum), so that each segment lies
    where J(s) is smooth, refined around the breakpoints so that the profile
    can slow down for a kink and speed up right after it.

    Attributes:
        s: (G,) grid nodes; h: (G,) their head sliding lengths.
        breaks: nodes where slope changes count as kinks (not curvature).
        joints: (G, N + 1, 3) J(s) on the grid; channels: the limited quantities.
    """

    def __init__(
        self, solver: SlidingControlPoints, *, start: float, stop: float, limits: MotionLimits
    ) -> None:
        self.solver, self.limits = solver, limits
        self.start, self.stop = float(start), float(stop)
        self.sign = 1.0 if stop >= start else -1.0
        self.length = abs(self.stop - self.start)
        eps = BREAK_EPS * solver.link_length
        step = min(GRID_STEP * limits.v_max * limits.period, solver.link_length / 16.0)
        uniform = np.linspace(0.0, self.length, max(8, math.ceil(self.length / step)) + 1)
        # Too short a motion to resolve breakpoints gets a plain grid.
        nodes = np.zeros(0) if self.length < 1e3 * eps else self._breakpoint_nodes()
        self.s = _refined_grid(uniform, nodes, eps, step)
        self.breaks = _kink_nodes(self.s, nodes, step)
        self.h = self.start + self.sign * self.s
        self.h[-1] = self.stop
        self.ds = np.diff(self.s)
        self.joints = solver.follow(self.h)
        self.channels = self._channels()

    def _breakpoint_nodes(self) -> np.ndarray:
        """The breakpoints within the motion as head distances s, sorted, duplicates dropped.

        Breakpoints are kept apart however close (a joint leaving the drum
        1e-9 L before a window ends is a kink of its own).
        """
        lo, hi = min(self.start, self.stop), max(self.start, self.stop)
        nodes = np.sort(np.abs(breakpoints(self.solver, lo, hi) - self.start))
        if nodes.size:
            keep = np.concatenate([[True], np.diff(nodes) > 1e-12 * self.solver.link_length])
            nodes = nodes[keep]
        return nodes[(nodes > 0.0) & (nodes < self.length)]

    def _channels(self) -> list[Channel]:
        lim = self.limits
        out = [self._channel("joints", self.joints, lim.v_max, lim.a_max)]
        if lim.head_speed is not None:
            out.append(self._channel("head", self.h[:, None, None], lim.head_speed, None))
        if lim.planning_rate_max or lim.planning_accel_max:
            gamma = self.planning_angles()
            if gamma.shape[1]:
                out.append(
                    self._channel(
                        "gamma",
                        gamma[..., None],
                        lim.planning_rate_max or math.inf,
                        lim.planning_accel_max,
                    )
                )
        return out

    def planning_angles(self) -> np.ndarray:
        """(G, N - 1) planning angles on the grid, from the joint points (Eq. 14)."""
        return planning_angles_from_joints(self.joints)

    def _channel(
        self, name: str, values: np.ndarray, v_limit: float, a_limit: float | None
    ) -> Channel:
        ds = self.ds
        m = np.diff(values, axis=0) / ds[:, None, None]  # chord slopes (G-1, C, D)
        kink = np.zeros(values.shape)
        kink[1:-1] = m[1:] - m[:-1]
        half = 0.5 * (ds[1:] + ds[:-1])
        curvature = np.zeros(values.shape[:2])
        curvature[1:-1] = _norm(kink[1:-1]) / half[:, None]
        curvature[self.breaks] = 0.0
        smooth = np.ones(values.shape[0], bool)
        smooth[self.breaks] = False
        kink[smooth] = 0.0
        return Channel(name, _norm(m), kink, curvature, v_limit, a_limit)

    # -- bounds for the passes --------------------------------------------------------------

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Caps on x = sdot^2 at every node and on |sddot| on every segment.

        Velocity (per node): x <= (v / |Y'|)^2 for every quantity, both
        neighbouring segments. Kinks: x <= (rho a T / sum |Delta Y'|)^2 over
        each cluster of boundaries closer than two cycles' travel, whose
        second differences can add up. Acceleration (per segment):
        |Y' sddot + Y'' x| <= a gives |sddot| <= (a - |Y''| x) / |Y'|, with
        a reduced to (1 - rho) a within two cycles' travel of a kink.
        """
        lim = self.limits
        g = self.s.size
        cap = np.full(g, np.inf)
        for ch in self.channels:
            gain = np.zeros(g)
            gain[:-1] = ch.slope.max(axis=1)
            gain[1:] = np.maximum(gain[1:], ch.slope.max(axis=1))
            with np.errstate(divide="ignore"):
                cap = np.minimum(cap, (ch.v_limit * (1.0 - V_MARGIN) / gain) ** 2)
        cap[[0, -1]] = 0.0
        zone = np.zeros(g - 1, bool)
        top = float(np.sqrt(cap[np.isfinite(cap)].max(initial=0.0)))
        for first, last in self._clusters(2.2 * top * lim.period):
            x_kink = self._kink_cap(first, last)
            if not math.isfinite(x_kink):
                continue
            kinks = self.breaks[(self.breaks >= first) & (self.breaks <= last)]
            cap[kinks] = np.minimum(cap[kinks], x_kink)
            # Travel within two cycles of passing the kink at sqrt(x_kink), accelerating
            # at most a_max meanwhile: the samples whose second differences see it.
            reach = 2.0 * lim.period * (math.sqrt(x_kink) + lim.period * lim.a_max)
            lo, hi = self.s[first] - reach, self.s[last] + reach
            zone |= (self.s[1:] > lo) & (self.s[:-1] < hi)
        return cap, self._accel_bounds(cap, zone)

    def _clusters(self, gap: float) -> list[tuple[int, int]]:
        if not self.breaks.size:
            return []
        b = self.breaks
        split = np.flatnonzero(np.diff(self.s[b]) > gap)
        firsts = np.concatenate([[b[0]], b[split + 1]])
        lasts = np.concatenate([b[split], [b[-1]]])
        return list(zip(firsts.tolist(), lasts.tolist(), strict=True))

    def _kink_cap(self, first: int, last: int) -> float:
        t = self.limits.period
        x = math.inf
        for ch in self.channels:
            if ch.a_limit is None:
                continue
            jump = _norm(ch.kink[first : last + 1]).sum(axis=0).max()
            if jump > 0:
                x = min(x, (KINK_SHARE * ch.a_limit * (1.0 - A_MARGIN) * t / jump) ** 2)
        return x

    def _accel_bounds(self, cap: np.ndarray, zone: np.ndarray) -> np.ndarray:
        alpha = np.full(self.s.size - 1, np.inf)
        for ch in self.channels:
            if ch.a_limit is None:
                continue
            a = ch.a_limit * (1.0 - A_MARGIN)
            budget = np.where(zone, (1.0 - KINK_SHARE) * a, a)
            curv = np.maximum(ch.curvature[:-1], ch.curvature[1:])  # (G-1, C)
            # Keep the curvature term below half the budget: x <= budget / (2 |Y''|).
            with np.errstate(divide="ignore"):
                x_curv = (budget / (2.0 * curv.max(axis=1))) ** 1.0
            np.minimum(cap[:-1], x_curv, out=cap[:-1])
            np.minimum(cap[1:], x_curv, out=cap[1:])
            x_seg = np.minimum(cap[:-1], cap[1:])
            with np.errstate(divide="ignore", invalid="ignore"):
                per = (budget[:, None] - curv * x_seg[:, None]) / ch.slope
            per = np.where(ch.slope > 0, per, np.inf)
            alpha = np.minimum(alpha, per.min(axis=1))
        return np.maximum(alpha, 0.0)


def _refined_grid(uniform: np.ndarray, nodes: np.ndarray, eps: float, step: float) -> np.ndarray:
    """The uniform grid, the breakpoint nodes, and nodes at doubling distances around them.

    x = sdot^2 is linear between nodes, so without the refinement the profile
    could not slow down for a kink and speed up again right after it. Nodes
    closer than 2 eps to a breakpoint or to each other are dropped (their
    chord slopes would be unreliable).
    """
    length = float(uniform[-1])
    offsets = 4.0 * eps * 2.0 ** np.arange(max(1, math.ceil(math.log2(step / (4 * eps)))))
    refine = np.concatenate(
        [(nodes[:, None] - offsets).ravel(), (nodes[:, None] + offsets).ravel()]
    )
    extra = np.concatenate([uniform, refine])
    extra = extra[(extra >= 0.0) & (extra <= length)]
    near = (extra > 0.0) & (extra < length) & ~_spaced(extra, 2.0 * eps)
    if nodes.size:
        near |= _distance_to(nodes, extra) < 2.0 * eps
    return np.unique(np.concatenate([[0.0, length], extra[~near], nodes]))


def _kink_nodes(s: np.ndarray, nodes: np.ndarray, step: float) -> np.ndarray:
    """Breakpoint nodes and the refined nodes around them (within 0.75 grid steps).

    A slope change there is local to the breakpoint, not a curvature spread
    over the grid, so it is counted as a kink.
    """
    breaks = np.searchsorted(s, nodes)
    if not nodes.size:
        return breaks
    local = np.flatnonzero(_distance_to(nodes, s) < 0.75 * step)
    local = local[(local > 0) & (local < s.size - 1)]
    return np.union1d(breaks, local)


def _distance_to(sorted_points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Distance from every x to the nearest of ``sorted_points`` (non-empty)."""
    pos = np.searchsorted(sorted_points, x)
    hi = sorted_points[np.minimum(pos, sorted_points.size - 1)]
    lo = sorted_points[np.maximum(pos - 1, 0)]
    return np.minimum(np.abs(hi - x), np.abs(lo - x))


def _spaced(x: np.ndarray, gap: float) -> np.ndarray:
    """Which values of ``x`` are at least ``gap`` above the previous kept one (sorted order)."""
    order = np.argsort(x, kind="stable")
    xs = x[order]
    keep_sorted = np.concatenate([[True], np.diff(xs) >= gap])
    keep = np.empty(x.size, bool)
    keep[order] = keep_sorted
    return keep


def _norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (faster than np.linalg.norm for 3-vectors)."""
    return np.sqrt(np.einsum("...i,...i->...", v, v))


# ============================================================================ optimal method


def _forward_backward(cap: np.ndarray, alpha: np.ndarray, ds: np.ndarray) -> np.ndarray:
    """The fastest x = sdot^2 under x <= cap (nodes) and |sddot| <= alpha (segments).

    With sddot constant on a segment, x changes linearly: |x_{g+1} - x_g| <=
    2 alpha_g ds_g. The backward pass B_g = min(cap_g, B_{g+1} + 2 alpha_g ds_g)
    unrolls to min over g' >= g of (cap_g' + R_g' ) - R_g with R the running
    sum of 2 alpha ds (a reversed running minimum); the forward pass
    x_{g+1} = min(B_{g+1}, x_g + 2 alpha_g ds_g) to R_g + min over g' <= g of
    (B_g' - R_g'). Both are exact for this recursion, and vectorised.
    """
    r = np.concatenate([[0.0], np.cumsum(2.0 * alpha * ds)])
    back = np.minimum.accumulate((cap + r)[::-1])[::-1] - r
    back = np.minimum(back, cap)
    x = r + np.minimum.accumulate(back - r)
    x = np.clip(np.minimum(x, back), 0.0, None)
    # The running sums carry an absolute rounding error of a few ulps of r[-1]: where
    # x is below that, it is a tiny cap rounded away; restore it.
    tol = 64.0 * np.finfo(float).eps * r[-1]
    low = x < tol
    x[low] = np.minimum(cap[low], tol)
    x[[0, -1]] = 0.0
    return x


def _sample(s: np.ndarray, x: np.ndarray, period: float) -> np.ndarray:
    """Head distances at every control period along the profile x(s), ending exactly at s[-1].

    Each segment is crossed at constant sddot, so its duration is
    2 ds / (sdot_g + sdot_{g+1}) and positions within it follow
    s_g + sdot_g tau + sddot tau^2 / 2. The profile's duration is stretched
    to a whole number of periods (which only lowers speed and acceleration).
    """
    ds = np.diff(s)
    v = np.sqrt(x)
    both = v[:-1] + v[1:]
    # A segment with no speed at either end (a motion too short to leave rest) is
    # crossed in one control period.
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = np.where(both > 0.0, 2.0 * ds / both, period)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    total = t[-1]
    count = max(1, math.ceil(total / period - 1e-9))
    tau = np.arange(1, count) * (total / count)
    g = np.clip(np.searchsorted(t, tau, side="right") - 1, 0, s.size - 2)
    local = tau - t[g]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.nan_to_num((x[g + 1] - x[g]) / (2.0 * ds[g]))
    pos = np.clip(s[g] + v[g] * local + 0.5 * u * local * local, s[g], s[g + 1])
    return np.concatenate([[0.0], pos, [s[-1]]])


def optimal_heads(model: PathModel, *, k_max: int) -> tuple[np.ndarray, Answer]:
    """Head lengths of the near-time-optimal profile, repaired until the samples hold."""
    cap, alpha = model.bounds()
    for iteration in range(1, k_max + 1):
        x = _forward_backward(cap, alpha, model.ds)
        heads = to_heads(model, _sample(model.s, x, model.limits.period))
        answer, over_v, over_a = sample_excess(model, heads)
        held = over_v.max(initial=0.0) <= 1.0 and over_a.max(initial=0.0) <= 1.0
        if held or iteration == k_max:
            return heads, answer
        _tighten(model, heads, over_v, over_a, cap, alpha)
    raise InputError(Problem("k_max", f"must be a positive integer, got {k_max!r}"))


def to_heads(model: PathModel, s: np.ndarray) -> np.ndarray:
    heads = model.start + model.sign * s
    heads[0], heads[-1] = model.start, model.stop
    return heads


def sample_excess(model: PathModel, heads: np.ndarray) -> tuple[Answer, np.ndarray, np.ndarray]:
    """The samples' answer and exact finite-difference ratios value / limit (motion_excess)."""
    solver, lim = model.solver, model.limits
    answer = solver.query().batch(heads)
    gamma = None
    if _has_gamma_limits(lim):
        gamma = planning_angles_from_joints(answer.joints)
    over_v, over_a = motion_excess(answer.joints, heads, lim, gamma)
    return answer, over_v, over_a


def _has_gamma_limits(lim: MotionLimits) -> bool:
    return bool(lim.planning_rate_max or lim.planning_accel_max)


def overshoot_spans(
    model: PathModel,
    heads: np.ndarray,
    over_v: np.ndarray,
    over_a: np.ndarray,
    *,
    margin: int,
) -> list[tuple[float, float, float]]:
    """(lo, hi, ratio) head distances around each overshooting sample, ``margin`` samples wide.

    A speed excess spans samples k and k + 1, an acceleration excess sample k.
    """
    s = np.abs(heads - model.start)
    last = heads.size - 1
    items = [(k, k + 1, r) for k, r in zip(*_over(over_v), strict=True)]
    items += [(k, k, r) for k, r in zip(*_over(over_a), strict=True)]
    return [
        (float(s[max(lo_k - margin, 0)]), float(s[min(hi_k + margin, last)]), float(ratio))
        for lo_k, hi_k, ratio in items
    ]


def _tighten(
    model: PathModel,
    heads: np.ndarray,
    over_v: np.ndarray,
    over_a: np.ndarray,
    cap: np.ndarray,
    alpha: np.ndarray,
) -> None:
    """Lower the profile around every overshooting sample (in place)."""
    for lo, hi, ratio in overshoot_spans(model, heads, over_v, over_a, margin=2):
        f = REPAIR_SHRINK / ratio
        nodes = slice(np.searchsorted(model.s, lo, "left"), np.searchsorted(model.s, hi, "right"))
        cap[nodes] *= f * f
        segs = slice(max(nodes.start - 1, 0), nodes.stop)
        alpha[segs] *= f


def _over(ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = np.flatnonzero(ratio > 1.0)
    return k, ratio[k]


__all__ = [
    "KINK_SHARE",
    "Channel",
    "PathModel",
    "optimal_heads",
    "overshoot_spans",
    "sample_excess",
    "to_heads",
]
