"""The SCP solver object: windows once per control-point set, answers for any head lengths."""

from __future__ import annotations

import dataclasses
import functools
import math
import operator
from collections.abc import Callable, Iterable
from itertools import repeat
from typing import Literal, overload

import numpy as np

from scdm.errors import Problem, SolverError
from scdm.model.control_points import WORKING_RANGE_HALF_WIDTH, control_angles, split_path
from scdm.model.kinematics import inverse_kinematics
from scdm.model.planning_angle import planning_angles_from_joints
from scdm.scene.robot import DrumBase, PointsBase, Robot
from scdm.scp.windows import (
    Answer,
    KnownTail,
    Query,
    Windows,
    _concat_windows,
    compute_windows,
    validate_lengths,
)
from scdm.tolerances import ANGLE_TOL, LENGTH_RTOL, SPACING_RTOL

ViolationKind = Literal[
    "out_of_range", "off_control_line", "drum", "control_angle", "planning_angle", "joint_angle"
]


@dataclasses.dataclass(frozen=True, slots=True)
class Violation:
    """A limit broken, or a reason a head length could not be answered.

    Attributes:
        kind: what broke. ``out_of_range``, ``off_control_line`` and ``drum``
            mean no configuration exists; the others are limits.
        head_length: the head sliding length concerned (mm).
        where: the control point or joint concerned, in words.
        index: its index (control point index in the scene's path, or joint).
        value: the offending value (degrees for angles, mm for lengths).
        limit: the limit it breaks, in the same unit.
        control_point: the path control point concerned (the one ``where``
            names), or None (a base point, a joint, the drum).
    """

    kind: ViolationKind
    head_length: float
    where: str
    index: int
    value: float
    limit: float
    control_point: int | None = None

    @property
    def fatal(self) -> bool:
        """True when no configuration exists (not merely a limit broken)."""
        return self.kind in ("out_of_range", "off_control_line", "drum")

    @property
    def excess(self) -> float:
        """How far past the limit (degrees or mm); larger is worse."""
        if self.kind == "control_angle":
            return abs(self.value - 180.0) - self.limit
        return self.value - self.limit

    def __str__(self) -> str:
        text = {
            "out_of_range": "head length outside the path [0, {limit:.3f}]",
            "off_control_line": "no exact configuration: tau {value:.4f} leaves [0, 1]",
            "drum": "the wound body cannot be closed on the drum",
            "control_angle": "control angle {value:.4f} deg, {dev:.4f} from 180, outside the "
            "working range 180 +- {limit:.1f}",
            "planning_angle": "planning angle {value:.2f} deg over the limit {limit:.1f}",
            "joint_angle": "joint angle {value:.2f} deg over the limit {limit:.1f}",
        }[self.kind].format(value=self.value, limit=self.limit, dev=abs(self.value - 180.0))
        return f"L_H={self.head_length:.3f}: {self.where}: {text}"


@dataclasses.dataclass(frozen=True)
class SCPSolution:
    """Joint points and diagnostics for a batch of head sliding lengths.

    Attributes:
        head_lengths: (T,) the lengths asked for (mm).
        joints: (T, N + 1, 3) joint points, tail first; NaN where not ok.
        ok: (T,) a configuration exists (limits may still be broken).
        window: (T,) index of the sliding window that answered.
        head_factor: (T,) tau_{N_J}, the head unit's sliding factor.
        taus: (T, N + 1) every joint's interpolation coefficient.
        control_angles: (T, N) control angles of the window (rad, Eq. 5).
        planning_angles: (T, N - 1) gamma at each interior joint (rad, Eq. 14).
        joint_angles: (T, N, 2) (alpha, beta) of every joint (rad, Eq. 3).
        drum_rotation: (T,) drum rotation since L_H = 0 (rad); NaN for a feeder
            and in raw mode.
        wound: (T,) joints still on the drum.
        violations: every problem found, in head-length order (see the property).
    """

    head_lengths: np.ndarray
    joints: np.ndarray
    ok: np.ndarray
    window: np.ndarray
    head_factor: np.ndarray
    taus: np.ndarray
    control_angles: np.ndarray
    planning_angles: np.ndarray
    joint_angles: np.ndarray
    drum_rotation: np.ndarray
    wound: np.ndarray
    _describe: Callable[[], list[Violation]] = dataclasses.field(repr=False, compare=False)

    @functools.cached_property
    def violations(self) -> list[Violation]:
        """Every problem found, in head-length order.

        :meth:`SlidingControlPoints.solve` finds them for the whole batch at
        once; the Violation objects are made on first use and then kept. There
        are about two per sample on the demo, and making them costs more than
        the rest of ``solve()``, which callers that only want the joints or
        angles (locating the robot, the safety spans, the app's motion) should
        not pay for.
        """
        return self._describe()


class SlidingControlPoints:
    """Exact SCP follow-the-leader solver for one set of control points (Algorithm 2).

    Build it with :meth:`from_scene` or directly from base points, path
    points and the link length; answer head sliding lengths with
    :meth:`follow` (joint points only, fast) or :meth:`solve` (with
    diagnostics). The windows are computed once; :meth:`with_path` reuses
    the windows an edit does not affect.

    Args:
        base_points: (N + 1, 3) base control points, tail first.
        path_points: (K, 3) path control points. If the first one is not the
            last base point, the last base point is taken as ``path[0]``
            (so both the scene's and the reference solver's conventions work).
        link_length: L (mm).
        drum: the drum the base points lie on, to keep wound joints on it.
        robot: the robot, for limits and joint angles (optional).
    """

    def __init__(
        self,
        base_points: np.ndarray,
        path_points: np.ndarray,
        link_length: float,
        *,
        drum: DrumBase | None = None,
        robot: Robot | None = None,
        _reuse: SlidingControlPoints | None = None,
    ) -> None:
        base = np.asarray(base_points, dtype=float)
        path = np.asarray(path_points, dtype=float)
        if path.ndim != 2 or path.shape[1] != 3 or len(path) < 1:
            raise SolverError(Problem("path", f"need a (K, 3) array of points, got {path.shape}"))
        if not np.array_equal(path[0], base[-1]):
            path = np.vstack([base[-1:], path])
        self.base_points = base
        self.path = path
        self.link_length = float(link_length)
        self.drum = drum
        self.robot = robot
        self.n_links = base.shape[0] - 1
        self._problems = _check_inputs(base, path, self.link_length)
        if self._problems:
            raise SolverError(self._problems)
        self.split, self.split_source = split_path(path, self.link_length)
        # Fixed per solver (an edit builds a new one, see with_path), so computed once here
        # rather than per call: follow(float) would otherwise spend a third of its time on it.
        steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
        self._path_length = float(steps.sum())
        self._length_tol = LENGTH_RTOL * max(self._path_length, 1.0)
        # Arc length along the control sequence (base points, then the path), the head's
        # start at 0: where describe_window_point finds the control point to blame.
        self._sequence_arcs = np.concatenate(
            [np.arange(-self.n_links, 0) * self.link_length, [0.0], np.cumsum(steps)]
        )
        self._names: list[str] | None = None
        self._windows: dict[bool, Windows] = {}
        self._queries: dict[bool, Query] = {}
        if _reuse is not None:
            self._windows = _reused_windows(self, _reuse)

    @classmethod
    def from_scene(cls, scene: object) -> SlidingControlPoints:
        """The solver for a :class:`scdm.Scene` (its robot, base and path)."""
        robot: Robot = scene.robot  # type: ignore[attr-defined]
        path = np.asarray(scene.path, dtype=float)  # type: ignore[attr-defined]
        drum = robot.base if isinstance(robot.base, DrumBase) else None
        return cls(robot.base_points(path[0]), path, robot.link_length, drum=drum, robot=robot)

    # -- windows -------------------------------------------------------------------------

    def windows(self, *, raw: bool = False) -> Windows:
        """The sliding windows (computed on first use, then cached)."""
        del raw  # one set of windows serves both: the drum step comes after Algorithm 2
        if not self._windows:
            self._windows[True] = compute_windows(self.base_points, self.path, self.link_length)
        return self._windows[True]

    @property
    def path_length(self) -> float:
        """Arc length of the path polyline (mm): the largest head sliding length."""
        return self._path_length

    @property
    def n_windows(self) -> int:
        return self.split.shape[0] - 1

    @property
    def control_points(self) -> np.ndarray:
        """The whole control sequence, base points then path[1:] ((N + K, 3))."""
        return np.vstack([self.base_points, self.path[1:]])

    def with_path(self, path_points: np.ndarray) -> SlidingControlPoints:
        """A solver for an edited path, reusing every window that comes before the edit.

        Raises:
            SolverError: the edit moves path[0], where the base ends (build a
                new solver from the robot for that).
        """
        path = np.asarray(path_points, dtype=float)
        if path.ndim != 2 or path.shape[1] != 3 or not np.array_equal(path[0], self.path[0]):
            raise SolverError(Problem("path[0]", "an edit must keep path[0], where the base ends"))
        return SlidingControlPoints(
            self.base_points,
            path,
            self.link_length,
            drum=self.drum,
            robot=self.robot,
            _reuse=self,
        )

    # -- answers -------------------------------------------------------------------------

    @overload
    def follow(self, head_lengths: float, *, raw: bool = False) -> np.ndarray: ...
    @overload
    def follow(self, head_lengths: np.ndarray, *, raw: bool = False) -> np.ndarray: ...

    def follow(self, head_lengths: float | np.ndarray, *, raw: bool = False) -> np.ndarray:
        """Joint points for head sliding lengths: (N + 1, 3) for a scalar, (T, N + 1, 3) for (T,).

        Raises:
            SolverError: a length is outside the path, or no exact configuration
                exists; the message names the length and the control point.
        """
        if isinstance(head_lengths, _PLAIN_SCALARS) or np.ndim(head_lengths) == 0:
            # One length (a controller's period, Table I's rows): plain floats, no arrays.
            h0 = float(head_lengths)
            top, tol = self._path_length, self._length_tol
            if -tol <= h0 <= top + tol:
                query = self._queries.get(raw or self.drum is None) or self.query(raw=raw)
                joints = query.single(min(max(h0, 0.0), top))
                if joints is not None:
                    return joints
        h = np.asarray(head_lengths, dtype=float)
        flat = np.atleast_1d(h).ravel()
        result = self._answer(flat, raw=raw)
        if not (result.valid.all() and result.drum_feasible.all()):
            fatal = [v for v in self.solve(flat, raw=raw).violations if v.fatal]
            problems = [Problem("head_lengths", str(v)) for v in fatal[:5]]
            if len(fatal) > 5:
                problems.append(Problem("head_lengths", f"... and {len(fatal) - 5} more"))
            raise SolverError(problems)
        return result.joints.reshape(h.shape + result.joints.shape[1:])

    def query(self, *, raw: bool = False) -> Query:
        """The prepared answerer for the (raw or physical) windows."""
        key = raw or self.drum is None
        if key not in self._queries:
            self._queries[key] = Query(
                self.windows(raw=raw),
                self.link_length,
                drum=None if key else self.drum,
                exit_point=self.path[0],
            )
        return self._queries[key]

    def _answer(self, h: np.ndarray, *, raw: bool) -> Answer:
        inside = validate_lengths(h, self.path_length)
        if not inside.all():
            raise SolverError(
                [
                    Problem(
                        "head_lengths", f"L_H={x:g} is outside the path [0, {self.path_length:.3f}]"
                    )
                    for x in h[~inside][:5]
                ]
            )
        return self.query(raw=raw).batch(np.clip(h, 0.0, self.path_length))

    def solve(self, head_lengths: float | np.ndarray, *, raw: bool = False) -> SCPSolution:
        """Joint points with diagnostics and every limit broken, never raising for bad lengths."""
        h = np.atleast_1d(np.asarray(head_lengths, dtype=float)).ravel()
        inside = validate_lengths(h, self.path_length)
        res = self._answer(np.where(inside, h, 0.0), raw=raw)
        windows = self.windows(raw=raw)
        ok = inside & res.valid & res.drum_feasible
        joints = np.where(ok[:, None, None], res.joints, np.nan)
        theta = windows.theta_at(res.window)
        gamma = planning_angles_from_joints(res.joints)
        angles = inverse_kinematics(res.joints, base_rotation=self.tail_frames(res.drum_rotation))
        describe = self._violations(h, inside, res, theta, gamma, angles, raw=raw)
        return SCPSolution(
            head_lengths=h,
            joints=joints,
            ok=ok,
            window=res.window,
            head_factor=res.taus[:, -1],
            taus=res.taus,
            control_angles=theta,
            planning_angles=gamma,
            joint_angles=angles,
            drum_rotation=res.drum_rotation,
            wound=res.wound,
            _describe=describe,
        )

    def tail_frames(self, drum_rotation: np.ndarray) -> np.ndarray:
        """Tail frame T_1 (columns x, y, z) per sample, (T, 3, 3): turned with the drum.

        ``drum_rotation`` (T,) as in :attr:`SCPSolution.drum_rotation`; NaN
        (a feeder, or raw mode) keeps the starting frame.
        """
        robot = self.robot or Robot(
            n_links=self.n_links,
            link_length=self.link_length,
            link_diameter=0.0,
            base=self.drum if self.drum else PointsBase(self.base_points),
        )
        frame0 = robot.initial_tail_frame(self.base_points)
        rotation = np.asarray(drum_rotation, dtype=float)
        if self.drum is None or np.isnan(rotation).all():
            return np.broadcast_to(frame0, rotation.shape + (3, 3)).copy()
        return self.drum.rotation_matrix(np.nan_to_num(rotation)) @ frame0

    # -- diagnostics ---------------------------------------------------------------------

    def describe_window_point(
        self, window: int, point: int, *, raw: bool = False
    ) -> tuple[str, int, int | None]:
        """Name the scene control point nearest to a window's control point.

        Returns ``(name, index, control_point)``: the index among the base
        points or the path control points, and the path control point's index
        again when it is one (None for a base point).

        When window ``window`` starts, the body lies along the control
        sequence (base points, then the path) with the head at the window's
        start length, so its window point ``point`` sits about
        ``(N - point) L`` behind the head along that sequence. The nearest
        base point or path control point there is the one a limit is blamed
        on ("near path control point 3").
        """
        i = int(self._nearest_points(np.array([window]), np.array([point]), raw=raw)[0])
        n = self.n_links
        if i < n:
            return f"base point {i}", i, None
        return f"path control point {i - n}", i - n, i - n

    def _nearest_points(self, window: np.ndarray, point: np.ndarray, *, raw: bool) -> np.ndarray:
        """:meth:`describe_window_point` for many (window, point) pairs at once.

        Returns the index in the control sequence (base points, then the path
        control points from path[0]) nearest to each pair; ties go to the lower
        index, as an argmin over all of them would.
        """
        n, big_l = self.n_links, self.link_length
        arcs = self._sequence_arcs
        x = self.windows(raw=raw).x_start[window] - (n - point) * big_l
        # The arcs rise strictly (repeated points are refused), so the nearest is one of
        # the two that bracket x: a search instead of a (V, K) table of distances.
        hi = np.clip(np.searchsorted(arcs, x, side="left"), 1, len(arcs) - 1)
        lo = hi - 1
        return np.where(np.abs(arcs[lo] - x) <= np.abs(arcs[hi] - x), lo, hi)

    def _point_names(self) -> list[str]:
        """The name of every control-sequence point, as describe_window_point gives it."""
        if self._names is None:
            n = self.n_links
            self._names = [f"base point {i}" for i in range(n)] + [
                f"path control point {k}" for k in range(len(self.path))
            ]
        return self._names

    def _violations(
        self,
        h: np.ndarray,
        inside: np.ndarray,
        res: Answer,
        theta: np.ndarray,
        gamma: np.ndarray,
        angles: np.ndarray,
        *,
        raw: bool,
    ) -> Callable[[], list[Violation]]:
        """Find every violation now, for all samples at once; return what describes them.

        Finding (which samples, joints and control points, what values) is
        numpy on the whole batch and holds only fresh arrays, so later edits of
        the solution's arrays change nothing. Describing makes the Violation
        objects, the kinds in a fixed order, stably sorted by head length (so
        violations at one length keep that order).
        """
        joint_limit = self.robot.joint_limit if self.robot else math.radians(30.0)
        plan_limit = self.robot.planning_limit if self.robot else joint_limit
        n = self.n_links

        def near(t: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            """The control point nearest window ``res.window[t]``'s ``point``.

            Returns its index in the control sequence, among the base or the path
            points, and as a path control point (-1: a base point).
            """
            i = self._nearest_points(res.window[t], point, raw=raw)
            path = i >= n
            return i, np.where(path, i - n, i), np.where(path, i - n, -1)

        t = np.flatnonzero(~inside)
        found = [
            _Found("out_of_range", h[t], np.full(t.size, -1), h[t], self.path_length, where="head")
        ]
        t = np.flatnonzero(inside & ~res.valid)
        j = res.bad_joint[t]
        i, index, point = near(t, j + 1)
        value = res.taus[t, j]
        found.append(
            _Found("off_control_line", h[t], index, value, 1.0, joint=j, near=i, point=point)
        )
        t = np.flatnonzero(inside & ~res.drum_feasible)
        found.append(_Found("drum", h[t], res.wound[t], np.zeros(t.size), 0.0, where="drum"))
        used = np.arange(n)[None, :] >= (0 if raw else res.wound[:, None])
        dev = np.abs(theta - np.pi)
        t, j = np.nonzero(inside[:, None] & used & (dev > WORKING_RANGE_HALF_WIDTH + ANGLE_TOL))
        limit = math.degrees(WORKING_RANGE_HALF_WIDTH)
        value = np.degrees(theta[t, j])
        i, index, point = near(t, j + 1)
        found.append(_Found("control_angle", h[t], index, value, limit, near=i, point=point))
        t, j = np.nonzero(inside[:, None] & (gamma > plan_limit + ANGLE_TOL))
        value, limit = np.degrees(gamma[t, j]), math.degrees(plan_limit)
        found.append(_Found("planning_angle", h[t], j + 1, value, limit, joint=j + 1))
        over = np.abs(angles).max(axis=2)
        if raw:
            # Without the drum step the tail frame does not turn with the drum, so joint 0's
            # angles are measured against the starting frame and mean nothing.
            over[:, 0] = 0.0
        t, j = np.nonzero(inside[:, None] & (over > joint_limit + ANGLE_TOL))
        value, limit = np.degrees(over[t, j]), math.degrees(joint_limit)
        found.append(_Found("joint_angle", h[t], j, value, limit, joint=j))
        return functools.partial(_describe, found, self._point_names())


@dataclasses.dataclass(frozen=True)
class _Found:
    """Violations of one kind, found for a batch: one entry per violation in each array.

    ``where`` is a fixed text, else built from ``joint`` ("joint j"), ``near``
    (the nearest control-sequence point's name) or both ("joint j near ...").
    ``point`` is the path control point, -1 for none. Values are already in
    their unit (np.degrees multiplies by the same 180 / pi as math.degrees).
    """

    kind: ViolationKind
    heads: np.ndarray
    index: np.ndarray
    value: np.ndarray
    limit: float
    where: str | None = None
    joint: np.ndarray | None = None
    near: np.ndarray | None = None
    point: np.ndarray | None = None

    def violations(self, names: list[str]) -> list[Violation]:
        """The Violations, by one map (no per-item bytecode but the where texts')."""
        joints = self.joint.tolist() if self.joint is not None else None
        nears = self.near.tolist() if self.near is not None else None
        where: Iterable[str]
        if self.where is not None:
            where = repeat(self.where)
        elif joints is not None and nears is not None:
            where = [f"joint {j} near {names[i]}" for j, i in zip(joints, nears, strict=True)]
        elif nears is not None:
            where = map(names.__getitem__, nears)
        else:
            assert joints is not None
            where = [f"joint {j}" for j in joints]
        point: Iterable[int | None] = repeat(None)
        if self.point is not None:
            point = [None if p < 0 else p for p in self.point.tolist()]
        columns = (self.heads.tolist(), where, self.index.tolist(), self.value.tolist())
        return list(map(_violation, repeat(self.kind), *columns, repeat(self.limit), point))


def _describe(found: list[_Found], names: list[str]) -> list[Violation]:
    """All violations found, stably sorted by head length (see ``_violations``)."""
    out = [v for f in found for v in f.violations(names)]
    keys = np.concatenate([f.heads for f in found])
    if np.isnan(keys).any():
        out.sort(key=_head_length)  # NaN keys: keep list.sort's order exactly
        return out
    # A stable sort by head length, as list.sort(key=head_length) did, without a key call
    # per violation.
    return list(map(out.__getitem__, np.argsort(keys, kind="stable").tolist()))


_head_length = operator.attrgetter("head_length")
_PLAIN_SCALARS = (float, int)  # a tuple: isinstance with a float | int union costs 4 times more
_SET = tuple(getattr(Violation, f.name).__set__ for f in dataclasses.fields(Violation))


def _violation(
    kind: ViolationKind,
    head_length: float,
    where: str,
    index: int,
    value: float,
    limit: float,
    control_point: int | None = None,
) -> Violation:
    """``Violation(...)`` without the frozen dataclass's ``object.__setattr__`` per field.

    solve() builds one per limit broken (about two per sample on the demo), and
    the generated ``__init__`` was most of their cost. Setting the slots
    through their descriptors gives the same instance (equal, hashable,
    frozen) at half the cost.
    """
    v = object.__new__(Violation)
    s_kind, s_head, s_where, s_index, s_value, s_limit, s_point = _SET
    s_kind(v, kind)
    s_head(v, head_length)
    s_where(v, where)
    s_index(v, index)
    s_value(v, value)
    s_limit(v, limit)
    s_point(v, control_point)
    return v


def _check_inputs(base: np.ndarray, path: np.ndarray, link_length: float) -> list[Problem]:
    problems: list[Problem] = []
    if not (math.isfinite(link_length) and link_length > 0):
        return [Problem("link_length", f"must be a positive number, got {link_length!r}")]
    if base.ndim != 2 or base.shape[1] != 3 or base.shape[0] < 2:
        return [Problem("base_points", f"need an (N + 1, 3) array with N >= 1, got {base.shape}")]
    if path.shape[0] < 2:
        problems.append(Problem("path", "needs at least two points (a start and one more)"))
    for name, arr in (("base_points", base), ("path", path)):
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        problems += [Problem((name, int(i)), "has a NaN or infinite coordinate") for i in bad]
    if problems:
        return problems
    gaps = np.linalg.norm(np.diff(base, axis=0), axis=1)
    for i in np.flatnonzero(np.abs(gaps - link_length) > SPACING_RTOL * link_length):
        problems.append(
            Problem(
                ("base_points", int(i) + 1),
                f"is {gaps[i]:.6f} mm from the previous one; base points must be "
                f"one link length ({link_length} mm) apart",
            )
        )
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    for i in np.flatnonzero(steps <= LENGTH_RTOL * link_length):
        problems.append(Problem(("path", int(i) + 1), "repeats the previous control point"))
    return problems


def _reused_windows(new: SlidingControlPoints, old: SlidingControlPoints) -> dict[bool, Windows]:
    """Windows of ``new`` that reuse ``old``'s up to the first control line an edit changed."""
    if not np.array_equal(new.base_points, old.base_points) or not old._windows:
        return {}
    a, b = old.path, new.path
    k = min(len(a), len(b))
    differ = np.flatnonzero(~np.all(a[:k] == b[:k], axis=1))
    first_point = int(differ[0]) if differ.size else k
    if first_point == k and len(a) == len(b):
        return dict(old._windows)
    line = max(0, first_point - 1)  # moving point i changes lines i - 1 and i
    win = old._windows[True]
    w0 = int(np.searchsorted(win.source, line, side="left"))
    if w0 == 0:
        return {}
    prefix = _prefix(win, w0)
    if line >= len(b) - 1:
        return {True: prefix}
    rest = compute_windows(
        prefix.final,
        b[line:],
        new.link_length,
        x0=float(win.x_end[w0 - 1]),
        first_segment=line,
        known=_known_tail(win, a, b),
    )
    return {True: _concat_windows([prefix, rest], rest.final)}


def _known_tail(win: Windows, old_path: np.ndarray, new_path: np.ndarray) -> KnownTail | None:
    """``win``'s windows on the control lines after the last one an edit changed, if any.

    The new path's points from some index on must be the old path's, at the
    same index, one apart (a point inserted or deleted) or at the same
    distance from the end; the new path may end before the old one (a drag's
    prefix).
    """
    best: tuple[int, int] | None = None
    for shift in {0, 1, -1, len(old_path) - len(new_path)}:
        first = _unchanged_from(old_path, new_path, shift)
        if first < len(new_path) - 1 and (best is None or first < best[0]):
            best = (first, shift)
    if best is None:
        return None
    line, shift = best  # lines line, line + 1, ... of the new path are the old lines + shift
    w_first = int(np.searchsorted(win.source, line + shift, side="left"))
    w_end = int(np.searchsorted(win.source, len(new_path) - 1 + shift, side="left"))
    if w_end <= w_first:
        return None
    final = win.control[w_end, :-1] if w_end < len(win.x_end) else win.final
    return KnownTail(line, win.control[w_first:w_end], win.cos_theta[w_first:w_end], final)


def _unchanged_from(old_path: np.ndarray, new_path: np.ndarray, shift: int) -> int:
    """The least i with new_path[i:] equal to old_path[i + shift:][: len(new_path) - i]."""
    k = len(new_path)
    lo = max(0, -shift)
    if k + shift > len(old_path) or lo >= k:
        return k
    same = np.all(new_path[lo:] == old_path[lo + shift : k + shift], axis=1)
    differ = np.flatnonzero(~same)
    return lo + (int(differ[-1]) + 1 if differ.size else 0)


def _prefix(win: Windows, count: int) -> Windows:
    final = win.control[count, :-1] if count < len(win.x_end) else win.final
    return Windows(
        win.control[:count],
        win.cos_theta[:count],
        win.x_start[:count],
        win.x_end[:count],
        final,
        win.source[:count],
    )


__all__ = ["SCPSolution", "SlidingControlPoints", "Violation", "control_angles"]
