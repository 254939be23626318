"""R-SCP: motion smoothing restriction (Algorithm 3) and restricted SCP following (Algorithm 1).

SCP (Algorithm 2) gives the joint points J(L_H) for any head sliding length;
R-SCP chooses *when* the head is where: it time-scales a head sliding
sequence so that every joint point's speed stays within v_max and its
acceleration within a_max (and, when asked, the planning-angle rates within
theirs), as checked on the control samples themselves
(:func:`scdm._trajectory.finite_differences`), while keeping the motion as
short as it can: it slows down only where the body needs it and restores
the speed after.

Two methods:

``optimal`` (default)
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
    ``k_max`` times (the loop of Algorithm 1). Where the solver's joint
    points *jump* (a :class:`~scdm._trajectory.Step`, where a joint leaves
    the drum after a padded unit), the profile comes to a near stop and
    crosses the jump in one cycle, the least it can cost; a jump larger than
    a_max T^2 breaks the limit at any speed and is reported as a ``step``.

``paper``
    Algorithms 1 and 3 as printed, on the per-cycle rate sequence of the
    joint motion: the forward pass differentiates (d = 1 speed, d = 2
    acceleration) and restricts each over-limit interval with Algorithm 3
    (stretched over more control periods so that its integral is kept); the
    backward pass checks the limits on the reversed sequence, restricts and
    integrates back; RevCalc maps the result back to head sliding lengths.
    Where the exact check still fails, the limit of that stretch is lowered
    (the per-control-point limits {C_i}) and the loop repeats, up to k_max.
    The derivatives of the planning angles it needs come from Eq. (21).

Why ``optimal`` is the default: on the 21 scenes of ``scdm bench table1``
it leaves no speed or acceleration violation and its motion time is within
12% of toppra's lower bound on the time-optimal one (5% on average). The
paper's scheme leaves violations on 15 of the 21 (223 runs of samples) and
takes up to 9 times the optimal time (1.1 times in the median): Algorithm 3
acts only where a limit is already broken and spreads the excess forward in
time, so it slows down for a kink too late or too much, and a rate sequence
does not see the direction changes at kinks at all (only the exact check
and the lowered {C_i} catch them).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np

from scdm._errors import Problem, ScdmError
from scdm._planning_angle import (
    auxiliary_angle,
    planning_angle_jet,
    planning_angles_from_joints,
)
from scdm._scene import Scene
from scdm._scp import Answer
from scdm._sequences import HeadSequence, head_sequence
from scdm._sliding_control_points import SlidingControlPoints
from scdm._trajectory import (
    LIMIT_RTOL,
    STEP_EPS,
    MotionLimits,
    Step,
    Trajectory,
    breakpoints,
    evaluate,
    find_steps,
    motion_excess,
    step_cycles,
    step_floors,
)

Method = Literal["optimal", "paper"]

KINK_SHARE = 0.85
"""rho: share of a_max a kink may take; the smooth acceleration around it gets the rest."""
V_MARGIN = 1e-3
"""The profile plans for (1 - V_MARGIN) v_max (the grid model is not the samples)."""
A_MARGIN = 0.02
"""The profile plans for (1 - A_MARGIN) a_max."""
GRID_STEP = 0.5
"""Grid spacing in s as a share of v_max T (the head's travel per cycle at full speed)."""
MIN_LOCAL_CAP = 1e-3
"""Paper method: a local limit is never lowered below this share of the full one."""
PAPER_GROWTH = 20
"""Paper method: stop lowering limits once the motion has this many times the request's cycles."""
TINY_MOTION = 1e-9
"""Motions shorter than this share of L take one control period (nothing measurable moves)."""
REPAIR_SHRINK = 0.97
"""A repaired stretch is planned this much below the value that would just hold the limit."""


# ============================================================================ public entry


def plan(
    scene: Scene | SlidingControlPoints,
    *,
    start: float | None = None,
    stop: float | None = None,
    limits: MotionLimits | None = None,
    method: Method = "optimal",
    k_max: int = 10,
) -> Trajectory:
    """Plan the motion from head sliding length ``start`` to ``stop`` with R-SCP.

    Args:
        scene: a scene (its solver and ``limits`` are used) or a solver.
        start: first head sliding length (mm); None for 0.
        stop: last head sliding length (mm); None for the path's end.
        limits: the limits; default the scene's (required with a bare solver).
        method: ``optimal`` (default) or ``paper`` (see the module docstring).
        k_max: iterations of Algorithm 1's limit-check loop.

    Raises:
        ScdmError: unusable input (a length off the path, bad limits).
    """
    solver, limits = _solver_and_limits(scene, limits)
    first = 0.0 if start is None else start
    last = solver.path_length if stop is None else stop
    speed = limits.head_speed or limits.v_max
    request = head_sequence(
        start=first, stop=last, speed=speed, period=limits.period, path_length=solver.path_length
    )
    return rscp(solver, request, limits=limits, method=method, k_max=k_max)


def rscp(
    solver: SlidingControlPoints,
    sequence: HeadSequence,
    *,
    limits: MotionLimits,
    method: Method = "optimal",
    k_max: int = 10,
) -> Trajectory:
    """Algorithm 1: time-scale a head sliding sequence into a motion that holds the limits.

    The sequence gives the motion request: its first and last lengths and its
    commanded head speed (the head never slides faster, unless
    ``limits.head_speed`` says otherwise).

    Returns:
        The :class:`~scdm._trajectory.Trajectory`, starting at rest at the
        sequence's first length and ending at rest exactly at its last; its
        ``issues`` list every limit it breaks (none of the time-scaling
        kind for ``optimal`` unless k_max ran out).
    """
    if method not in ("optimal", "paper"):
        raise ScdmError(Problem("method", f"must be 'optimal' or 'paper', got {method!r}"))
    if not (isinstance(k_max, int) and k_max >= 1):
        raise ScdmError(Problem("k_max", f"must be a positive integer, got {k_max!r}"))
    if sequence.period != limits.period:
        limits = dataclasses.replace(limits, period=sequence.period)
    if limits.head_speed is None:
        limits = dataclasses.replace(limits, head_speed=sequence.speed)
    start, stop = sequence.start, sequence.stop
    if start == stop:
        return evaluate(solver, np.array([start]), limits=limits, method=method)
    if abs(stop - start) <= TINY_MOTION * solver.link_length:
        return evaluate(solver, np.array([start, stop]), limits=limits, method=method)
    model = PathModel(solver, start=start, stop=stop, limits=limits)
    if method == "optimal":
        heads, answer = _optimal(model, k_max=k_max)
    else:
        heads, answer = _paper(model, sequence, k_max=k_max)
    return evaluate(solver, heads, limits=limits, method=method, answer=answer)


def _solver_and_limits(
    scene: Scene | SlidingControlPoints, limits: MotionLimits | None
) -> tuple[SlidingControlPoints, MotionLimits]:
    if isinstance(scene, SlidingControlPoints):
        if limits is None:
            raise ScdmError(Problem("limits", "are required when planning from a bare solver"))
        return scene, limits
    solver = SlidingControlPoints.from_scene(scene)
    return solver, MotionLimits.from_scene(scene) if limits is None else limits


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
    can slow down for a kink and speed up right after it. A step of the
    joint points is bracketed by two nodes at its one-sided limits.

    Attributes:
        s: (G,) grid nodes; h: (G,) their head sliding lengths.
        breaks: nodes where slope changes count as kinks (not curvature).
        steps: the steps of the joint points within the motion.
        step_nodes: the nodes bracketing them.
        joints: (G, N + 1, 3) J(s) on the grid; channels: the limited quantities.
    """

    def __init__(
        self, solver: SlidingControlPoints, *, start: float, stop: float, limits: MotionLimits
    ) -> None:
        self.solver, self.limits = solver, limits
        self.start, self.stop = float(start), float(stop)
        self.sign = 1.0 if stop >= start else -1.0
        self.length = abs(self.stop - self.start)
        eps = STEP_EPS * solver.link_length
        step = min(GRID_STEP * limits.v_max * limits.period, solver.link_length / 16.0)
        uniform = np.linspace(0.0, self.length, max(8, math.ceil(self.length / step)) + 1)
        if self.length < 1e3 * eps:  # too short to resolve breakpoints: a plain grid
            self.steps, nodes, ends = [], np.zeros(0), np.zeros(0)
        else:
            self.steps, nodes, ends = self._breakpoint_nodes(eps)
        self.s = _refined_grid(uniform, nodes, eps, step)
        self.breaks = _kink_nodes(self.s, nodes, step)
        self.step_nodes = np.searchsorted(self.s, ends)
        self.h = self.start + self.sign * self.s
        self.h[-1] = self.stop
        self.ds = np.diff(self.s)
        self.joints = solver.follow(self.h)
        self.channels = self._channels()

    def _breakpoint_nodes(self, eps: float) -> tuple[list[Step], np.ndarray, np.ndarray]:
        """The steps, the breakpoint nodes (in s, sorted) and the nodes bracketing steps."""
        lo, hi = min(self.start, self.stop), max(self.start, self.stop)
        points = breakpoints(self.solver, lo, hi)
        steps = find_steps(self.solver, points)
        at_step = np.isin(points, [st.head_length for st in steps])
        pairs = np.abs(points[at_step] - self.start)
        plain = np.sort(np.abs(points[~at_step] - self.start))
        if plain.size:
            # Keep breakpoints apart, however close (a joint leaving the drum 1e-9 L
            # before a window ends is a kink of its own): only drop duplicates, and
            # those inside a step's segment.
            keep = np.concatenate([[True], np.diff(plain) > 1e-12 * self.solver.link_length])
            if pairs.size:
                keep &= np.abs(plain[:, None] - pairs[None, :]).min(axis=1) > 2.0 * eps
            plain = plain[keep]
        # A step is crossed on a segment of 2 eps between its one-sided limits.
        ends = np.concatenate([pairs - eps, pairs + eps])
        ends = np.sort(ends[(ends > 0.0) & (ends < self.length)])
        nodes = np.sort(np.concatenate([plain[(plain > 0.0) & (plain < self.length)], ends]))
        return steps, nodes, ends

    def unfixable(self, heads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cycles (K,) and samples (K + 1,) where a step of the joint points breaks a limit anyway.

        The repair leaves these alone (no slower motion helps) and the
        trajectory reports them as ``step`` issues.
        """
        cycles = np.zeros(heads.size - 1, bool)
        samples = np.zeros(heads.size, bool)
        for st, k in zip(self.steps, step_cycles(self.steps, heads), strict=True):
            if k < 0:
                continue
            fv, fa = step_floors(st, self.limits)
            cycles[k] |= fv >= 1.0
            samples[k : k + 2] |= fa >= 1.0
        return cycles, samples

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
        kink[self.step_nodes] = 0.0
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
        # A step (a jump of the joint points) is crossed in one cycle, whatever its size:
        # the samples see the jump once, so crawling across it would only cost time.
        if self.step_nodes.size:
            width = 2.0 * STEP_EPS * self.solver.link_length
            cap[self.step_nodes] = (width / lim.period) ** 2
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
    # x is below that, it is the cap (a crawl over a step) rounded away; restore it.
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
    # A segment with no speed at either end is a step of the body (its speed cap is
    # zero): it is crossed in one control period, as the step issues report.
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


def _optimal(model: PathModel, *, k_max: int) -> tuple[np.ndarray, Answer]:
    """Head lengths of the near-time-optimal profile, repaired until the samples hold."""
    cap, alpha = model.bounds()
    for _ in range(k_max):
        x = _forward_backward(cap, alpha, model.ds)
        heads = _to_heads(model, _sample(model.s, x, model.limits.period))
        answer, over_v, over_a = _excess(model, heads)
        if over_v.max(initial=0.0) <= 1.0 and over_a.max(initial=0.0) <= 1.0:
            break
        _tighten(model, heads, over_v, over_a, cap, alpha)
    return heads, answer


def _to_heads(model: PathModel, s: np.ndarray) -> np.ndarray:
    heads = model.start + model.sign * s
    heads[0], heads[-1] = model.start, model.stop
    return heads


def _excess(model: PathModel, heads: np.ndarray) -> tuple[Answer, np.ndarray, np.ndarray]:
    """The samples' answer and exact finite-difference ratios value / limit (motion_excess).

    Ratios a step of the joint points forces over 1 anyway are set to 0:
    they are reported, not repaired.
    """
    solver, lim = model.solver, model.limits
    answer = solver.query().batch(heads)
    gamma = None
    if _has_gamma_limits(lim):
        gamma = planning_angles_from_joints(answer.joints)
    over_v, over_a = motion_excess(answer.joints, heads, lim, gamma)
    if model.steps:
        cycles, samples = model.unfixable(heads)
        over_v[cycles], over_a[samples] = 0.0, 0.0
    return answer, over_v, over_a


def _has_gamma_limits(lim: MotionLimits) -> bool:
    return bool(lim.planning_rate_max or lim.planning_accel_max)


def _overshoot_spans(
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
        (s[max(lo_k - margin, 0)], s[min(hi_k + margin, last)], ratio)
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
    for lo, hi, ratio in _overshoot_spans(model, heads, over_v, over_a, margin=2):
        f = REPAIR_SHRINK / ratio
        nodes = slice(np.searchsorted(model.s, lo, "left"), np.searchsorted(model.s, hi, "right"))
        cap[nodes] *= f * f
        segs = slice(max(nodes.start - 1, 0), nodes.stop)
        alpha[segs] *= f


def _over(ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = np.flatnonzero(ratio > 1.0)
    return k, ratio[k]


# ============================================================================ paper method


def motion_restriction(
    values: np.ndarray,
    limit: float | np.ndarray,
    *,
    period: float,
    k_max: int = 10,
    tol: float = 0.01,
) -> np.ndarray:
    """Algorithm 3: stretch every over-limit interval of a per-cycle sequence, keeping its integral.

    The over-limit samples (|y| > C_d) are split into intervals of
    consecutive indices (lines 1-2). Each interval, with integral
    S = T * sum(y) (line 7), is replaced by N cycles at the constant value
    C'' = S / (N T), N = ceil(|S| / (C' T)) (line 8); the threshold C' is
    refined to C'' and the interval regrown over the samples above it until
    C'' settles to ``tol`` of the limit (lines 9-12). The result is the
    sequence with each interval replaced (lines 14-15): longer, every value
    within its limit, and every interval's integral kept exactly.

    Two readings differ from the listing: line 7's trapz over per-cycle
    values is the plain sum (the rule that keeps the integral of a rate
    sequence), and N is rounded *up*, because rounding down would either
    break the limit or, with line 8's min, lose part of the integral.

    Args:
        values: (K,) per-cycle values (a rate: speed, acceleration, ...).
        limit: C_d, a scalar or one limit per value (the per-control-point
            limits {C_i}; infinite where a value is not limited). Intervals
            are also split where the limit changes, so each holds its own.
        period: T (s).
        k_max: refinements of the threshold per interval.
        tol: relative tolerance on the threshold.
    """
    y = np.asarray(values, dtype=float)
    lim = np.broadcast_to(np.asarray(limit, dtype=float), y.shape)
    over = np.abs(y) > lim * (1.0 + LIMIT_RTOL)
    if not over.any():
        return y.copy()
    pieces: list[np.ndarray] = []
    done = 0
    for first, last in _intervals(over, lim):
        if first < done:  # swallowed by the previous interval's regrowth
            continue
        first, last, fill = _restrict_interval(y, lim, first, last, done, period, k_max, tol)
        pieces += [y[done:first], fill]
        done = last + 1
    pieces.append(y[done:])
    return np.concatenate(pieces)


def _restrict_interval(
    y: np.ndarray,
    lim: np.ndarray,
    first: int,
    last: int,
    floor: int,
    period: float,
    k_max: int,
    tol: float,
) -> tuple[int, int, np.ndarray]:
    """Lines 5-13 of Algorithm 3 for one interval: its new bounds and replacement values."""
    limit = float(lim[first])
    threshold = limit
    fill = y[first : last + 1]
    for _ in range(k_max):
        total = float(y[first : last + 1].sum()) * period
        count = max(1, math.ceil(abs(total) / (threshold * period) - 1e-9))
        level = min(abs(total) / (count * period), limit)
        fill = np.full(count, math.copysign(level, total) if total else 0.0)
        if abs(level - threshold) < tol * limit:
            break
        threshold = level
        # Line 12: regrow over the neighbours above the new threshold (same limit only).
        while first - 1 >= floor and lim[first - 1] == limit and abs(y[first - 1]) > threshold:
            first -= 1
        while last + 1 < y.size and lim[last + 1] == limit and abs(y[last + 1]) > threshold:
            last += 1
    return first, last, fill


def _intervals(mask: np.ndarray, lim: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) of every run of True in ``mask`` with one value of ``lim``."""
    idx = np.flatnonzero(mask)
    if not idx.size:
        return []
    breaks = np.flatnonzero((np.diff(idx) != 1) | (lim[idx[1:]] != lim[idx[:-1]]))
    firsts = np.concatenate([[idx[0]], idx[breaks + 1]])
    lasts = np.concatenate([idx[breaks], [idx[-1]]])
    return list(zip(firsts.tolist(), lasts.tolist(), strict=True))


class _PaperModel:
    """The restricted quantity q(s) of the paper method and its inverse (RevCalc).

    q is the motion measured in "seconds at the limit": dq/ds = max over
    every limited quantity of |dY/ds| / v_limit, so a rate dq/dt <= 1 holds
    every speed limit, and d2q/dt2 <= a_q = min(a_limit / v_limit) bounds
    the tangential accelerations. Planning-angle derivatives come from
    Eq. (21) where it applies (every joint of the triple off the drum),
    and from the joint points elsewhere.
    """

    def __init__(self, model: PathModel) -> None:
        self.model = model
        gain = np.zeros(model.ds.size)
        a_q = math.inf
        for ch in model.channels:
            slope = _gamma_slopes(model, ch.slope) if ch.name == "gamma" else ch.slope
            gain = np.maximum(gain, slope.max(axis=1) / ch.v_limit)
            if ch.a_limit is not None and math.isfinite(ch.v_limit):
                a_q = min(a_q, ch.a_limit / ch.v_limit)
        self.q = np.concatenate([[0.0], np.cumsum(np.maximum(gain, 1e-12) * model.ds)])
        self.a_q = a_q

    def q_of_s(self, s: np.ndarray) -> np.ndarray:
        return np.interp(s, self.model.s, self.q)

    def s_of_q(self, q: np.ndarray) -> np.ndarray:
        """RevCalc: the head distance where the restricted quantity reaches q."""
        return np.interp(q, self.q, self.model.s)

    def caps(self, rate: np.ndarray, local_cap: np.ndarray, period: float) -> np.ndarray:
        """Per-cycle limit of dq/dt: the smallest local limit over the nodes each cycle crosses."""
        q = np.concatenate([[0.0], np.cumsum(rate) * period])
        g = np.searchsorted(self.model.s, self.s_of_q(np.minimum(q, self.q[-1])))
        g = np.minimum(g, local_cap.size - 1)
        return np.minimum(np.minimum.reduceat(local_cap, g[:-1]), local_cap[g[1:]])


def _gamma_slopes(model: PathModel, chord: np.ndarray) -> np.ndarray:
    """|d gamma/ds| per grid segment by Eq. (21), chord slopes where it does not apply."""
    mid = 0.5 * (model.h[:-1] + model.h[1:])
    rate = planning_angle_slopes(model.solver, mid)
    return np.where(np.isfinite(rate), np.abs(rate), chord)


def planning_angle_slopes(solver: SlidingControlPoints, head_lengths: np.ndarray) -> np.ndarray:
    """d gamma_i / d L_H for every interior joint, by Eq. (21): (T,) -> (T, N - 1), rad/mm.

    gamma_i = f(tau_i | theta_i, theta_{i+1}, phi_i) (Eq. 12) within a window,
    so d gamma_i/d L_H = f'(tau_i) d tau_i/d L_H, with f' from the exact jet
    of :func:`~scdm.planning_angle_jet` and d tau_i / d L_H from the
    tail-ward recursion (d tau_N / d L_H = 1 / L, then the derivative of
    tau_j = 1 - tau c - sqrt(1 - tau^2 (1 - c^2)) link by link). NaN where
    J_i is still wound on the drum (the triple is not on the window's lines)
    and where gamma = 0 (a straight triple: gamma has a corner there).
    """
    h = np.asarray(head_lengths, dtype=float)
    res = solver.query().batch(h)
    win = solver.windows()
    n, big_l = solver.n_links, solver.link_length
    cos = win.cos_theta[res.window]  # (T, N)
    dtau = np.empty((h.size, n + 1))
    dtau[:, n] = 1.0 / big_l
    for j in range(n - 1, -1, -1):
        t, c = res.taus[:, j + 1], cos[:, j]
        s2 = 1.0 - c * c
        root = np.sqrt(np.maximum(1.0 - t * t * s2, 1e-300))
        dtau[:, j] = (-c + t * s2 / root) * dtau[:, j + 1]
    theta = win.theta[res.window]
    phi = auxiliary_angle(win.control)[res.window]  # (T, N - 1)
    jet = planning_angle_jet(res.taus[:, : n - 1], theta[:, : n - 1], theta[:, 1:n], phi)
    with np.errstate(invalid="ignore"):
        rate = jet.d1 * dtau[:, : n - 1]
    wound = np.arange(n - 1)[None, :] < res.wound[:, None]
    # gamma = 0 (a straight triple) is a corner of gamma(tau): no derivative there.
    return np.where(wound | ~np.isfinite(rate), np.nan, rate)


def _paper(model: PathModel, sequence: HeadSequence, *, k_max: int) -> tuple[np.ndarray, Answer]:
    """Algorithm 1 with Algorithm 3 on the rate of the restricted quantity q (see module doc)."""
    pm = _PaperModel(model)
    period = model.limits.period
    s_req = np.abs(sequence.head_lengths - model.start)
    request = np.diff(pm.q_of_s(s_req)) / period  # DiffPlanAngle, d = 1, of the request
    local_cap = np.ones(model.s.size)  # the per-control-point limits {C_i}, on the grid
    best: tuple[int, int, np.ndarray, Answer] | None = None
    for _ in range(k_max):
        y = _paper_pass(request, pm, local_cap, period)
        q = _integrate_to(y, float(pm.q[-1]), period)  # IntPlanAngle, d = 1
        heads = _to_heads(model, pm.s_of_q(q))  # RevCalcPlanAngle
        answer, over_v, over_a = _excess(model, heads)
        bad = int((over_v > 1.0).sum() + (over_a > 1.0).sum())
        if best is None or (bad, heads.size) < best[:2]:
            best = (bad, heads.size, heads, answer)
        # Stop when the limits hold, or when lowering the limits only stretches the motion.
        if bad == 0 or heads.size > PAPER_GROWTH * max(request.size, 16):
            break
        _lower_caps(model, heads, over_v, over_a, local_cap)
    assert best is not None
    return best[2], best[3]


def _paper_pass(
    rate: np.ndarray, pm: _PaperModel, local_cap: np.ndarray, period: float
) -> np.ndarray:
    """One forward and backward pass of Algorithm 1 (lines 3-14) on a rate sequence.

    Forward: restrict the speed (d = 1), differentiate and restrict the
    acceleration (d = 2: rises are spread forward in time). Backward, on the
    reversed sequence: check the acceleration (drops spread backward), then
    the speed, restrict what is over, and integrate.
    """
    a_q = pm.a_q
    y = motion_restriction(rate, pm.caps(rate, local_cap, period), period=period)
    y = _restrict_rises(y, a_q, period)
    y = _restrict_rises(y[::-1], a_q, period)[::-1]
    caps = pm.caps(y, local_cap, period)
    if (y > caps * (1.0 + LIMIT_RTOL)).any():  # CheckLimits, d = 1
        y = motion_restriction(y, caps, period=period)
        y = _restrict_rises(y[::-1], a_q, period)[::-1]
        y = _restrict_rises(y, a_q, period)
    return y


def _restrict_rises(y: np.ndarray, a_max: float, period: float) -> np.ndarray:
    """d = 2: Algorithm 3 on the rises of a rate sequence that starts from rest, integrated back.

    acc_k = (y_k - y_{k-1}) / T with y_{-1} = 0; every over-limit rise is
    stretched over more cycles at most a_max (its integral, the rise, is
    kept); drops are not limited here (the reversed pass sees them as rises).
    """
    acc = np.diff(np.concatenate([[0.0], y])) / period
    limit = np.where(acc > 0.0, a_max, np.inf)
    acc = motion_restriction(acc, limit, period=period)
    return np.maximum(np.cumsum(acc) * period, 0.0)


def _integrate_to(y: np.ndarray, total: float, period: float) -> np.ndarray:
    """Cumulative q of a rate sequence, made to end exactly at ``total``.

    Ramps cover less than the cruise they replace; the shortfall is made up
    by repeating the fastest cycle, and the whole sequence is then scaled
    down (never up) to end at ``total``, which only lowers every rate.
    """
    covered = float(y.sum()) * period
    if covered < total:
        k = int(np.argmax(y))
        extra = math.ceil((total - covered) / (y[k] * period))
        y = np.concatenate([y[:k], np.full(extra, y[k]), y[k:]])
        covered = float(y.sum()) * period
    q = np.concatenate([[0.0], np.cumsum(y * (total / covered)) * period])
    q[-1] = total
    return np.minimum(q, total)


def _lower_caps(
    model: PathModel,
    heads: np.ndarray,
    over_v: np.ndarray,
    over_a: np.ndarray,
    local_cap: np.ndarray,
) -> None:
    """Lower the local limit of dq/dt where the exact check failed (the limits {C_i})."""
    for lo, hi, ratio in _overshoot_spans(model, heads, over_v, over_a, margin=1):
        nodes = slice(np.searchsorted(model.s, lo, "left"), np.searchsorted(model.s, hi, "right"))
        local_cap[nodes] = np.maximum(local_cap[nodes] * (REPAIR_SHRINK / ratio), MIN_LOCAL_CAP)


__all__ = ["KINK_SHARE", "Method", "PathModel", "motion_restriction", "plan", "rscp"]
