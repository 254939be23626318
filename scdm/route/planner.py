"""``route``: control points from path[0] to a goal, for the whole body, within every limit.

The search (:mod:`scdm.route.search`) proposes; :func:`scdm.route.assess.assess`
disposes. When the assessment finds the region closer to an obstacle than
the margin (the holding region grows a little beyond the paper's blocks), the
search runs again keeping that much more; when an angle is over its limit,
with a smaller turn bound. A goal that cannot be reached is refused with the
reason: inside an obstacle, beyond the body's length, or walled in by gaps
narrower than the body.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.errors import InputError, Problem, ScdmError
from scdm.route.assess import Assessment, assess, finite_or_none
from scdm.route.free_space import Clearance, FreeGrid, pulled_length
from scdm.route.search import LAST_LINE_SHARE, Leg, Outcome, search
from scdm.scene.bounds import MAX_COORDINATE, finite_float
from scdm.scene.scene_file import Scene

#: The largest margin a route or a repair takes (mm).
MAX_MARGIN = 1000.0
#: The default clearance kept between the region that holds the body and any obstacle (mm).
DEFAULT_MARGIN = 10.0
#: The turn bounds tried, largest first (deg): under the 30 deg limits, with room for
#: the joints that straddle a corner.
TURNS_DEG = (24.0, 18.0, 12.0)
#: The diagnosis grid's step, in link lengths.
DIAGNOSIS_STEP = 0.25
#: Searches run before the route is refused.
MAX_ATTEMPTS = 6


class NoRouteError(ScdmError):
    """No route exists, or none was found: the problem says why and where."""


@dataclasses.dataclass(frozen=True)
class Route:
    """A route and how it compares.

    Attributes:
        scene: the scene with the routed path.
        path: its control points (K, 3), path[0] unchanged, the last at the goal.
        length: the path's length (mm).
        straight: the straight-line distance from path[0] to the goal (mm).
        shortest: the grid's free path of the tube, string-pulled (mm): an estimate of
            the shortest, not a bound (its nodes count as free within half a cell).
        assessment: the checks the route passed.
        attempts: searches it took.
    """

    scene: Scene
    path: np.ndarray
    length: float
    straight: float
    shortest: float
    assessment: Assessment
    attempts: int

    @property
    def ratio(self) -> float:
        """The route's length over the shortest free path's."""
        return self.length / self.shortest if self.shortest > 0.0 else 1.0

    def to_json(self) -> dict:
        return {
            "path": self.path.tolist(),
            "length": self.length,
            "straight": self.straight,
            "shortest": self.shortest,
            "ratio": self.ratio,
            "min_clearance": finite_or_none(self.assessment.min_clearance),
            "nearest_obstacle": self.assessment.nearest_obstacle,
            "duration": self.assessment.duration,
            "attempts": self.attempts,
        }


def vector_problems(value: object, field: str, *, unit: bool = False) -> list[Problem]:
    """Problems of a 3-vector input (finite, within the coordinate bound, not zero for a unit)."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return [Problem(field, "must be three numbers")]
    if v.shape != (3,):
        return [Problem(field, f"must be three numbers, got {v.size}")]
    if not np.all(np.isfinite(v)) or np.abs(v).max() > MAX_COORDINATE:
        return [Problem(field, f"must be finite and within +-{MAX_COORDINATE:g} mm")]
    if unit and np.linalg.norm(v) < 1e-9:
        return [Problem(field, "must not be zero")]
    return []


def margin_problems(margin: object) -> list[Problem]:
    """Problems of a clearance margin (a length from 0 to :data:`MAX_MARGIN` mm)."""
    m = finite_float(margin)
    if m is None or not 0.0 <= m <= MAX_MARGIN:
        return [Problem("margin", f"must be a length from 0 to {MAX_MARGIN:g} mm")]
    return []


def _check_inputs(goal: object, direction: object, margin: float, tolerance: float) -> None:
    problems = vector_problems(goal, "goal")
    if direction is not None:
        problems += vector_problems(direction, "direction", unit=True)
    problems += margin_problems(margin)
    t = finite_float(tolerance)
    if t is None or not 0.0 < t <= 1000.0:
        problems.append(Problem("tolerance", "must be a length above 0 and at most 1000 mm"))
    if problems:
        raise InputError(problems)


def route(
    scene: Scene,
    goal: object,
    *,
    direction: object | None = None,
    margin: float = DEFAULT_MARGIN,
    tolerance: float = 1.0,
) -> Route:
    """Plan control points from ``scene.path[0]`` to ``goal`` for the whole body.

    Args:
        scene: the robot, its base, the obstacles and the limits; its path's
            first point is where the route starts (the rest is replaced).
        goal: the head's goal (mm).
        direction: the head's direction at the goal, or None for any.
        margin: the clearance kept between the region that holds the body and
            every obstacle (mm).
        tolerance: how close to the goal the head must end (mm).

    Raises:
        InputError: unusable goal, direction, margin or tolerance.
        NoRouteError: no route exists or none was found (the problem says which).
    """
    _check_inputs(goal, direction, margin, tolerance)
    goal = np.asarray(goal, dtype=float)
    unit = None
    if direction is not None:
        unit = np.asarray(direction, dtype=float)
        unit = unit / np.linalg.norm(unit)
    robot = scene.robot
    reach = robot.n_links * robot.link_length
    start = scene.path[0]
    straight = float(np.linalg.norm(goal - start))
    if straight > reach:
        raise NoRouteError(
            Problem(
                "goal",
                f"is {straight:.1f} mm from path[0], beyond the body's length "
                f"({robot.n_links} links x {robot.link_length:g} mm = {reach:g} mm)",
            )
        )
    shortest_line = LAST_LINE_SHARE * robot.link_length
    if straight < shortest_line:
        raise NoRouteError(
            Problem(
                "goal",
                f"is {straight:.1f} mm from path[0], nearer than the shortest last line a "
                f"route may have ({LAST_LINE_SHARE:g} of a link, {shortest_line:g} mm)",
            )
        )
    clearance = Clearance(tuple(scene.obstacles), 0.5 * robot.link_diameter, float(margin))
    _refuse_blocked_goal(clearance, goal)
    grid = FreeGrid.build(
        clearance, start=start, goal=goal, reach=reach, step=0.5 * robot.link_length
    )
    nodes = grid.node_path(start)
    if nodes is None:
        raise NoRouteError(
            Problem(
                "goal",
                f"is walled in: no passage at least {robot.link_diameter + 2 * margin:g} mm "
                f"wide (the body's diameter and twice the margin) joins path[0] to it "
                f"within the body's length",
            )
        )
    _, shortest = pulled_length(np.vstack([start, nodes[1:-1], goal]), clearance)
    before = robot.base_points(start)[-2]
    return _attempts(
        scene,
        Leg(before, start, goal, unit, robot.link_length, 0.0, reach, tolerance),
        clearance,
        grid,
        straight=straight,
        shortest=max(shortest, straight),
    )


def _refuse_blocked_goal(clearance: Clearance, goal: np.ndarray) -> None:
    if not clearance.obstacles:
        return
    o, c = clearance.nearest(goal)
    if c >= 0.0:
        return
    name = clearance.obstacles[o].name
    inside = c + clearance.keep < 0.0
    where = (
        f"is inside {name}"
        if inside
        else f"is {c + clearance.keep:.1f} mm from {name}, closer than the body's radius "
        f"and the margin ({clearance.keep:g} mm)"
    )
    raise NoRouteError(Problem("goal", where))


def _attempts(
    scene: Scene,
    leg: Leg,
    clearance: Clearance,
    grid: FreeGrid,
    *,
    straight: float,
    shortest: float,
) -> Route:
    turns = list(TURNS_DEG)
    extra = 0.0
    reason = ""
    for attempt in range(1, MAX_ATTEMPTS + 1):
        kept = dataclasses.replace(clearance, margin=clearance.margin + extra)
        leg = dataclasses.replace(leg, max_turn=math.radians(turns[0]))
        diagnosis = _Diagnosis(leg, kept)
        found = search(leg, kept, grid, carry_on=diagnosis.carry_on)
        if found.points is None:  # a smaller turn bound reaches less: no use trying one
            walled = diagnosis.walled()
            if walled is not None:
                raise NoRouteError(walled)
            reason = _not_found(found, turns[0], kept.margin) + (
                f" (after: {reason})" if reason else ""
            )
            break
        candidate = dataclasses.replace(scene, path=np.array(found.points))
        verdict = assess(candidate, margin=clearance.margin)
        if verdict.ok:
            length = float(np.linalg.norm(np.diff(candidate.path, axis=0), axis=1).sum())
            return Route(candidate, candidate.path, length, straight, shortest, verdict, attempt)
        reason = verdict.problems[0]
        if verdict.angle_trouble and len(turns) > 1:
            turns.pop(0)
        elif verdict.min_clearance < clearance.margin:
            extra += clearance.margin - verdict.min_clearance + 2.0
        else:
            break
    raise NoRouteError(Problem("goal", f"no route found: {reason}"))


class _Diagnosis:
    """Whether the goal is walled in, found out once, when a search runs long or fails."""

    def __init__(self, leg: Leg, clearance: Clearance) -> None:
        self._leg, self._clearance = leg, clearance
        self._found: tuple[Problem | None] | None = None

    def walled(self) -> Problem | None:
        if self._found is None:
            self._found = (_walled_in(self._leg, self._clearance),)
        return self._found[0]

    def carry_on(self) -> bool:
        """A search this long may be looking for a passage there is none of."""
        return self.walled() is None


def _walled_in(leg: Leg, clearance: Clearance) -> Problem | None:
    """Why a search failed, when a fine grid shows it: no passage wide enough at all."""
    step = DIAGNOSIS_STEP * leg.line
    grid = FreeGrid.build(
        clearance, start=leg.start, goal=leg.goal, reach=leg.reach, step=step, strict=True
    )
    if grid.node_path(leg.start) is not None:
        return None
    return Problem(
        "goal",
        f"is walled in: the search found no route, and a grid of {grid.step:.0f} mm finds "
        f"no passage at least {2 * clearance.keep:g} mm wide (the body's diameter and twice "
        f"the margin) that joins path[0] to it within the body's length",
    )


def _not_found(found: Outcome, turn_deg: float, margin: float) -> str:
    lines = (
        f"lines one link long turning at most {turn_deg:g} deg and clearing obstacles "
        f"by {margin:g} mm"
    )
    if found.exhausted:
        return (
            f"no path of {lines} reaches it within the body's length "
            f"({found.expanded} states, all searched)"
        )
    return f"the search for a path of {lines} gave up after {found.expanded} states"


__all__ = ["DEFAULT_MARGIN", "MAX_MARGIN", "NoRouteError", "Route", "margin_problems", "route"]
