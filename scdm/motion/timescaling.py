"""Phase-plane time scaling shared by the offline planner and the online follower.

Both :mod:`scdm.motion.optimal` (R-SCP's ``optimal`` method) and
:mod:`scdm.motion.online` (teleoperation) turn limits on the body into limits
of a 1-D motion of the head: with s the head distance (or the head sliding
length) and every limited quantity Y(s) known along the path, its velocity
is Y'(s) sdot and its acceleration Y'(s) sddot + Y''(s) sdot^2. On a grid of
s this module builds, once:

- the *channels* (:class:`Channel`): the limited quantities sampled on the
  grid -- joint points (v_max, a_max), the head (its commanded speed), the
  planning angles (their rates), and, when the limits carry the robot's
  actuators (:attr:`MotionLimits.actuators`), every cable length (the cable
  drives' speed and acceleration) and the drum angle (the drum's);
- *caps* on x = sdot^2 at the nodes: speed (x <= (v / |Y'|)^2), kinks (where
  Y' jumps, at a window boundary or a joint's release from the drum, the
  samples straddling it see |Delta Y'| sdot / T and the bend beside it
  |Y''| sdot^2: the kink takes rho = :data:`KINK_SHARE` of the limit, or
  more where cruising through it is faster, :func:`crossing_speed`) and
  curvature (x <= a / |Y''|, else not even cruising holds);
- *bounds* on sddot per segment, one for speeding up and one for slowing
  down (:class:`Bounds`): the exact constraint |Y' u + Y'' x| <= a for every
  x the profile may take on the segment (up to the larger cap of its nodes),
  a pair of linear constraints on u for a scalar channel (cables, the drum,
  planning angles) and a quadratic one for a 3-D joint point, solved in
  closed form (:func:`_speed_up_bound`);
- the fastest profile under those (:func:`forward_backward`): a backward pass
  (braking curves) and a forward pass, each a running minimum in closed form.

The bounds depend on how fast the profile may go on a segment (the
curvature term Y'' x); :func:`time_scaling` therefore starts from caps that
leave half the budget to the curvature term, and tightens the curvature
term to the profile actually planned (times a shrinking growth factor), a
few vectorised rounds, keeping the fastest consistent round: every round's
bounds hold for every x up to its own caps, so every round is safe.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.model.planning_angle import planning_angles_from_joints
from scdm.motion.limits import actuator_positions
from scdm.motion.trajectory import MotionLimits
from scdm.scp.solver import SlidingControlPoints
from scdm.scp.windows import Answer
from scdm.tolerances import A_MARGIN, V_MARGIN

UNBOUNDED_RATE = 1e12
"""An sddot bound (mm/s^2) standing for none: far beyond any limit, small enough that its
running sums over a path stay finite."""
KINK_SHARE = 0.85
"""rho: a kink may always take this share of a channel's acceleration limit (more when the
path beside it is straight enough to cruise through it faster, :func:`crossing_speed`)."""
GRID_STEP = 0.5
"""Grid spacing as a share of v_max T (the head's travel per cycle at full speed)."""
REFINE_LEVELS = 8
"""Nodes at step / 2, step / 4, ... on both sides of each breakpoint, so the profile can slow
down right at a kink and speed up right after it (x is linear in s between nodes)."""
REACH = 1.25
"""Kink zones reach this many cycles of travel either side of a kink: a sample's second
difference sees a kink only between its two neighbours, one cycle either side (and a margin
for the speed changing meanwhile)."""
CURVE_SHARE = 0.5
"""First round: the curvature term may take this share of the acceleration budget."""
GROWTH = (1.5, 1.1)
"""Later rounds: the curvature term is bounded for x up to this factor times the previous
round's profile (so the bound follows the profile, ever more tightly)."""
CURVE_LIMIT = 0.999
"""Caps never exceed this share of a / |Y''| (where a profile could no longer even cruise)."""


# ============================================================================ the grid


def grid_step(limits: MotionLimits, link_length: float) -> float:
    """Grid spacing (mm): half a cycle's travel at full speed, at most L / 16."""
    return min(GRID_STEP * limits.v_max * limits.period, link_length / 16.0)


def grid(lo: float, hi: float, *, step: float, breaks: np.ndarray, eps: float) -> np.ndarray:
    """Nodes from ``lo`` to ``hi``: multiples of ``step``, the breakpoints, refinements around them.

    Uniform nodes sit at multiples of ``step`` from 0, so that the grid of a
    part of the path is the whole path's grid there (plus its ends): the
    offline plan and the online follower then see the same model. Nodes
    closer than ``eps`` to a breakpoint or to each other are dropped (their
    chord slopes would be unreliable).

    Args:
        lo, hi: the span (lo < hi).
        step: uniform spacing.
        breaks: breakpoints strictly inside (lo, hi), sorted.
        eps: smallest spacing kept next to a breakpoint.
    """
    first, last = math.ceil(lo / step), math.floor(hi / step)
    uniform = step * np.arange(first, last + 1, dtype=float)
    offsets = step * 0.5 ** np.arange(1, REFINE_LEVELS + 1)
    # The ends are refined too: a profile leaving rest (or coming to rest) reaches its
    # speed within a fraction of a segment when the acceleration limit is high.
    around = np.concatenate([breaks, [lo, hi]])
    refine = np.concatenate(
        [(around[:, None] - offsets).ravel(), (around[:, None] + offsets).ravel()]
    )
    extra = np.concatenate([uniform, refine])
    extra = extra[(extra > lo + eps) & (extra < hi - eps)]
    if breaks.size:
        pos = np.searchsorted(breaks, extra)
        near = np.minimum(
            np.abs(extra - breaks[np.minimum(pos, breaks.size - 1)]),
            np.abs(extra - breaks[np.maximum(pos - 1, 0)]),
        )
        extra = extra[near > eps]
    plain = np.unique(np.concatenate([[lo, hi], extra]))
    plain = plain[np.concatenate([[True], np.diff(plain) > eps])]
    if plain[-1] != hi:
        plain = np.append(plain[plain < hi - eps], hi)
    return np.unique(np.concatenate([plain, breaks]))


# ============================================================================ channels


@dataclasses.dataclass(frozen=True)
class Channel:
    """One family of limited quantities sampled on the grid.

    Attributes:
        name: ``joints``, ``head``, ``gamma``, ``cables`` or ``drum``.
        values: (G, C, D) the quantities at the nodes (D = 3 for points, 1 for scalars).
        v_limit: limit of |dY/dt| (inf: none).
        a_limit: limit of |d2Y/dt2|, or None.
    """

    name: str
    values: np.ndarray
    v_limit: float
    a_limit: float | None


def path_channels(
    solver: SlidingControlPoints,
    heads: np.ndarray,
    limits: MotionLimits,
    *,
    s: np.ndarray | None = None,
    answer: Answer | None = None,
) -> list[Channel]:
    """The limited quantities at head sliding lengths ``heads`` (the grid's nodes).

    Args:
        solver: the SCP solver.
        heads: (G,) head sliding lengths.
        limits: which limits apply (channels without a limit are left out).
        s: (G,) the grid coordinate (head distance travelled) if not ``heads``;
            the head channel is measured in it.
        answer: ``solver.query().batch(heads)`` if already computed.

    Raises:
        SolverError: no exact configuration at some node.
    """
    if answer is None:
        answer = solver.query().batch(heads)
        if not (answer.valid.all() and answer.drum_feasible.all()):
            solver.follow(heads)  # raises the solver's own, precise error
    joints = answer.joints
    out = [Channel("joints", joints, limits.v_max, limits.a_max)]
    if limits.head_speed is not None:
        head = heads if s is None else s
        out.append(Channel("head", head[:, None, None], limits.head_speed, None))
    if limits.planning_rate_max or limits.planning_accel_max:
        gamma = planning_angles_from_joints(joints)
        if gamma.shape[1]:
            out.append(
                Channel(
                    "gamma",
                    gamma[..., None],
                    limits.planning_rate_max or math.inf,
                    limits.planning_accel_max,
                )
            )
    act = limits.actuators
    if act is not None:
        positions = actuator_positions(solver, answer, act)
        out.append(
            Channel(
                "cables", positions[:, :-1, None], act.max_cable_speed, act.max_cable_acceleration
            )
        )
        if solver.drum is not None:
            out.append(
                Channel(
                    "drum", positions[:, -1:, None], act.max_drum_speed, act.max_drum_acceleration
                )
            )
    return out


# ============================================================================ bounds


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Caps on x = sdot^2 at the nodes and bounds on sddot on the segments.

    Attributes:
        cap: (G,) cap on x at every node; on a segment x stays below the
            larger of its nodes' caps (both planners keep to that).
        speed_up: (G - 1,) largest sddot >= 0 allowed on every segment (ascending s).
        slow_down: (G - 1,) largest -sddot >= 0 allowed on every segment.
    """

    cap: np.ndarray
    speed_up: np.ndarray
    slow_down: np.ndarray

    @property
    def symmetric(self) -> np.ndarray:
        """(G - 1,) a bound on |sddot| that holds either way (the online follower's)."""
        return np.minimum(self.speed_up, self.slow_down)


@dataclasses.dataclass(frozen=True)
class _Geometry:
    """Per channel: chord slopes, node curvatures and kinks on the grid (in s)."""

    slope: np.ndarray  # (G-1, C, D) chord slopes dY/ds
    curvature: np.ndarray  # (G, C, D) d2Y/ds2 at the nodes (zero at kinks)
    kink: np.ndarray  # (B, C) |jump of dY/ds| at the kink nodes (the breaks, in order)
    v_limit: float
    a_limit: float | None


def _geometry(channel: Channel, s: np.ndarray, breaks: np.ndarray) -> _Geometry:
    ds = np.diff(s)
    m = np.diff(channel.values, axis=0) / ds[:, None, None]
    half = np.ones(s.size)
    half[1:-1] = 0.5 * (ds[1:] + ds[:-1])
    # The jump of the slope at every node, in place in the curvature's array (no second
    # (G, C, D) array): zero at the ends, and at a kink its norm is kept apart (only there).
    curvature = np.zeros(channel.values.shape)
    np.subtract(m[1:], m[:-1], out=curvature[1:-1])
    kink = _norm(curvature[breaks])
    curvature /= half[:, None, None]
    curvature[breaks] = 0.0
    return _Geometry(m, curvature, kink, channel.v_limit, channel.a_limit)


class TimeScaling:
    """The grid model of one path and its fastest profiles (both planners build one).

    Args:
        s: (G,) ascending grid nodes (head distance or head length).
        breaks: indices of the nodes where the slopes may jump (kinks).
        channels: the limited quantities on the grid.
        limits: the motion limits (period, a_max for the kink zones).
    """

    def __init__(
        self, s: np.ndarray, breaks: np.ndarray, channels: list[Channel], limits: MotionLimits
    ) -> None:
        self.s, self.limits = s, limits
        self.ds = np.diff(s)
        is_break = np.zeros(s.size, bool)
        is_break[breaks] = True
        self.breaks = np.flatnonzero(is_break)
        self.geometry = [_geometry(ch, s, self.breaks) for ch in channels]
        self.hard = self._hard_caps()
        self.curve_limit = self._curvature_limit()

    # -- caps ------------------------------------------------------------------------------

    def _hard_caps(self) -> np.ndarray:
        """Speed caps at every node (both neighbouring segments) and kink caps.

        Kinks closer than two cycles' travel form a cluster whose second
        differences can add up. Its cap is the faster of two crossings: with
        rho of the limit (x <= (rho a T / sum |Delta Y'|)^2, the bend beside it
        left to the smooth part), and cruising through, where the jump and the
        bend beside it share the whole limit (:func:`crossing_speed`; on a
        straight path a kink may then take all of it). Either is checked on
        the samples by both planners, which lower the profile where one
        overshoots.
        """
        g = self.s.size
        cap = np.full(g, np.inf)
        for geo in self.geometry:
            if not math.isfinite(geo.v_limit):
                continue
            slope = _norm(geo.slope).max(axis=1)
            gain = np.zeros(g)
            gain[:-1] = slope
            gain[1:] = np.maximum(gain[1:], slope)
            with np.errstate(divide="ignore"):
                cap = np.minimum(cap, (geo.v_limit * (1.0 - V_MARGIN) / gain) ** 2)
        top = float(np.sqrt(cap[np.isfinite(cap)].max(initial=self.limits.v_max**2)))
        t = self.limits.period
        for kinks in self._clusters(2.2 * top * t):
            members = self.breaks[kinks]
            reach = REACH * t * top
            zone = (self.s >= self.s[members[0]] - reach) & (self.s <= self.s[members[-1]] + reach)
            x = math.inf
            for geo in self.geometry:
                if geo.a_limit is None:
                    continue
                jump = geo.kink[kinks].sum(axis=0)  # (C,)
                if not (jump > 0.0).any():
                    continue
                a = geo.a_limit * (1.0 - A_MARGIN)
                bend = _norm(geo.curvature[zone]).max(axis=0)  # (C,) |Y''| beside the kink
                cruising = float(crossing_speed(jump / t, bend, a)[jump > 0.0].min())
                # Where the path bends hard beside a kink, cruising through it would be slow:
                # the kink keeps KINK_SHARE and the profile slows down for the bend elsewhere.
                shared = KINK_SHARE * a * t / float(jump.max())
                speed = max(cruising, shared)
                x = min(x, speed * speed)  # inf, not OverflowError, past 1e154 (a tiny jump)
            cap[members] = np.minimum(cap[members], x)
        return cap

    def _clusters(self, gap: float) -> list[np.ndarray]:
        """Kink clusters as positions in :attr:`breaks` (their nodes: ``breaks[members]``)."""
        b = self.breaks
        if not b.size:
            return []
        split = np.flatnonzero(np.diff(self.s[b]) > gap)
        return np.split(np.arange(b.size), split + 1)

    def _curvature_limit(self) -> np.ndarray:
        """(G,) largest x at every node at which cruising (sddot = 0) holds: a / |Y''|."""
        out = np.full(self.s.size, np.inf)
        for geo in self.geometry:
            if geo.a_limit is None:
                continue
            c = _norm(geo.curvature).max(axis=1)
            with np.errstate(divide="ignore"):
                out = np.minimum(out, geo.a_limit * (1.0 - A_MARGIN) / c)
        return out

    # -- segment bounds --------------------------------------------------------------------

    def bounds(self, cap: np.ndarray) -> Bounds:
        """Bounds on sddot on every segment for profiles that keep x below ``cap`` (nodes).

        On a segment x may reach the larger of its nodes' caps (the online
        follower accelerates and brakes within a segment), so the curvature
        term is bounded with that, the same in both planners. Within
        :data:`REACH` cycles' travel of a kink, a channel's budget is what the
        kink leaves: a - |Delta Y'| sqrt(x_kink) / T, at least (1 - rho) a.
        """
        x_seg = np.maximum(cap[:-1], cap[1:])
        up = np.full(self.s.size - 1, np.inf)
        down = np.full(self.s.size - 1, np.inf)
        t = self.limits.period
        for geo in self.geometry:
            if geo.a_limit is None:
                continue
            a = geo.a_limit * (1.0 - A_MARGIN)
            budget = np.full(x_seg.shape, a)
            finite = x_seg[np.isfinite(x_seg)]
            gap = 2.2 * math.sqrt(float(finite.max(initial=0.0))) * t
            for kinks in self._clusters(gap):
                members = self.breaks[kinks]
                jump = geo.kink[kinks].sum(axis=0).max()
                if jump <= 0.0:
                    continue
                speed = math.sqrt(float(cap[members].max()))
                left = max(a - jump * speed / t, (1.0 - KINK_SHARE) * a)
                # Travel within two cycles of the kink, speeding up meanwhile.
                reach = REACH * t * (speed + t * self.limits.a_max)
                lo, hi = self.s[members[0]] - reach, self.s[members[-1]] + reach
                zone = (self.s[1:] > lo) & (self.s[:-1] < hi)
                budget[zone] = np.minimum(budget[zone], left)
            speed_up, slow_down = _segment_bounds(geo.slope, geo.curvature, x_seg, budget)
            up = np.minimum(up, speed_up)
            down = np.minimum(down, slow_down)
        return Bounds(cap, np.maximum(up, 0.0), np.maximum(down, 0.0))

    # -- the profile -----------------------------------------------------------------------

    def caps(self, extra: np.ndarray | None = None) -> np.ndarray:
        """First-round caps: hard caps, and the curvature term held to :data:`CURVE_SHARE`."""
        cap = np.minimum(self.hard, CURVE_SHARE * self.curve_limit)
        return cap if extra is None else np.minimum(cap, extra)

    def fastest(
        self,
        *,
        ends: tuple[bool, bool] = (True, True),
        extra: np.ndarray | None = None,
        symmetric: bool = False,
    ) -> tuple[np.ndarray, Bounds]:
        """The fastest profile x over the rounds (see the module) and the bounds it holds.

        Args:
            ends: rest at the first / last node.
            extra: (G,) further caps on x (e.g. a repair), or None.
            symmetric: plan with one bound on |sddot| both ways (the online
                follower's model), so that the rounds are compared on that.

        Returns:
            ``(x, bounds)``: the profile (rest-to-rest over the whole grid as
            asked by ``ends``) and the bounds of its round, which it holds.
        """
        cap = self.caps(extra)
        best: tuple[float, np.ndarray, Bounds] | None = None
        for growth in (None, *GROWTH):
            if growth is not None and best is not None:
                grown = growth * best[1] + 1e-12
                cap = np.minimum(np.minimum(self.hard, CURVE_LIMIT * self.curve_limit), grown)
                if extra is not None:
                    cap = np.minimum(cap, extra)
            b = self.bounds(cap)
            if symmetric:
                b = Bounds(cap, b.symmetric, b.symmetric)
            x = forward_backward(_with_ends(cap, ends), b.speed_up, b.slow_down, self.ds)
            duration = profile_duration(self.s, x)
            if best is None or duration < best[0]:
                best = (duration, x, b)
        assert best is not None
        return best[1], best[2]


def crossing_speed(jump_rate: np.ndarray, bend: np.ndarray, a: float) -> np.ndarray:
    """The fastest sdot at which a kink is crossed cruising: |Delta Y'| sdot / T + |Y''| sdot^2 = a.

    The sample straddling a kink sees its slope jump (|Delta Y'| sdot / T) and
    the path's bend beside it (|Y''| sdot^2); cruising through the kink zone
    (sddot = 0) the two share the whole limit. The positive root, in the form
    that stays exact as |Y''| goes to 0 (then a T / |Delta Y'|).

    Args:
        jump_rate: (C,) |Delta Y'| / T per quantity.
        bend: (C,) |Y''| per quantity, the largest within the kink zone.
        a: the acceleration limit.
    """
    with np.errstate(divide="ignore"):  # neither jump nor bend: no bound (inf)
        return 2.0 * a / (jump_rate + np.sqrt(jump_rate * jump_rate + 4.0 * bend * a))


def _with_ends(cap: np.ndarray, ends: tuple[bool, bool]) -> np.ndarray:
    out = cap.copy()
    if ends[0]:
        out[0] = 0.0
    if ends[1]:
        out[-1] = 0.0
    return out


CHUNK_VALUES = 1_000_000
"""Grid values (segments x quantities) :func:`_segment_bounds` works on at once (8 MB per
intermediate array): a long robot's grid has tens of millions."""


def _segment_bounds(
    m: np.ndarray, curvature: np.ndarray, x_max: np.ndarray, budget: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(G-1,) speed-up and slow-down bounds of one channel, both ends' curvatures held.

    :func:`_speed_up_bound` for slopes ``m`` and ``-m`` with the curvature at either end
    of every segment, in chunks of segments (each segment's bound is its own): the dot
    products are computed once for both directions (negating m negates m . c exactly).

    Args:
        m: (G-1, C, D) slopes; curvature: (G, C, D) at the nodes.
        x_max, budget: (G-1,) as for :func:`_speed_up_bound`.
    """
    up = np.empty(m.shape[0])
    down = np.empty(m.shape[0])
    step = max(1, CHUNK_VALUES // max(1, m.shape[1] * m.shape[2]))
    for start in range(0, m.shape[0], step):
        seg = slice(start, start + step)
        ms = m[seg]
        aa = np.einsum("gcd,gcd->gc", ms, ms)
        x = np.where(np.isfinite(x_max[seg]), x_max[seg], 0.0)[:, None]
        limit = budget[seg][:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            at_zero = limit / np.sqrt(aa)
        moving = aa > 0.0
        ups, downs = [], []
        for c in (curvature[start : start + ms.shape[0]], curvature[start + 1 : seg.stop + 1]):
            mc = np.einsum("gcd,gcd->gc", ms, c) * x
            cc = np.einsum("gcd,gcd->gc", c, c) * x * x - limit**2
            still = cc > 0.0
            with np.errstate(divide="ignore", invalid="ignore"):
                disc = np.sqrt(np.maximum(mc * mc - aa * cc, 0.0))
                for bb, out in ((mc, ups), (-mc, downs)):
                    root = (-bb + disc) / aa
                    u = np.minimum(np.where(still, 0.0, root), at_zero)
                    out.append(np.where(moving, u, np.inf).min(axis=1))
        up[seg] = np.minimum(ups[0], ups[1])
        down[seg] = np.minimum(downs[0], downs[1])
    return up, down


def _speed_up_bound(
    m: np.ndarray, c: np.ndarray, x_max: np.ndarray, budget: np.ndarray
) -> np.ndarray:
    """(G-1,) largest u >= 0 with |m u + c x| <= budget for every x in [0, x_max], all channels.

    For one quantity the set of (u, x) with |m u + c x| <= a is convex, so
    the largest u is concave in x and its minimum over [0, x_max] is at an
    end: a / |m| at x = 0, and at x_max the larger root of
    |m|^2 u^2 + 2 (m . c) x u + |c|^2 x^2 - a^2 = 0 (zero when |c| x > a:
    then the profile must not even cruise there). For a scalar quantity this
    is the pair of linear constraints (a - c x) / m (m > 0) or (a + c x) / |m|.

    Args:
        m: (G-1, C, D) slopes (the sign says which way sddot pushes).
        c: (G-1, C, D) curvatures.
        x_max: (G-1,) the largest x on every segment.
        budget: (G-1,) the acceleration allowed on every segment.
    """
    aa = np.einsum("gcd,gcd->gc", m, m)
    x = np.where(np.isfinite(x_max), x_max, 0.0)[:, None]
    bb = np.einsum("gcd,gcd->gc", m, c) * x
    cc = np.einsum("gcd,gcd->gc", c, c) * x * x - budget[:, None] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        root = (-bb + np.sqrt(np.maximum(bb * bb - aa * cc, 0.0))) / aa
        at_zero = budget[:, None] / np.sqrt(aa)
    u = np.minimum(np.where(cc > 0.0, 0.0, root), at_zero)
    # A quantity that does not move with s (m = 0) bounds nothing but x (the caps hold that).
    u = np.where(aa > 0.0, u, np.inf)
    # Where x_max is infinite (no cap at all) only the budget at x = 0 is known to hold;
    # the caps are finite wherever a channel has an acceleration limit and curvature.
    return u.min(axis=1)


# ============================================================================ the passes


def forward_backward(
    cap: np.ndarray, speed_up: np.ndarray, slow_down: np.ndarray, ds: np.ndarray
) -> np.ndarray:
    """The fastest x = sdot^2 under x <= cap (nodes) and -slow_down <= sddot <= speed_up.

    With sddot constant on a segment, x changes linearly: x_{g+1} - x_g <=
    2 speed_up_g ds_g and x_g - x_{g+1} <= 2 slow_down_g ds_g. The backward
    pass B_g = min(cap_g, B_{g+1} + 2 slow_down_g ds_g) unrolls to the
    minimum over g' >= g of (cap_g' + R_g') - R_g with R the running sum of
    2 slow_down ds (a reversed running minimum); the forward pass x_{g+1} =
    min(B_{g+1}, x_g + 2 speed_up_g ds_g) to F_g + min over g' <= g of
    (B_g' - F_g') with F the running sum of 2 speed_up ds. Both are exact for
    this recursion, and vectorised.
    """
    r = np.concatenate([[0.0], np.cumsum(_gains(slow_down, ds))])
    f = np.concatenate([[0.0], np.cumsum(_gains(speed_up, ds))])
    back = np.minimum(np.minimum.accumulate((cap + r)[::-1])[::-1] - r, cap)
    x = f + np.minimum.accumulate(back - f)
    x = np.clip(np.minimum(x, back), 0.0, None)
    # The running sums carry an absolute rounding error of a few ulps of their totals:
    # where x is below that, it is a tiny cap rounded away; restore it.
    tol = 64.0 * np.finfo(float).eps * max(r[-1], f[-1])
    low = x < tol
    x[low] = np.minimum(cap[low], tol)
    return x


def _gains(rate: np.ndarray, ds: np.ndarray) -> np.ndarray:
    """2 rate ds per segment, finite: an unbounded rate (no joint's acceleration limits
    sddot there) counts as :data:`UNBOUNDED_RATE`, so running sums never meet inf - inf."""
    return 2.0 * np.minimum(rate, UNBOUNDED_RATE) * ds


def braking_curves(cap: np.ndarray, alpha: np.ndarray, ds: np.ndarray) -> tuple[np.ndarray, ...]:
    """Running sum r of 2 alpha ds and the braking curves towards both ends (symmetric alpha).

    Returns ``(r, forward, backward)``: forward[g] is the largest x at node
    g from which the head can brake to rest at the last node holding every
    cap ahead; backward the same towards the first node.
    """
    r = np.concatenate([[0.0], np.cumsum(_gains(alpha, ds))])
    cap_f, cap_b = cap.copy(), cap.copy()
    cap_f[-1] = cap_b[0] = 0.0
    forward = np.minimum.accumulate((cap_f + r)[::-1])[::-1] - r
    backward = np.minimum.accumulate(cap_b - r) + r
    return r, forward, backward


def profile_duration(s: np.ndarray, x: np.ndarray) -> float:
    """Time (s) to run through the grid on the profile x (sddot constant per segment)."""
    v = np.sqrt(np.maximum(x, 0.0))
    both = v[:-1] + v[1:]
    with np.errstate(divide="ignore"):
        dt = np.where(both > 0.0, 2.0 * np.diff(s) / both, np.inf)
    return float(dt.sum())


def _norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (faster than np.linalg.norm for 3-vectors)."""
    return np.sqrt(np.einsum("...i,...i->...", v, v))


__all__ = [
    "Bounds",
    "CURVE_SHARE",
    "Channel",
    "GRID_STEP",
    "KINK_SHARE",
    "TimeScaling",
    "braking_curves",
    "crossing_speed",
    "forward_backward",
    "grid",
    "grid_step",
    "path_channels",
    "profile_duration",
]
