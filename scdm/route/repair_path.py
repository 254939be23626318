"""``repair``: the nearest path to a user's that passes every check, moving few points little.

The path's first point (where the base ends) and its last (where the user
wants the head) stay; the control points between them move. The movement is
the smallest, in the sum of each point's distance (a sum of norms, which
leaves most points where they are rather than spreading a little over all),
under three constraints per corner and block:

* every block (the triangle of three consecutive control points, grown by the
  body's radius, Section II-B) clears every obstacle by the margin;
* the turns of the corners a link can span (those less than L apart) add
  up to at most the turn bound, the first corner measured from the base's
  last line; no line gets shorter than L (or than it was, if shorter), so
  that a link spans no more corners than before;
* the path is no longer than the body.

Solved by SLSQP (scipy), then assessed; when the region that holds the body
still comes too near an obstacle or an angle is over, solved again keeping more.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import optimize

from scdm.errors import InputError, Problem
from scdm.route.assess import Assessment, assess, finite_or_none
from scdm.route.free_space import Clearance
from scdm.route.planner import DEFAULT_MARGIN, NoRouteError, margin_problems
from scdm.route.search import LAST_LINE_SHARE
from scdm.scene.scene_file import Scene

#: The turn bounds tried, largest first (deg): a repaired path's lines are not all one
#: link long, so a joint may straddle two corners; the bound comes down in small steps.
REPAIR_TURNS_DEG = (24.0, 22.0, 20.0, 18.0, 15.0)
#: Attempts (solve, assess) before the repair is refused.
MAX_ATTEMPTS = 8
#: A point counts as moved when it moves more than this (mm).
MOVED_MM = 0.01
#: Corners at least this share of L apart count as under different links (a link's
#: ends then reach at most 1 % of L past the line between them).
APART_SHARE = 0.99
#: How far (in link lengths) a control point may move.
SEARCH_LINKS = 2.0
#: Points that moved less than this (mm) are put back where that breaks nothing.
SNAP_MM = 3.0
#: The step of the constraints' forward differences (mm).
DIFF_MM = 1e-4
#: A constraint counts as met to this much (mm).
FEASIBLE_MM = 1e-3
#: How much more a millimetre of the path's end costs than one of another point: the
#: end is where the user wants the head, and it moves only when the body cannot get
#: there otherwise (a path as long as the body cannot make a detour and keep its end).
END_WEIGHT = 10.0
#: Smoothing of the distance objective near zero (mm): sqrt(d^2 + eps^2).
EPS_MM = 0.5


@dataclasses.dataclass(frozen=True)
class Repair:
    """A repaired path and what changed.

    Attributes:
        scene: the scene with the repaired path.
        moved: ``(control point, distance in mm)`` for every point that moved.
        before: the original path's problems.
        assessment: the checks the repaired path passed.
    """

    scene: Scene
    moved: tuple[tuple[int, float], ...]
    before: tuple[str, ...]
    assessment: Assessment

    def to_json(self) -> dict:
        return {
            "path": self.scene.path.tolist(),
            "moved": [{"control_point": i, "distance": d} for i, d in self.moved],
            "before": list(self.before),
            "min_clearance": finite_or_none(self.assessment.min_clearance),
            "duration": self.assessment.duration,
        }


@dataclasses.dataclass(frozen=True)
class _Problem:
    """The optimisation: the fixed points, the obstacles near the path, the bounds."""

    before: np.ndarray  # the base's second last point
    first: np.ndarray
    original: np.ndarray  # (M, 3) the movable points as the user placed them, the end last
    clearance: Clearance
    line: float
    max_turn: float
    reach: float
    min_lines: np.ndarray  # (M + 1,) shortest length allowed per line
    shares: np.ndarray  # (M + 1,) corners sharing each corner's turn bound
    extra: np.ndarray  # (M + 1,) clearance kept on top of the margin, per block

    def points(self, x: np.ndarray) -> np.ndarray:
        return np.vstack([self.before, self.first, x.reshape(-1, 3)])

    @property
    def weights(self) -> np.ndarray:
        w = np.ones(len(self.original))
        w[-1] = END_WEIGHT
        return w

    def objective(self, x: np.ndarray) -> float:
        d = x.reshape(-1, 3) - self.original
        return float((self.weights * np.sqrt((d * d).sum(axis=1) + EPS_MM**2)).sum())

    def gradient(self, x: np.ndarray) -> np.ndarray:
        d = x.reshape(-1, 3) - self.original
        scale = self.weights / np.sqrt((d * d).sum(axis=1) + EPS_MM**2)
        return (d * scale[:, None]).ravel()

    def constraints(self, x: np.ndarray) -> np.ndarray:
        p = self.points(x)
        return np.concatenate([self._blocks(p).ravel(), self._shape(p)])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Forward differences, the blocks' in one kernel call.

        A point moves only the three blocks it is a corner of, so the
        perturbed blocks of every coordinate are gathered and measured at
        once instead of the whole constraint vector once per coordinate.
        """
        p = self.points(x)
        blocks = self._blocks(p)
        shape = self._shape(p)
        n_blocks, n_obs = blocks.shape
        out = np.zeros((blocks.size + len(shape), len(x)))
        rows, cols, tris = [], [], []
        for k in range(len(x)):
            q = p.copy()
            q[2 + k // 3, k % 3] += DIFF_MM
            out[blocks.size :, k] = (self._shape(q) - shape) / DIFF_MM
            for t in range(k // 3, min(k // 3 + 3, n_blocks)):
                rows.append(t)
                cols.append(k)
                tris.append(q[t : t + 3])
        if not n_obs:
            return out
        tri = np.array(tris)
        moved = self.clearance.block_table(tri[:, 0], tri[:, 1], tri[:, 2])
        moved -= self.extra[rows][:, None]
        for (t, k), row in zip(zip(rows, cols, strict=True), moved, strict=True):
            out[t * n_obs : (t + 1) * n_obs, k] = (row - blocks[t]) / DIFF_MM
        return out

    def _blocks(self, p: np.ndarray) -> np.ndarray:
        """(blocks, obstacles) clearances; no columns without obstacles near the path."""
        if not self.clearance.obstacles:
            return np.zeros((len(p) - 2, 0))
        return self.clearance.block_table(p[:-2], p[1:-1], p[2:]) - self.extra[:, None]

    def _shape(self, p: np.ndarray) -> np.ndarray:
        """The turn, line and length constraints (everything but the obstacles)."""
        lines = np.diff(p, axis=0)
        lengths = np.linalg.norm(lines, axis=1)
        cos_turn = (lines[:-1] * lines[1:]).sum(axis=1) / (lengths[:-1] * lengths[1:])
        bound = self.max_turn / self.shares
        # The last line may be short (the end pulls back): its corner turns in proportion.
        bound[-1] *= min(1.0, lengths[-1] / self.line)
        turns = (cos_turn - np.cos(bound)) * self.line
        length = self.reach - lengths[1:].sum()
        return np.concatenate([turns, lengths[1:] - self.min_lines, [length]])


def corner_shares(lengths: np.ndarray, line: float) -> np.ndarray:
    """(C,) how many corners share each corner's turn bound: a link spans them together.

    Corner 0 is path[0] (after the base's last line), corner i the end of
    the path's line i - 1. Corners less than ``line`` apart (on the path as
    given) can lie under one link, whose joint's angle then adds up their
    turns; each of k such corners keeps 1/k of the bound (smooth, unlike a
    bound on the sum).
    """
    at = np.concatenate([[0.0], np.cumsum(lengths[:-1])])
    apart = np.abs(at[:, None] - at[None, :])
    return (apart < APART_SHARE * line).sum(axis=1).astype(float)


def repair(scene: Scene, *, margin: float = DEFAULT_MARGIN) -> Repair:
    """The nearest path to ``scene.path`` that passes :func:`~scdm.route.assess.assess`.

    A path of two points gets a point halfway, which then counts as moved
    from there.

    Raises:
        InputError: an unusable margin.
        NoRouteError: no such path was found (the reason is given).
    """
    problems = margin_problems(margin)
    if problems:
        raise InputError(problems)
    before = assess(scene, margin=margin)
    if before.ok:
        return Repair(scene, (), (), before)
    path = np.asarray(scene.path, dtype=float)
    if len(path) < 3:  # a point halfway to move
        path = np.linspace(path[0], path[-1], 3)
    problem = repair_problem(scene, path, margin)
    turns = list(REPAIR_TURNS_DEG)
    x = problem.original.ravel().copy()
    reason = before.problems[0]
    for _ in range(MAX_ATTEMPTS):
        x, feasible = _solve(problem, x)
        if not feasible:
            reason = (
                f"no path within {SEARCH_LINKS:g} link lengths of it clears the obstacles by "
                f"{margin:g} mm (up to {margin + problem.extra.max():.1f} mm where the body "
                f"sweeps past the blocks) with turns of at most {turns[0]:g} deg a link "
                f"and no longer than the body"
            )
            break
        x = _snap(problem, x)
        candidate = dataclasses.replace(scene, path=problem.points(x)[1:])
        verdict = assess(candidate, margin=margin)
        if verdict.ok:
            return Repair(candidate, _moved(path, candidate.path), before.problems, verdict)
        reason = verdict.problems[0]
        if verdict.angle_trouble and len(turns) > 1:
            turns.pop(0)
            problem = dataclasses.replace(problem, max_turn=math.radians(turns[0]))
        elif verdict.min_clearance < margin:
            # The region grows past a block where the body sweeps beyond it: keep that
            # much more there.
            short = np.maximum(margin - verdict.path_blocks, 0.0)
            extra = problem.extra + np.where(short > 0.0, short + 1.0, 0.0)
            problem = dataclasses.replace(problem, extra=extra)
        else:
            break
    raise NoRouteError(Problem("path", f"cannot be repaired: {reason}"))


def repair_problem(scene: Scene, path: np.ndarray, margin: float) -> _Problem:
    """The optimisation that repairs ``path`` (at least three points) in ``scene``."""
    robot = scene.robot
    lengths = np.linalg.norm(np.diff(path, axis=0), axis=1)
    return _Problem(
        before=robot.base_points(path[0])[-2],
        first=path[0],
        original=path[1:],
        clearance=_near_path(scene, path, margin),
        line=robot.link_length,
        max_turn=math.radians(REPAIR_TURNS_DEG[0]),
        reach=robot.n_links * robot.link_length,
        min_lines=_shortest_lines(lengths, robot.link_length),
        shares=corner_shares(lengths, robot.link_length),
        extra=np.zeros(len(path) - 1),
    )


def _shortest_lines(lengths: np.ndarray, line: float) -> np.ndarray:
    """The shortest each line may get: L (or its length, if shorter), the last a share of it."""
    shortest = np.minimum(lengths, line) * (1.0 - 1e-9)
    shortest[-1] *= LAST_LINE_SHARE
    return shortest


def _near_path(scene: Scene, path: np.ndarray, margin: float) -> Clearance:
    """The clearance against the obstacles that the moved points could meet.

    A point moves at most ``SEARCH_LINKS`` link lengths per coordinate.
    """
    full = Clearance(tuple(scene.obstacles), 0.5 * scene.robot.link_diameter, margin)
    centre = 0.5 * (path.min(axis=0) + path.max(axis=0))
    spread = 0.5 * float(np.linalg.norm(path.max(axis=0) - path.min(axis=0)))
    reach = SEARCH_LINKS * math.sqrt(3.0) * scene.robot.link_length
    return full.near(centre, spread + reach)


def _solve(problem: _Problem, x0: np.ndarray) -> tuple[np.ndarray, bool]:
    """The least movement under the constraints, and whether it meets them all."""
    spread = SEARCH_LINKS * problem.line
    low, high = problem.original.ravel() - spread, problem.original.ravel() + spread
    result = optimize.minimize(
        problem.objective,
        x0,
        jac=problem.gradient,
        method="SLSQP",
        bounds=list(zip(low, high, strict=True)),
        constraints=[{"type": "ineq", "fun": problem.constraints, "jac": problem.jacobian}],
        options={"maxiter": 200, "ftol": 1e-6},
    )
    x = np.clip(np.asarray(result.x, dtype=float), low, high)
    return x, bool(problem.constraints(x).min() >= -FEASIBLE_MM)


def _snap(problem: _Problem, x: np.ndarray) -> np.ndarray:
    """``x`` with the points that barely moved put back, one by one while that breaks nothing.

    The smoothed objective and the solver's tolerance leave fractions of a
    millimetre on points that need not move at all.
    """
    points = x.reshape(-1, 3).copy()
    moved = np.linalg.norm(points - problem.original, axis=1)
    for i in np.argsort(moved):
        if not 0.0 < moved[i] < SNAP_MM:
            continue
        trial = points.copy()
        trial[i] = problem.original[i]
        if problem.constraints(trial.ravel()).min() >= -FEASIBLE_MM:
            points = trial
    return points.ravel()


def _moved(old: np.ndarray, new: np.ndarray) -> tuple[tuple[int, float], ...]:
    """``(index, distance)`` of the points of ``new`` (as many as ``old``) that moved."""
    distance = np.linalg.norm(new - old, axis=1)
    return tuple((int(i), float(distance[i])) for i in np.flatnonzero(distance > MOVED_MM))


__all__ = ["Repair", "repair"]
