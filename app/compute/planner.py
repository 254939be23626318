"""The scene's solver and safety region, kept across edits, answering snapshots (no viser here).

:class:`Planner` keeps the solver of the last path (so an edit reuses the
windows it does not affect, :meth:`scdm.SlidingControlPoints.with_path`) and
the safety region (so moving one point rebuilds only the region blocks that
use it). :meth:`Planner.frame` answers one snapshot: the snake at the head
length, the status of every link, joint and control point, the region and
the obstacles it meets (:mod:`.frames`). :meth:`Planner.analyse` works
through the whole path in small steps (the plots, the duration and the limit
problems listed by control point, :mod:`.problems`) so the compute thread can
interleave it with frames.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Generator, Iterable, Iterator
from typing import TYPE_CHECKING

import numpy as np

from scdm import (
    ControlRegion,
    Problem,
    ScdmError,
    Scene,
    SlidingControlPoints,
    check_body,
    check_region,
)
from scdm.model import control_angles, split_path
from scdm.model.control_points import WORKING_RANGE_HALF_WIDTH
from scdm.safety import stack_shells
from scdm.safety.checks import cores_meeting
from scdm.scp import SCPSolution, Violation

from .frames import COLLIDING, FINE, NEAR, NEAR_FRACTION, OVER, WOUND, Frame, RegionChunk
from .kept import KeptPaths
from .motion import Motion
from .problems import Analysis, ObstacleProblem, group_problems, obstacle_problems, significant

if TYPE_CHECKING:
    from scdm.safety import Shell

CHUNK_BLOCKS = 8
"""Region blocks per displayed mesh chunk (an edit resends at most two chunks)."""


SOLVE_CHUNK = 64
"""Head lengths per solver step of the whole-path analysis (a step takes a few ms)."""


BODY_CHUNK = 24
"""Configurations per collision-check step of the whole-path analysis."""


@dataclasses.dataclass(frozen=True)
class _Shown:
    """The configuration drawn: the snapshot's when valid, else the last valid one."""

    joints: np.ndarray | None
    wound: int
    rotation: float
    link_status: np.ndarray
    joint_status: np.ndarray
    body_hit: np.ndarray


@dataclasses.dataclass(frozen=True)
class _RegionState:
    """The last computed region: for which control points, its chunks and contacts."""

    key: bytes
    chunks: tuple[RegionChunk, ...]
    points: frozenset[int]
    hit: np.ndarray


@dataclasses.dataclass
class _Settled:
    """What one settled path's frame and analysis took to compute (kept for undo and redo)."""

    scp: SlidingControlPoints
    region: ControlRegion | None = None
    region_state: _RegionState | None = None
    chunks: dict[bytes, RegionChunk] | None = None
    contacts: dict[bytes, list[tuple[int, int]]] | None = None
    analysis: Analysis | None = None


class Planner:
    """The scene's solver and safety region, kept across edits for speed.

    Args:
        scene: the loaded scene (robot, obstacles, limits).
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.robot = scene.robot
        self.obstacles = tuple(scene.obstacles)
        self._scp: SlidingControlPoints | None = None
        self._good: SlidingControlPoints | None = None
        self._body_nearest = np.zeros(scene.robot.n_links, dtype=int)
        self._scp_error: str | None = None
        self._scp_error_point: int | None = None
        self._path: np.ndarray | None = None
        # A drag's last frame: its path, the prefix solved (see _drag_solver) and its solver.
        self._drag: tuple[np.ndarray, np.ndarray, SlidingControlPoints] | None = None
        self._region: ControlRegion | None = None
        self._region_held = False
        self._chunks: dict[bytes, RegionChunk] = {}
        self._block_contacts: dict[bytes, list[tuple[int, int]]] = {}
        # The last grown blocks and pieces checked: their corners, margins and contacts.
        self._core_contacts: tuple[np.ndarray, np.ndarray, list[list[int]]] | None = None
        self._region_state = _RegionState(b"", (), frozenset(), np.zeros(len(self.obstacles), bool))
        self._settled: KeptPaths[_Settled] = KeptPaths()
        n = scene.robot.n_links
        self._clearance = np.full(n, math.inf)
        self._shown = _Shown(
            None,
            0,
            0.0,
            np.full(n, FINE),
            np.full(n + 1, FINE),
            np.zeros(len(self.obstacles), bool),
        )

    # -- per-snapshot frame -------------------------------------------------------------------

    def solver(self, path: np.ndarray) -> SlidingControlPoints | None:
        """The solver for ``path`` (reusing the last good one's windows), None if unusable."""
        if self._path is not None and np.array_equal(self._path, path):
            self._path = path
            return self._scp
        if self._restore(path):
            return self._scp
        base = self._scp or self._good
        try:
            if base is not None:
                scp = base.with_path(path)
            else:
                scp = SlidingControlPoints.from_scene(self.scene.with_path(path))
            scp.windows()
            self._scp = self._good = scp
            self._scp_error, self._scp_error_point = None, None
        except ScdmError as exc:
            self._scp, self._scp_error = None, "; ".join(str(p) for p in exc.problems)
            self._scp_error_point = _problem_point(exc.problems)
        self._path = path
        return self._scp

    def _drag_solver(
        self, path: np.ndarray, head: float, length: float
    ) -> SlidingControlPoints | None:
        """A solver of ``path`` up to two lines past the head's, for a drag frame.

        The windows up to the head depend on nothing after it (Algorithm 2
        fills window w from window w - 1 and the head's unit), so this prefix
        answers the head as the whole path does (to rounding, as every edit's
        reuse of windows does), while a drag
        recomputes only the windows from the dragged point to the head, not to
        the path's end (at 100 links and 500 points, most of a drag frame).
        """
        base = self._drag[2] if self._drag is not None else (self._scp or self._good)
        if base is None:
            return self.solver(path)
        steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
        line = int(np.searchsorted(np.cumsum(steps), min(max(head, 0.0), length)))
        prefix = path[: min(line + 3, len(path))]
        if self._drag is not None and np.array_equal(self._drag[1], prefix):
            scp = self._drag[2]
        else:
            try:
                scp = base.with_path(prefix)
                scp.windows()
            except ScdmError as exc:
                self._drag = None
                self._scp_error = "; ".join(str(p) for p in exc.problems)
                self._scp_error_point = _problem_point(exc.problems)
                return None
        self._drag = (path, prefix, scp)
        return scp

    def frame(
        self, path: np.ndarray, head: float, *, version: int, dragging: bool = False
    ) -> Frame:
        """The frame for one snapshot; never raises for a bad path or head length.

        ``dragging`` (a point is being dragged): the snake is solved on the path
        up to the head only (:meth:`_drag_solver`), the same answer at a fraction
        of the cost; the whole path is solved once the drag ends.
        """
        t0 = time.perf_counter()
        length = _path_length(path)
        if not dragging:
            self._drag = None  # the next drag starts from the whole path's solver
        scp = self._drag_solver(path, head, length) if dragging else self.solver(path)
        if scp is None:
            problem = self._scp_error or "unusable path"
            return self._invalid_frame(path, head, version, t0, problem, self._scp_error_point)
        h = float(min(max(head, 0.0), scp.path_length))
        sol = scp.solve(h)
        scp_ms = (time.perf_counter() - t0) * 1e3
        problem, point = _blocking_problem(sol)
        if problem is None:
            joints = sol.joints[0]
            wound = int(sol.wound[0])
            joint_status = self._joint_status(sol, wound)
            self._shown = _Shown(
                joints=joints,
                wound=wound,
                rotation=float(np.nan_to_num(sol.drum_rotation[0])),
                link_status=_link_status(joint_status, self._body_clearance(joints), wound),
                joint_status=joint_status,
                body_hit=self._body_hits(self._clearance),
            )
        shown = self._shown  # the last valid configuration when this one is not
        point_status = self._point_status(path)
        if point is not None and 0 <= point < len(point_status):
            point_status[point] = max(point_status[point], OVER)
        region = self._region_state
        points = _control_points(self._base_points(path), path)
        return Frame(
            version=version,
            path=path,
            head=h,
            path_length=length if scp.path is not path else scp.path_length,
            n_windows=scp.n_windows if scp.path is path else _window_count(path, self.robot),
            scp_ms=scp_ms,
            valid=problem is None,
            problem=problem,
            problem_point=point,
            joints=shown.joints,
            wound=shown.wound,
            drum_rotation=shown.rotation,
            link_status=shown.link_status,
            joint_status=shown.joint_status,
            base_point_status=point_status,
            limit_messages=tuple(str(v) for v in sol.violations if not v.fatal and significant(v))[
                :20
            ],
            region=region.chunks,
            region_current=region.key == points.tobytes(),
            region_points=region.points,
            region_hit=region.hit,
            body_hit=shown.body_hit,
        )

    def with_region(self, frame: Frame, *, dragging: bool = False) -> Frame:
        """``frame`` with the safety region of its path (the slower half of a frame).

        While a point is dragged the region follows it cheaply (the last
        holding region's pieces, its blocks moved with the point); the region
        that holds the new body is built when the drag ends.
        """
        scp = self._scp_for(frame.path)
        if scp is None or frame.region_current:
            return frame
        self._region_state = self._compute_region(frame.path, quick=dragging)
        state = self._region_state
        whole = self._scp if self._path is frame.path else None  # never a drag's prefix
        if self._region_held and whole is not None:
            self._settle(frame.path, whole)
        return dataclasses.replace(
            frame,
            region=state.chunks,
            region_current=True,
            region_points=state.points,
            region_hit=state.hit,
        )

    def _settle(self, path: np.ndarray, scp: SlidingControlPoints) -> None:
        """Keep what ``path`` took (its solver and holding region) for an undo or redo."""
        kept = self._settled.get(path)
        analysis = kept.analysis if kept is not None and kept.scp is scp else None
        self._settled.put(
            path,
            _Settled(
                scp,
                self._region,
                self._region_state,
                self._chunks,
                self._block_contacts,
                analysis,
            ),
        )

    def _restore(self, path: np.ndarray) -> bool:
        """Go back to a settled path: its solver, and its region when it had one built."""
        kept = self._settled.get(path)
        if kept is None:
            return False
        self._scp = self._good = kept.scp
        self._scp_error, self._scp_error_point = None, None
        self._path = path
        if (
            kept.region is not None
            and kept.region_state is not None
            and kept.chunks is not None
            and kept.contacts is not None
        ):
            self._region, self._region_held = kept.region, True
            self._region_state = kept.region_state
            self._chunks, self._block_contacts = kept.chunks, kept.contacts
        return True

    def _invalid_frame(
        self,
        path: np.ndarray,
        head: float,
        version: int,
        t0: float,
        problem: str,
        point: int | None,
    ) -> Frame:
        k = len(path)
        status = np.full(k, FINE)
        if point is not None and 0 <= point < k:
            status[point] = OVER
        return Frame(
            version=version,
            path=path,
            head=float(head),
            path_length=_path_length(path),
            n_windows=0,
            scp_ms=(time.perf_counter() - t0) * 1e3,
            valid=False,
            problem=problem,
            problem_point=point,
            joints=self._shown.joints,
            wound=self._shown.wound,
            drum_rotation=self._shown.rotation,
            link_status=self._shown.link_status,
            joint_status=self._shown.joint_status,
            base_point_status=status,
            limit_messages=(),
            region=self._region_state.chunks,
            region_current=False,
            region_points=frozenset(),
            region_hit=np.zeros(len(self.obstacles), bool),
            body_hit=self._shown.body_hit,
        )

    def _joint_status(self, sol: SCPSolution, wound: int) -> np.ndarray:
        n = self.robot.n_links
        angles = np.abs(sol.joint_angles[0]).max(axis=1)
        status = np.full(n + 1, FINE)
        status[:n] = _grade(angles, self.robot.joint_limit)
        gamma = sol.planning_angles[0]
        status[1:n] = np.maximum(status[1:n], _grade(gamma, self.robot.planning_limit))
        status[:wound] = WOUND
        return status

    def _body_clearance(self, joints: np.ndarray) -> np.ndarray:
        """Clearance (mm) of every link to the nearest obstacle (kept for the hits)."""
        n = self.robot.n_links
        if check_body is None or not self.obstacles:
            self._clearance = np.full(n, math.inf)
            return self._clearance
        report = check_body(joints[None], self.obstacles, diameter=self.robot.link_diameter)
        self._body_nearest = report.nearest[0]
        self._clearance = report.clearance[0]
        return self._clearance

    def _body_hits(self, body: np.ndarray) -> np.ndarray:
        hit = np.zeros(len(self.obstacles), bool)
        colliding = np.flatnonzero(body < 0.0)
        if colliding.size:
            hit[self._body_nearest[colliding]] = True
        return hit

    def _point_status(self, path: np.ndarray) -> np.ndarray:
        """Path control points graded by their control angle against the working range."""
        status = np.full(len(path), FINE)
        if len(path) >= 3:
            deviation = np.abs(control_angles(path) - np.pi)
            status[1:-1] = _grade(deviation, WORKING_RANGE_HALF_WIDTH)
        return status

    # -- the safety region --------------------------------------------------------------------

    def _base_points(self, path: np.ndarray) -> np.ndarray:
        """The base points for ``path`` (fixed by path[0], which no edit moves)."""
        known = self._good or self._scp
        if known is not None and np.array_equal(known.path[0], path[0]):
            return known.base_points
        return self.robot.base_points(path[0])

    def _scp_for(self, path: np.ndarray) -> SlidingControlPoints | None:
        """The solver the last frame of ``path`` used (the whole path's, or a drag's)."""
        if self._path is path:
            return self._scp
        return self._drag[2] if self._drag is not None and self._drag[0] is path else None

    def _compute_region(self, path: np.ndarray, *, quick: bool = False) -> _RegionState:
        """The region's chunks, the obstacles it meets and the path points next to them."""
        region, held = self._updated_region(path, quick=quick)
        points = region.control_points
        # A region that follows a drag is not the final one: keyed apart, it is redone after.
        key = points.tobytes() + (b"" if held else b"~dragging")
        none = np.zeros(len(self.obstacles), bool)
        chunks = self._region_chunks(region, points)
        contacts = self._region_contacts(region, points) + self._piece_contacts(region)
        n = self.robot.n_links
        near = frozenset(line + d - n for _, line in contacts for d in (0, 1))
        hit = none.copy()
        for obstacle, _ in contacts:
            hit[obstacle] = True
        return _RegionState(key, chunks, near, hit)

    def _region_contacts(self, region: ControlRegion, points: np.ndarray) -> list[tuple[int, int]]:
        """(obstacle, control line) of every contact, checking only blocks that changed.

        Contacts are cached per block (keyed by its three control points);
        runs of blocks not in the cache are checked as one small region.
        """
        if not self.obstacles:
            return []
        if region.n_blocks < 4 or len(points) < 3:
            return [
                (c.obstacle_index, c.control_line)
                for c in check_region(region, self.obstacles).contacts
            ]
        keys = _row_keys(points, ((j, j + 3) for j in range(region.n_blocks)))  # C_j..C_j+2
        missing = [j for j, key in enumerate(keys) if key not in self._block_contacts]
        fresh: dict[bytes, list[tuple[int, int]]] = {}
        for first, last in _runs(missing):
            sub = ControlRegion.from_points(points[first : last + 3], diameter=region.diameter)
            found: dict[int, list[tuple[int, int]]] = {j: [] for j in range(first, last + 1)}
            for c in check_region(sub, self.obstacles).contacts:  # lines relative to blocks
                found[c.block + first].append((c.obstacle_index, c.control_line - c.block))
            for j, items in found.items():
                fresh[keys[j]] = items
        old = self._block_contacts
        cache = {key: old[key] if key in old else fresh[key] for key in keys}
        self._block_contacts = cache
        return [(ob, j + d) for j, key in enumerate(keys) for ob, d in cache[key]]

    def _updated_region(self, path: np.ndarray, *, quick: bool) -> tuple[ControlRegion, bool]:
        """The region of ``path``, and whether it holds its body (built for it).

        ``quick`` (a drag in progress): a single moved point moves the blocks
        of the last region and keeps its pieces, which is fast; otherwise the
        region that holds the body is built (on the whole path's solver),
        reusing the previous meshes.
        """
        old, held = self._region, self._region_held
        points = _control_points(self._base_points(path), path)
        if old is not None and np.array_equal(old.control_points, points) and (held or quick):
            return old, held  # a drag's region is not kept once it ends: the holding one is built
        if quick and old is not None and old.control_points.shape == points.shape:
            moved = np.flatnonzero(np.any(old.control_points != points, axis=1))
            if moved.size == 1:
                self._region = old.with_point(int(moved[0]), points[moved[0]])
                self._region_held = False
                return self._region, False
        scp = self.solver(path)
        assert scp is not None  # a frame of this path was valid: so is its solver
        self._region = ControlRegion.holding(scp, diameter=self.robot.link_diameter, previous=old)
        self._region_held = True
        return self._region, True

    def _piece_contacts(self, region: ControlRegion) -> list[tuple[int, int]]:
        """(obstacle, block) where a grown block or a piece meets an obstacle (as
        :func:`~scdm.safety.grown_contacts`), checking only the cores that changed.

        The cores are compared row by row with the last region's (a drag moves
        three blocks and no piece), which costs far less than keying each.
        """
        grown = np.flatnonzero(region.core_margins > 0.0)
        if not self.obstacles or not grown.size:
            return []
        cores, margins = region.cores[grown], region.core_margins[grown]
        last = self._core_contacts
        if last is not None and last[0].shape == cores.shape:
            changed = np.flatnonzero(np.any(last[0] != cores, axis=(1, 2)) | (last[1] != margins))
            met = list(last[2])
            for c, found in zip(
                changed.tolist(), cores_meeting(region, self.obstacles, grown[changed]), strict=True
            ):
                met[c] = found
        else:
            met = cores_meeting(region, self.obstacles, grown)
        self._core_contacts = (cores, margins, met)
        named = region.core_blocks[grown]
        return sorted({(o, int(named[c])) for c, found in enumerate(met) for o in found})

    def _region_chunks(self, region: ControlRegion, points: np.ndarray) -> tuple[RegionChunk, ...]:
        """The region's display chunks, rebuilding only those whose cores changed.

        Blocks are drawn at one subdivision; the pieces, many and small, with a
        coarser (outer) ball. The shells of every changed chunk of a kind are
        built in one batch, then cut into their chunks.
        """
        total = len(region.cores)
        fresh: dict[bytes, RegionChunk] = {}
        keys: list[bytes] = []
        for begin, end, subdivisions in ((0, region.n_blocks, 1), (region.n_blocks, total, 0)):
            spans = [(a, min(a + CHUNK_BLOCKS, end)) for a in range(begin, end, CHUNK_BLOCKS)]
            corners, margins = _row_keys(region.cores, spans), _row_keys(region.core_margins, spans)
            kind = [c + m for c, m in zip(corners, margins, strict=True)]
            keys += kind
            changed = [
                (span, key)
                for span, key in zip(spans, kind, strict=True)
                if key not in self._chunks
            ]
            shells = region.block_shells(
                [j for (a, b), _ in changed for j in range(a, b)], subdivisions=subdivisions
            )
            for (a, b), key in changed:
                fresh[key] = _assembled(key, shells[: b - a])
                shells = shells[b - a :]
            fresh.update((key, self._chunks[key]) for key in kind if key in self._chunks)
        self._chunks = fresh
        return tuple(fresh[key] for key in keys)

    # -- whole-path analysis ------------------------------------------------------------------

    def analyse(self, path: np.ndarray, *, version: int) -> Iterator[Analysis | None]:
        """Analyse the whole path in short steps: yields None between steps, then the result."""
        scp = self.solver(path)
        k = len(path)
        if scp is None:
            yield _failed(version, k, self._scp_error or "unusable path")
            return
        kept = self._settled.get(path)
        if kept is not None and kept.analysis is not None and kept.scp is scp:
            yield dataclasses.replace(kept.analysis, version=version)
            return
        try:
            scene = self.scene.with_path(path)
        except ScdmError as exc:
            yield _failed(version, k, "; ".join(str(p) for p in exc.problems))
            return
        yield None
        heads = np.linspace(0.0, scp.path_length, _sample_count(scp.path_length, scene))
        violations: list[Violation] = []
        joints: list[np.ndarray] = []
        gammas: list[np.ndarray] = []
        for start in range(0, len(heads), SOLVE_CHUNK):
            sol = scp.solve(heads[start : start + SOLVE_CHUNK])
            violations += sol.violations
            joints.append(sol.joints)
            gammas.append(sol.planning_angles)
            yield None
        all_joints = np.concatenate(joints)
        collisions, met = yield from self._path_collisions(all_joints, heads, path)
        motion = Motion(
            t=heads / scene.limits.v_max,
            head_lengths=heads,
            joints=all_joints,
            planning_angles=np.concatenate(gammas),
            source="constant head speed",
        )
        problems = group_problems(violations, all_joints, heads, path, self.robot.n_links)
        status = self._point_status(path)
        for p in problems:
            status[p.index] = max(status[p.index], OVER)
        analysis = Analysis(
            version=version,
            motion=motion,
            error=None,
            problems=problems,
            point_status=status,
            body_collisions=collisions,
            obstacle_problems=met,
        )
        kept = self._settled.get(path)
        if kept is None:
            self._settled.put(path, _Settled(scp, analysis=analysis))
        elif kept.scp is scp:
            kept.analysis = analysis
        yield analysis

    def _path_collisions(
        self, joints: np.ndarray, heads: np.ndarray, path: np.ndarray
    ) -> Generator[None, None, tuple[int, tuple[ObstacleProblem, ...]]]:
        """The sampled configurations where a link meets an obstacle, and which, in short steps."""
        ok = np.isfinite(joints).all(axis=(1, 2))
        if check_body is None or not self.obstacles or not ok.any():
            return 0, ()
        count = 0
        good, good_heads = joints[ok], heads[ok]
        clearance, nearest = [], []
        for start in range(0, len(good), BODY_CHUNK):
            report = check_body(
                good[start : start + BODY_CHUNK], self.obstacles, diameter=self.robot.link_diameter
            )
            count += int(report.collision.any(axis=1).sum())
            clearance.append(report.clearance)
            nearest.append(report.nearest)
            yield None
        met = obstacle_problems(
            good,
            good_heads,
            np.concatenate(clearance),
            np.concatenate(nearest),
            path,
            tuple(ob.name for ob in self.obstacles),
        )
        return count, met


def _path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def _control_points(base_points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """The whole control sequence, as :attr:`SlidingControlPoints.control_points`."""
    return np.vstack([base_points, path[1:]])


def _row_keys(array: np.ndarray, spans: Iterable[tuple[int, int]]) -> list[bytes]:
    """``[array[a:b].tobytes() for a, b in spans]``, cut from one copy of the array's bytes.

    A region's keys are its rows' bytes; slicing one buffer costs a tenth of a
    ``tobytes`` per row, and over 1,500 cores that was most of the keying.
    """
    data = np.ascontiguousarray(array).tobytes()
    size = array[0].nbytes if len(array) else 0
    return [data[a * size : b * size] for a, b in spans]


def _window_count(path: np.ndarray, robot: object) -> int:
    return int(split_path(path, robot.link_length)[0].shape[0] - 1)  # type: ignore[attr-defined]


def _runs(indices: list[int]) -> list[tuple[int, int]]:
    """Consecutive runs ``(first, last)`` of sorted ``indices``."""
    runs: list[tuple[int, int]] = []
    for i in indices:
        if runs and runs[-1][1] == i - 1:
            runs[-1] = (runs[-1][0], i)
        else:
            runs.append((i, i))
    return runs


def _failed(version: int, k: int, error: str) -> Analysis:
    return Analysis(version, None, error, (), np.full(k, FINE), 0)


def _sample_count(length: float, scene: Scene) -> int:
    per_mm = 1.0 / max(scene.robot.link_length / 20.0, 1e-9)
    return int(np.clip(length * per_mm, 50, 2000)) + 1


def _grade(values: np.ndarray, limit: float) -> np.ndarray:
    """Status codes of angles against a limit."""
    out = np.full(values.shape, FINE)
    out[values > NEAR_FRACTION * limit] = NEAR
    out[values > limit + 1e-9] = OVER
    return out


def _link_status(joint_status: np.ndarray, clearance: np.ndarray, wound: int) -> np.ndarray:
    """A link is as bad as its worse end joint, and colliding when it meets an obstacle."""
    ends = np.where(joint_status == WOUND, FINE, joint_status)
    status = np.maximum(ends[:-1], ends[1:])
    links = len(status)
    status[: max(min(wound - 1, links), 0)] = WOUND
    status[clearance < 0.0] = COLLIDING
    return status


def _blocking_problem(sol: SCPSolution) -> tuple[str | None, int | None]:
    """Why the configuration at this head length is not shown, and the point concerned."""
    if not bool(sol.ok[0]):
        fatal = [v for v in sol.violations if v.fatal]
        v = fatal[0] if fatal else None
        return (str(v) if v else "no configuration"), (v.index if v and v.index >= 0 else None)
    for v in sol.violations:
        if v.kind == "control_angle" and significant(v):
            return str(v), v.control_point
    return None, None


def _problem_point(problems: list[Problem]) -> int | None:
    """The path control point the first located problem names (e.g. ``path[5]: repeats ...``)."""
    return next((p.control_point for p in problems if p.control_point is not None), None)


def chunk_mesh(
    region: ControlRegion, start: int, stop: int, key: bytes, *, subdivisions: int = 1
) -> RegionChunk:
    return _assembled(key, region.block_shells(range(start, stop), subdivisions=subdivisions))


def _assembled(key: bytes, shells: list[Shell]) -> RegionChunk:
    """One chunk of the given shells (their vertices stacked, faces renumbered)."""
    return RegionChunk(key, *stack_shells(shells))


__all__ = ["BODY_CHUNK", "CHUNK_BLOCKS", "Planner", "SOLVE_CHUNK", "chunk_mesh"]
