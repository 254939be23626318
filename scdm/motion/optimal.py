"""Time-optimal scaling of a head sliding motion (R-SCP's default ``optimal`` method).

J(s) is known along the whole motion (s = head distance travelled), so
every limited quantity Y (joint points, the head, planning angles, cable
lengths, the drum angle) has velocity Y'(s) sdot and acceleration
Y'(s) sddot + Y''(s) sdot^2. The phase-plane model on x = sdot^2 over a
fine grid of s -- caps at the nodes, bounds on sddot on the segments, the
kinks where J'(s) jumps (a window boundary, a joint leaving the drum) --
and its closed-form forward-backward passes are shared with the online
follower: :mod:`scdm.motion.timescaling`. Offline, the profile may use
separate bounds for speeding up and for slowing down (the follower uses
the smaller of the two both ways), so it is never slower than the
follower's for the same move.

The profile is then sampled at the control period, and the samples are
checked by finite differences (:func:`scdm.motion.limits.motion_excess`,
the controllers' own check for the cables and the drum); where a sample
overshoots (the grid model is a model), the profile is lowered locally and
the pass repeated, up to ``k_max`` times (the loop of Algorithm 1). J(s)
is continuous everywhere (joints leave a drum through the exit hand-over
of :mod:`scdm.scp.handover`), so every speed and acceleration limit can be
held.

The path model here (:class:`PathModel`) is shared with the paper's method
(:mod:`scdm.motion.paper`).
"""

from __future__ import annotations

import math

import numpy as np

from scdm.errors import InputError, Problem
from scdm.model.planning_angle import (
    planning_angles_from_joints,
)
from scdm.motion.limits import actuator_positions, breakpoints, motion_excess
from scdm.motion.timescaling import (
    Channel,
    TimeScaling,
    forward_backward,
    grid,
    grid_step,
    path_channels,
    profile_duration,
)
from scdm.motion.trajectory import MotionLimits, staggered_cables
from scdm.scene.bounds import plan_grid_problems, planned_samples_problems
from scdm.scp.solver import SlidingControlPoints
from scdm.scp.windows import Answer
from scdm.tolerances import BREAK_EPS

MIN_LOCAL_CAP = 1e-3
"""Paper method: a local limit is never lowered below this share of the full one."""
PAPER_GROWTH = 20
"""Paper method: stop lowering limits once the motion has this many times the request's cycles."""
REPAIR_SHRINK = 0.97
"""A repaired stretch is planned this much below the value that would just hold the limit."""


# ============================================================================ the path model


class PathModel:
    """The motion's path J(s) on a grid of head distance s, with everything the passes need.

    s runs from 0 to S = |stop - start|, L_H = start + sign * s. The grid is
    the shared one (:func:`scdm.motion.timescaling.grid`, the online
    follower's grid of the same span): uniform at multiples of
    :data:`scdm.motion.timescaling.GRID_STEP` of v_max T in L_H, plus every breakpoint in between
    (window boundaries, joints leaving the drum), refined around them, so
    that each segment lies where J(s) is smooth.

    Attributes:
        s: (G,) grid nodes; h: (G,) their head sliding lengths.
        breaks: indices of the nodes where slope changes count as kinks.
        joints: (G, N + 1, 3) J(s) on the grid; channels: the limited quantities.
        scaling: the shared time-scaling model on this grid.
    """

    def __init__(
        self, solver: SlidingControlPoints, *, start: float, stop: float, limits: MotionLimits
    ) -> None:
        self.solver, self.limits = solver, limits
        self.start, self.stop = float(start), float(stop)
        self.sign = 1.0 if stop >= start else -1.0
        self.length = abs(self.stop - self.start)
        lo, hi = min(self.start, self.stop), max(self.start, self.stop)
        eps = BREAK_EPS * solver.link_length
        step = grid_step(limits, solver.link_length)
        if self.length < 1e3 * eps:
            # Too short a motion to resolve breakpoints gets a plain grid.
            nodes = np.zeros(0)
            heads = np.linspace(lo, hi, 9)
        else:
            nodes = self._breakpoint_nodes(lo, hi)
            # At least 8 segments, however short the motion.
            heads = grid(lo, hi, step=min(step, self.length / 8.0), breaks=nodes, eps=eps)
        if self.sign < 0:
            heads = heads[::-1]
        self.h = heads
        self.h[0], self.h[-1] = self.start, self.stop
        self.s = np.abs(self.h - self.start)
        self.s[-1] = self.length
        self.breaks = np.flatnonzero(np.isin(self.h, nodes))
        self.ds = np.diff(self.s)
        # Bounded work (scdm.scene.bounds): the model keeps every joint point on the grid.
        problems = plan_grid_problems(
            self.h.size,
            n_links=solver.n_links,
            length=self.length,
            staggered=staggered_cables(limits),
        )
        if problems:
            raise InputError(problems)
        # The channels' joints are J(s) on the grid (path_channels raises the solver's own
        # error where no configuration exists); the model keeps one copy of them.
        self.channels = path_channels(solver, self.h, limits, s=self.s)
        self.scaling = TimeScaling(self.s, self.breaks, self.channels, limits)

    @property
    def joints(self) -> np.ndarray:
        """(G, N + 1, 3) J(s) on the grid (the ``joints`` channel)."""
        return self.channels[0].values

    def _breakpoint_nodes(self, lo: float, hi: float) -> np.ndarray:
        """The breakpoints within the motion as head lengths, sorted, duplicates dropped.

        Breakpoints are kept apart however close (a joint leaving the drum
        1e-9 L before a window ends is a kink of its own).
        """
        nodes = breakpoints(self.solver, lo, hi)
        if nodes.size:
            keep = np.concatenate([[True], np.diff(nodes) > 1e-12 * self.solver.link_length])
            nodes = nodes[keep]
        return nodes

    def planning_angles(self) -> np.ndarray:
        """(G, N - 1) planning angles on the grid, from the joint points (Eq. 14)."""
        return planning_angles_from_joints(self.joints)

    def channel_slopes(self) -> list[tuple[Channel, np.ndarray]]:
        """Every channel with |dY/ds| (G - 1, C) on every grid segment (chord slopes)."""
        out = []
        for ch in self.channels:
            m = np.diff(ch.values, axis=0) / self.ds[:, None, None]
            out.append((ch, np.sqrt(np.einsum("gcd,gcd->gc", m, m))))
        return out


# ============================================================================ optimal method


def _sample(s: np.ndarray, x: np.ndarray, period: float, *, fewer: int = 0) -> np.ndarray:
    """Head distances at every control period along the profile x(s), ending exactly at s[-1].

    Each segment is crossed at constant sddot, so its duration is
    2 ds / (sdot_g + sdot_{g+1}) and positions within it follow
    s_g + sdot_g tau + sddot tau^2 / 2. The profile's duration is stretched
    to a whole number of periods (which only lowers speed and acceleration);
    ``fewer`` periods less squeezes it instead (then the samples must be checked).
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
    count = max(1, math.ceil(total / period - 1e-9) - fewer)
    tau = np.arange(1, count) * (total / count)
    g = np.clip(np.searchsorted(t, tau, side="right") - 1, 0, s.size - 2)
    local = tau - t[g]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.nan_to_num((x[g + 1] - x[g]) / (2.0 * ds[g]))
    pos = np.clip(s[g] + v[g] * local + 0.5 * u * local * local, s[g], s[g + 1])
    return np.concatenate([[0.0], pos, [s[-1]]])


def optimal_heads(model: PathModel, *, k_max: int) -> tuple[np.ndarray, Answer]:
    """Head lengths of the near-time-optimal profile, repaired until the samples hold.

    The profile is the shared model's fastest (:meth:`TimeScaling.fastest`,
    with separate bounds for speeding up and slowing down); where a sample
    overshoots anyway, the profile is lowered there and the passes repeated
    with the round's own bounds (a lower profile holds them).
    """
    x, bounds = model.scaling.fastest()
    cap = bounds.cap.copy()
    cap[[0, -1]] = 0.0
    up, down = bounds.speed_up.copy(), bounds.slow_down.copy()
    for iteration in range(1, k_max + 1):
        if iteration > 1:
            x = forward_backward(cap, up, down, model.ds)
        x[[0, -1]] = 0.0
        _check_samples(model, profile_duration(model.s, x))
        heads = to_heads(model, _sample(model.s, x, model.limits.period))
        answer, over_v, over_a = sample_excess(model, heads)
        held = over_v.max(initial=0.0) <= 1.0 and over_a.max(initial=0.0) <= 1.0
        if held:
            return _one_period_less(model, x, heads, answer)
        if iteration == k_max:
            return heads, answer
        _tighten(model, heads, over_v, over_a, cap, up, down)
    raise InputError(Problem("k_max", f"must be a positive integer, got {k_max!r}"))


def _check_samples(model: PathModel, duration: float) -> None:
    """Refuse a profile of more samples than a plan may have, before it is sampled.

    Raises:
        InputError: located at ``limits`` (:func:`scdm.scene.bounds.planned_samples_problems`).
    """
    samples = duration / model.limits.period
    problems = planned_samples_problems(
        samples,
        n_links=model.solver.n_links,
        duration=duration,
        staggered=staggered_cables(model.limits),
    )
    if problems:
        raise InputError(problems)


def _one_period_less(
    model: PathModel, x: np.ndarray, heads: np.ndarray, answer: Answer
) -> tuple[np.ndarray, Answer]:
    """The profile squeezed into one period less where its samples still hold every limit.

    Rounding the profile up to whole periods costs up to one period; the
    planning margins (V_MARGIN, A_MARGIN) often leave room to round down
    instead, as the online follower, which lands on its target within a
    period, does. One check of the samples decides.
    """
    if heads.size < 3:
        return heads, answer
    squeezed = to_heads(model, _sample(model.s, x, model.limits.period, fewer=1))
    if squeezed.size >= heads.size:
        return heads, answer
    other, over_v, over_a = sample_excess(model, squeezed)
    if over_v.max(initial=0.0) <= 1.0 and over_a.max(initial=0.0) <= 1.0:
        return squeezed, other
    return heads, answer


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
    positions = None if lim.actuators is None else actuator_positions(solver, answer, lim.actuators)
    over_v, over_a = motion_excess(answer.joints, heads, lim, gamma, positions)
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
    up: np.ndarray,
    down: np.ndarray,
) -> None:
    """Lower the profile around every overshooting sample (in place)."""
    for lo, hi, ratio in overshoot_spans(model, heads, over_v, over_a, margin=2):
        f = REPAIR_SHRINK / ratio
        nodes = slice(np.searchsorted(model.s, lo, "left"), np.searchsorted(model.s, hi, "right"))
        cap[nodes] *= f * f
        segs = slice(max(nodes.start - 1, 0), nodes.stop)
        up[segs] *= f
        down[segs] *= f


def _over(ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = np.flatnonzero(ratio > 1.0)
    return k, ratio[k]


__all__ = [
    "PathModel",
    "optimal_heads",
    "overshoot_spans",
    "sample_excess",
    "to_heads",
]
