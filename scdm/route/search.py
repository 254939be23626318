"""The route search: control lines one link long, turning at most a set angle, clear blocks.

A best-first search (A*, weighted) over states ``(point, direction)``. From
each state it tries the straight line and lines turned by half and the whole
of the largest turn towards eight sides; a line is kept when its block
(the triangle of the last three control points, Section II-B) clears every
obstacle by the body's radius and the margin. The heuristic is the free grid's
distance to the goal, so the search heads around obstacles from the start.

Why lines one link long and a turn bound: with lines one link long a
joint's angle stays near the turn of the one corner it crosses, so a turn
bound under the joint limit (and under the working range's half width,
pi/6) keeps the control, planning and joint angles within them. The last
line may be shorter, so a link can span two corners there; its turn is
scaled down with its length, and the assessment checks every angle.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from collections.abc import Callable

import numpy as np

from scdm.rotations import frame_from_direction
from scdm.route.free_space import Clearance, FreeGrid

#: Sides a line may turn towards (azimuths around the current direction).
SIDES = 8
#: The search's weight on the heuristic (1 is plain A*, optimal but slower).
WEIGHT = 1.2
#: The last line may be this share of a link long, at least (and turns in proportion).
LAST_LINE_SHARE = 0.3
#: States expanded before a long search asks whether to carry on.
ASK_AFTER = 1000
#: States expanded before the search gives up.
MAX_EXPANSIONS = 4000


@dataclasses.dataclass(frozen=True)
class Leg:
    """What one search is asked: from the base's last line to the goal.

    Attributes:
        before: the control point behind ``start`` (the base's second last).
        start: path[0].
        goal: where the last control point must be.
        direction: the last line's direction, or None.
        line: the lines' length (mm), the link length.
        max_turn: the largest turn at a corner (rad).
        reach: the longest path the body can cover (mm).
        tolerance: the head may end this close to the goal (mm).
    """

    before: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    direction: np.ndarray | None
    line: float
    max_turn: float
    reach: float
    tolerance: float


class _Tree:
    """The search's states, stored in growing arrays."""

    def __init__(self) -> None:
        self.point: list[np.ndarray] = []
        self.direction: list[np.ndarray] = []
        self.g: list[float] = []
        self.parent: list[int] = []

    def add(self, point: np.ndarray, direction: np.ndarray, g: float, parent: int) -> int:
        self.point.append(point)
        self.direction.append(direction)
        self.g.append(g)
        self.parent.append(parent)
        return len(self.g) - 1

    def points_to(self, state: int) -> list[np.ndarray]:
        out = []
        while state >= 0:
            out.append(self.point[state])
            state = self.parent[state]
        return out[::-1]


def _turns(max_turn: float) -> np.ndarray:
    """(1 + 2 SIDES, 3) unit vectors in a direction's frame: straight, half and full turns."""
    az = 2.0 * math.pi * np.arange(SIDES) / SIDES
    out = [np.array([1.0, 0.0, 0.0])]
    for turn in (0.5 * max_turn, max_turn):
        out.extend(
            np.column_stack(
                [
                    np.full(SIDES, math.cos(turn)),
                    math.sin(turn) * np.cos(az),
                    math.sin(turn) * np.sin(az),
                ]
            )
        )
    return np.array(out)


def turn_angle(u: np.ndarray, v: np.ndarray) -> float:
    """The angle between two directions (rad)."""
    c = float(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)))
    return math.acos(min(1.0, max(-1.0, c)))


@dataclasses.dataclass(frozen=True)
class Outcome:
    """What a search found.

    Attributes:
        points: control points from the start to the goal, or None.
        expanded: states expanded.
        exhausted: every reachable state was expanded (so, with these lines and
            turns, none reaches the goal); False when the budget ran out first.
    """

    points: list[np.ndarray] | None
    expanded: int
    exhausted: bool


def search(
    leg: Leg,
    clearance: Clearance,
    grid: FreeGrid,
    *,
    carry_on: Callable[[], bool] | None = None,
) -> Outcome:
    """Control points from ``leg.start`` to the goal, found best first.

    Args:
        carry_on: asked once, after :data:`ASK_AFTER` states without a route:
            False stops the search there (the caller knows why it fails).
    """
    target = leg.goal if leg.direction is None else leg.goal - leg.line * leg.direction
    tail = 0.0 if leg.direction is None else leg.line
    primitives = _turns(leg.max_turn)
    tree = _Tree()
    d0 = (leg.start - leg.before) / np.linalg.norm(leg.start - leg.before)
    root = tree.add(leg.start, d0, 0.0, -1)
    behind = {root: leg.before}
    cell = leg.line / 3.0
    seen: set[tuple[int, ...]] = set()
    heap: list[tuple[float, int, int]] = [(float(grid.distance_to_goal(leg.start)[0]), 0, root)]
    expansions = 0
    while heap and expansions < MAX_EXPANSIONS:
        _, _, state = heapq.heappop(heap)
        p, d, g = tree.point[state], tree.direction[state], tree.g[state]
        key = (*np.round(p / cell).astype(int), *np.round(d * 3.0).astype(int))
        if key in seen:
            continue
        seen.add(key)
        expansions += 1
        if expansions == ASK_AFTER and carry_on is not None and not carry_on():
            return Outcome(None, expansions, False)
        finish = _finish(leg, clearance, behind[state], p, d, g, target, tail)
        if finish is not None:
            return Outcome([*tree.points_to(state), *finish], expansions, False)
        frame = frame_from_direction(d, np.array([0.0, 0.0, 1.0]))
        dirs = primitives @ frame.T
        ends = p + leg.line * dirs
        g2 = g + leg.line
        h = grid.distance_to_goal(ends)
        ok = (
            g2 + np.minimum(h, np.linalg.norm(ends - target, axis=1)) + tail <= leg.reach
        ) & np.isfinite(h)
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        n = len(idx)
        local = clearance.near(p, leg.line)
        if local.obstacles:
            clear = local.blocks(
                np.repeat(behind[state][None], n, 0), np.repeat(p[None], n, 0), ends[idx]
            )
        else:
            clear = np.ones(n)
        for k, c in zip(idx, clear, strict=True):
            if c <= 0.0:
                continue
            child = tree.add(ends[k], dirs[k], g2, state)
            behind[child] = p
            heapq.heappush(heap, (g2 + WEIGHT * float(h[k]), child, child))
    return Outcome(None, expansions, not heap)


def _finish(
    leg: Leg,
    clearance: Clearance,
    before: np.ndarray,
    p: np.ndarray,
    d: np.ndarray,
    g: float,
    target: np.ndarray,
    tail: float,
) -> list[np.ndarray] | None:
    """The last control points from state (p, d) to the goal, when they are allowed."""
    if leg.direction is None and np.linalg.norm(p - leg.goal) <= leg.tolerance and g > 0.0:
        return []
    v = target - p
    length = float(np.linalg.norm(v))
    if (
        length < LAST_LINE_SHARE * leg.line
        or length > 1.6 * leg.line
        or g + length + tail > leg.reach
    ):
        return None
    # A shorter line turns less: a link spans it and the corner before it.
    if turn_angle(d, v) > leg.max_turn * min(1.0, length / leg.line):
        return None
    points = [target]
    if leg.direction is not None:
        if turn_angle(v, leg.direction) > leg.max_turn * min(1.0, length / leg.line):
            return None
        points.append(leg.goal)
    chain = np.array([before, p, *points])
    if clearance.blocks(chain[:-2], chain[1:-1], chain[2:]).min() <= 0.0:
        return None
    return points
