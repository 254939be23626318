"""The head's 1-D motion over one control period: the time-optimal rule, in closed form.

Accelerate at alpha until the braking curve, follow it, brake at alpha when
above it, segment by segment of the model's grid
(:class:`~scdm.motion.follower_model.FollowerModel`). On a segment alpha is
constant, so in w = d r(h) every line of the profile of x = hdot^2 is straight.
"""

from __future__ import annotations

import math
import sys

from scdm.motion.commands import Command, FollowerState, Speed, Target
from scdm.motion.follower_model import FollowerModel
from scdm.tolerances import LENGTH_RTOL


def advance(
    model: FollowerModel,
    h: float,
    v: float,
    command: Command,
    period: float,
    *,
    bounds: tuple[float, float] | None = None,
) -> tuple[float, float, FollowerState]:
    """Integrate the time-optimal rule over one period: (head length, speed, state) at its end.

    ``bounds``: the head lengths to keep to (default the whole path); a goal
    beyond them is held at the bound.
    """
    left = period
    low, length = (0.0, model.path_length) if bounds is None else bounds
    state: FollowerState = "moving"
    for _ in range(16):
        frac = max(-1.0, min(1.0, float(command.fraction))) if isinstance(command, Speed) else 0.0
        cap = (frac * model.head_speed) ** 2
        # A fraction so small that its square underflows is a stop: to zero, or to a
        # subnormal, whose few bits put sqrt(cap) 1e-5 above the speed asked (CI found
        # 3.6e-162 of the head speed driven at 1.4e-5 over it).
        if cap >= sys.float_info.min:
            goal = length if frac > 0 else low
            rest: FollowerState = "at_end"
        elif isinstance(command, Target):
            goal = min(max(float(command.head_length), low), length)
            cap = math.inf
            rest = "at_target"
        else:
            goal, cap, rest = None, math.inf, "stopped"
        if goal is None:
            if v == 0.0:
                return h, 0.0, "stopped"
            h, u, left, _ = _run(model, h, abs(v), 1 if v > 0 else -1, None, 0.0, left, brake=True)
            v = math.copysign(u, v) if u else 0.0
            if v == 0.0:
                return h, 0.0, "stopped"
            if left <= 0.0:
                return h, v, "moving"
            continue
        if h != goal and abs(h - goal) <= _snap(model) and abs(v) <= model.limits.a_max * left:
            h, v = goal, 0.0  # rounding of the last approach: the rest of the way is nothing
        if v == 0.0 and h == goal:
            return h, 0.0, rest
        toward = 1 if goal > h else -1 if goal < h else (-1 if v > 0 else 1)
        if v != 0.0 and (v > 0) != (toward > 0):
            h, u, left, _ = _run(model, h, abs(v), 1 if v > 0 else -1, None, 0.0, left, brake=True)
            v = math.copysign(u, v) if u else 0.0
        else:
            h, u, left, landed = _run(model, h, abs(v), toward, goal, cap, left, brake=False)
            v = toward * u
            if landed:
                h, v = goal, 0.0
                return h, v, rest
        if left <= 0.0:
            return h, v, "moving"
    return h, v, state


def _snap(model: FollowerModel) -> float:
    """Distance (mm) under which the head is on its goal: rounding of the closed-form approach."""
    return LENGTH_RTOL * max(model.path_length, 1.0)


def _run(
    model: FollowerModel,
    h: float,
    u: float,
    d: int,
    goal: float | None,
    cap: float,
    left: float,
    *,
    brake: bool,
) -> tuple[float, float, float, bool]:
    """Move from h at speed u >= 0 in direction d for at most ``left`` seconds.

    ``brake``: decelerate at alpha until rest. Otherwise follow the rule
    towards ``goal`` under the soft cap x <= ``cap``. Works segment by segment
    in w = d r(h), in which the acceleration line is x = x0 + (w - w0), the
    braking line x = x0 - (w - w0) and the braking curve x = M - w (alpha is
    constant on a segment, so all are straight).

    Returns (h, u, time left, landed on the goal at rest).
    """
    s, r, alpha = model._s_list, model._r_list, model._a_list
    fwd, bwd, seg = model._f_list, model._b_list, model._seg_list
    length = model.path_length
    x = u * u
    overshoot = False
    target = 0.0 if goal is None else goal
    r_goal = 0.0
    if not brake:
        r_goal = model.r_at(target)
        # Above the braking curve to the goal: it cannot be held; brake through and come back.
        curve = d * (r_goal - model.r_at(h))
        overshoot = x > curve + 1e-9 * (x + abs(curve)) + 1e-18
    for _ in range(4 * len(s)):
        if left <= 0.0:
            break
        i = model.segment(h)
        if d > 0 and h >= s[i + 1] and i + 1 < len(s) - 1:
            i += 1
        if d < 0 and h <= s[i] and i > 0:
            i -= 1
        a_i = alpha[i]
        w0 = d * model.r_at(h)
        if d > 0:
            w_node = r[i + 1]
            m_line = fwd[i + 1] + r[i + 1]
        else:
            w_node = -r[i]
            m_line = bwd[i] - r[i]
        if not brake and not overshoot:
            m_line = min(m_line, d * r_goal)
            w_end = min(w_node, d * r_goal)
        else:
            w_end = w_node
        pieces = _pieces(x, w0, w_end, m_line, min(cap, seg[i]), brake or overshoot)
        for w_a, x_a, w_b, x_b in pieces:
            dist = (w_b - w_a) / (2.0 * a_i)  # head travel along d (mm)
            va, vb = math.sqrt(max(x_a, 0.0)), math.sqrt(max(x_b, 0.0))
            if va + vb == 0.0 and dist > 0.0:
                return min(max(h, 0.0), length), 0.0, 0.0, False  # at rest, it never gets there
            dt = 2.0 * dist / (va + vb) if va + vb > 0.0 else 0.0
            if dt > left:
                acc = (x_b - x_a) / (2.0 * dist)
                travel = va * left + 0.5 * acc * left * left
                travel = min(max(travel, 0.0), dist)
                h = h + d * travel
                u = max(va + acc * left, 0.0)
                return min(max(h, 0.0), length), u, 0.0, False
            left -= dt
            h = h + d * dist
            x = x_b
            if x_b <= 0.0:
                if not brake and not overshoot and abs(h - target) <= _snap(model):
                    return target, 0.0, left, True
                return min(max(h, 0.0), length), 0.0, left, False
        # snap to the node (or goal) exactly
        if not brake and not overshoot and w_end >= d * r_goal:
            h = target
            return h, math.sqrt(max(x, 0.0)), left, x <= 0.0
        h = s[i + 1] if d > 0 else s[i]
        if (d > 0 and h >= length) or (d < 0 and h <= 0.0):
            return h, 0.0, left, False
    return min(max(h, 0.0), length), math.sqrt(max(x, 0.0)), left, False


def _pieces(
    x0: float, w0: float, w_end: float, m_line: float, cap: float, brake: bool
) -> list[tuple[float, float, float, float]]:
    """Straight pieces (w_a, x_a, w_b, x_b) of the profile from w0 to w_end (see :func:`_run`)."""
    out: list[tuple[float, float, float, float]] = []
    if w_end <= w0:
        return out
    if brake:
        w_stop = w0 + x0
        w_b = min(w_end, w_stop)
        out.append((w0, x0, w_b, max(x0 - (w_b - w0), 0.0) if w_b < w_stop else 0.0))
        return out
    upper = min(cap, m_line - w0)
    if x0 > upper:
        if x0 > m_line - w0:  # parallel to the curve: brake the whole way
            w_stop = w0 + x0
            w_b = min(w_end, w_stop)
            out.append((w0, x0, w_b, 0.0 if w_b >= w_stop else x0 - (w_b - w0)))
            return out
        w_c = min(w0 + (x0 - cap), w_end)  # down to the soft cap
        out.append((w0, x0, w_c, x0 - (w_c - w0)))
        w0, x0 = w_c, x0 - (w_c - w0)
        if w0 >= w_end:
            return out
    # accelerate until the cap or the curve
    w_meet = 0.5 * (m_line - x0 + w0)
    w_cap = w0 + (cap - x0)
    w1 = min(w_meet, w_cap, w_end)
    if w1 > w0:
        out.append((w0, x0, w1, x0 + (w1 - w0)))
        w0, x0 = w1, x0 + (w1 - w0)
    if w0 >= w_end:
        return out
    if w_cap < w_meet:  # cruise at the cap until the curve comes down to it
        w2 = min(m_line - cap, w_end)
        if w2 > w0:
            out.append((w0, cap, w2, cap))
            w0, x0 = w2, cap
        if w0 >= w_end:
            return out
    out.append((w0, x0, w_end, max(m_line - w_end, 0.0)))
    return out


__all__ = ["advance"]
