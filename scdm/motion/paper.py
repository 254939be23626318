"""The paper's Algorithms 1 and 3 as printed (R-SCP's ``paper`` method).

Algorithms 1 and 3 as printed, on the per-cycle rate sequence of the
joint motion: the forward pass differentiates (d = 1 speed, d = 2
acceleration) and restricts each over-limit interval with Algorithm 3
(stretched over more control periods so that its integral is kept); the
backward pass checks the limits on the reversed sequence, restricts and
integrates back; RevCalc maps the result back to head sliding lengths.
Where the exact check still fails, the limit of that stretch is lowered
(the per-control-point limits {C_i}) and the loop repeats, up to k_max.
The derivatives of the planning angles it needs come from Eq. (21).
"""

from __future__ import annotations

import math

import numpy as np

from scdm.errors import InputError
from scdm.model.planning_angle import (
    auxiliary_angle,
    planning_angle_jet,
)
from scdm.motion.optimal import REPAIR_SHRINK, PathModel, overshoot_spans, sample_excess, to_heads
from scdm.motion.sequences import HeadSequence
from scdm.motion.trajectory import staggered_cables
from scdm.scene.bounds import planned_samples_problems
from scdm.scp.solver import SlidingControlPoints
from scdm.scp.windows import Answer
from scdm.tolerances import LIMIT_RTOL

MIN_LOCAL_CAP = 1e-3
"""A local limit is never lowered below this share of the full one."""
PAPER_GROWTH = 20
"""Stop lowering limits once the motion has this many times the request's cycles."""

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
        for ch, chord in model.channel_slopes():
            slope = _gamma_slopes(model, chord) if ch.name == "gamma" else chord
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
    theta = win.theta_at(res.window)
    phi = auxiliary_angle(win.control)[res.window]  # (T, N - 1)
    jet = planning_angle_jet(res.taus[:, : n - 1], theta[:, : n - 1], theta[:, 1:n], phi)
    with np.errstate(invalid="ignore"):
        rate = jet.d1 * dtau[:, : n - 1]
    wound = np.arange(n - 1)[None, :] < res.wound[:, None]
    # gamma = 0 (a straight triple) is a corner of gamma(tau): no derivative there.
    return np.where(wound | ~np.isfinite(rate), np.nan, rate)


def paper_heads(
    model: PathModel, sequence: HeadSequence, *, k_max: int
) -> tuple[np.ndarray, Answer]:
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
        heads = to_heads(model, pm.s_of_q(q))  # RevCalcPlanAngle
        samples = heads.size - 1
        problems = planned_samples_problems(
            samples,
            n_links=model.solver.n_links,
            duration=samples * period,
            staggered=staggered_cables(model.limits),
        )
        if problems:
            raise InputError(problems)
        answer, over_v, over_a = sample_excess(model, heads)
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
    for lo, hi, ratio in overshoot_spans(model, heads, over_v, over_a, margin=1):
        nodes = slice(np.searchsorted(model.s, lo, "left"), np.searchsorted(model.s, hi, "right"))
        local_cap[nodes] = np.maximum(local_cap[nodes] * (REPAIR_SHRINK / ratio), MIN_LOCAL_CAP)


__all__ = ["motion_restriction", "paper_heads", "planning_angle_slopes"]
