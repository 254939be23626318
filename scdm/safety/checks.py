"""Clearance checks and their reports: the region, the body and the paper's guarantee.

Three checks: the region against the obstacles (:func:`check_region`), the
robot's links against the obstacles (:func:`check_body`), and the paper's
guarantee itself, i.e. whether the links really stay in the region
(:func:`check_body_in_region`). :func:`safety_report` bundles them as JSON.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from scdm.errors import Problem, SceneError
from scdm.safety.kernels import obstacle_signed_distances, segment_clearances
from scdm.safety.region import ControlRegion, as_length
from scdm.scene.obstacles import Obstacle
from scdm.tolerances import SAFETY_TOL

CHECK_PAIRS = 2_000_000
"""(link, obstacle) pairs :func:`check_body` bounds at once (a few tens of MB)."""

# ============================================================================ reports


def _json_float(value: float) -> float | None:
    """A finite float for JSON, or None for an infinite value (no obstacle at all)."""
    return float(value) if math.isfinite(value) else None


@dataclasses.dataclass(frozen=True)
class RegionContact:
    """An obstacle meeting one block of the region.

    Attributes:
        obstacle: Obstacle name.
        obstacle_index: Its index in the obstacle list.
        block: Block j, spanned by control points j, j+1, j+2.
        control_line: The block's control line (j or j+1) nearest the obstacle.
        depth: How far the obstacle enters the block's piece B_j ⊕ ball(r):
            exact for primitives, a lower bound for meshes.
    """

    obstacle: str
    obstacle_index: int
    block: int
    control_line: int
    depth: float

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class RegionReport:
    """Result of :func:`check_region`.

    Attributes:
        contacts: Every (obstacle, block) pair that meets, deepest first.
        min_clearance: Smallest signed clearance between the region and any
            obstacle (negative: minus the largest depth); inf without obstacles.
        nearest_obstacle: Name of the obstacle attaining ``min_clearance``.
        nearest_block: The block attaining it.
        nearest_control_line: That block's control line nearest the obstacle.
    """

    contacts: tuple[RegionContact, ...]
    min_clearance: float
    nearest_obstacle: str | None
    nearest_block: int | None
    nearest_control_line: int | None

    @property
    def clear(self) -> bool:
        """True when no obstacle meets the region."""
        return not self.contacts

    def to_json(self) -> dict[str, Any]:
        return {
            "clear": self.clear,
            "contacts": [contact.to_json() for contact in self.contacts],
            "min_clearance": _json_float(self.min_clearance),
            "nearest_obstacle": self.nearest_obstacle,
            "nearest_block": self.nearest_block,
            "nearest_control_line": self.nearest_control_line,
        }


def check_region(region: ControlRegion, obstacles: Sequence[Obstacle]) -> RegionReport:
    """Check the safety region against the obstacles (Section II-B's condition).

    For each block B_j and obstacle, the clearance is the signed distance
    between the triangle and the obstacle minus r (and minus the margin of a
    piece of :meth:`~scdm.safety.region.ControlRegion.holding`, which counts
    for the block it is named after); it is exact when positive
    and, when negative, minus the obstacle's depth into the piece (exact for
    spheres, capsules and boxes, a lower bound for meshes). The control line
    named for a contact is the one of the block's two lines nearest the
    obstacle.
    """
    if not obstacles:
        return RegionReport((), math.inf, None, None, None)
    clearance = block_clearances(region, obstacles)
    lines = obstacle_signed_distances(region.control_lines, obstacles, segments=True)
    last_line = region.n_control_lines - 1
    first = np.arange(region.n_blocks)
    second = np.minimum(first + 1, last_line)
    nearest_line = np.where(lines[first] <= lines[second], first[:, None], second[:, None])
    hits = np.argwhere(clearance < 0.0)
    contacts = sorted(
        (
            RegionContact(
                obstacle=obstacles[o].name,
                obstacle_index=int(o),
                block=int(j),
                control_line=int(nearest_line[j, o]),
                depth=float(-clearance[j, o]),
            )
            for j, o in hits
        ),
        key=lambda c: (-c.depth, c.block, c.obstacle_index),
    )
    j, o = np.unravel_index(np.argmin(clearance), clearance.shape)
    return RegionReport(
        contacts=tuple(contacts),
        min_clearance=float(clearance[j, o]),
        nearest_obstacle=obstacles[int(o)].name,
        nearest_block=int(j),
        nearest_control_line=int(nearest_line[j, o]),
    )


def block_clearances(region: ControlRegion, obstacles: Sequence[Obstacle]) -> np.ndarray:
    """(n_blocks, O) each block's signed clearance from each obstacle, as :func:`check_region`.

    A piece of a holding region (with its margin) counts for the block it is
    named after.
    """
    cores = obstacle_signed_distances(region.cores, obstacles, segments=False)
    cores -= region.radius + region.core_margins[:, None]
    clearance = np.full((region.n_blocks, len(obstacles)), np.inf)
    np.minimum.at(clearance, region.core_blocks, cores)
    return clearance


def grown_contacts(region: ControlRegion, obstacles: Sequence[Obstacle]) -> list[tuple[int, int]]:
    """(obstacle, block) pairs where a grown block or a piece of the region meets an obstacle.

    The part of :func:`check_region` that goes beyond the paper's blocks (a
    piece counts for the block it is named after), for callers that check
    the plain blocks themselves (the app caches them block by block).
    """
    grown = np.flatnonzero(region.core_margins > 0.0)
    if not obstacles or not grown.size:
        return []
    named = region.core_blocks[grown]
    met = cores_meeting(region, obstacles, grown)
    return sorted({(o, int(named[c])) for c, found in enumerate(met) for o in found})


def cores_meeting(
    region: ControlRegion, obstacles: Sequence[Obstacle], cores: np.ndarray
) -> list[list[int]]:
    """The obstacles each of ``cores`` (indices into ``region.cores``) meets, with its margin.

    One list per core, so a caller can keep them by the core's content (a
    drag moves three blocks and no piece: the rest need no new distances).
    """
    cores = np.asarray(cores, dtype=int)
    if not obstacles or not cores.size:
        return [[] for _ in cores]
    clearance = obstacle_signed_distances(region.cores[cores], obstacles, segments=False)
    clearance -= region.radius + region.core_margins[cores, None]
    met: list[list[int]] = [[] for _ in cores]
    for c, o in np.argwhere(clearance < 0.0):
        met[int(c)].append(int(o))
    return met


def _as_joints(joints: object) -> np.ndarray:
    """Joint points as a finite (T, N+1, 3) array with N >= 1, or SceneError."""
    array = np.asarray(joints, dtype=np.float64)
    if array.ndim == 2:
        array = array[None]
    if array.ndim != 3 or array.shape[2] != 3 or array.shape[1] < 2:
        message = f"must have shape (cycles, links + 1, 3), got {array.shape}"
        raise SceneError([Problem("joints", message)])
    bad = np.argwhere(~np.all(np.isfinite(array), axis=2))
    if len(bad):
        raise SceneError([Problem(f"joints[{t}][{j}]", "must be finite") for t, j in bad[:20]])
    return array


@dataclasses.dataclass(frozen=True)
class BodyContact:
    """A link meeting an obstacle in one control cycle.

    Attributes:
        cycle: Control cycle (row of the joints array).
        link: Link j, between joint points j and j+1 (tail first).
        obstacle: Name of the deepest obstacle it meets.
        depth: Penetration depth (exact for primitives, a lower bound for meshes).
    """

    cycle: int
    link: int
    obstacle: str
    depth: float

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True, eq=False)
class BodyReport:
    """Result of :func:`check_body`.

    Attributes:
        clearance: (T, N) smallest signed clearance of each link to any
            obstacle (negative: minus the penetration depth); inf without obstacles.
        nearest: (T, N) index of the obstacle attaining it (-1 without obstacles).
        obstacle_names: Obstacle names, indexed by ``nearest``.
    """

    clearance: np.ndarray
    nearest: np.ndarray
    obstacle_names: tuple[str, ...]

    @property
    def collision(self) -> np.ndarray:
        """(T, N) mask of links that meet an obstacle."""
        return self.clearance < 0.0

    @property
    def cycle_clearance(self) -> np.ndarray:
        """(T,) smallest clearance of the body per cycle."""
        return self.clearance.min(axis=1)

    @property
    def min_clearance(self) -> float:
        """Smallest clearance over all cycles and links."""
        return float(self.clearance.min()) if self.clearance.size else math.inf

    @property
    def collision_rate(self) -> float:
        """Share of cycles in which some link meets an obstacle (Table I's measure)."""
        return float(self.collision.any(axis=1).mean()) if len(self.clearance) else 0.0

    def contacts(self) -> list[BodyContact]:
        """Every colliding (cycle, link), with its deepest obstacle, in cycle order."""
        return [
            BodyContact(
                int(t),
                int(j),
                self.obstacle_names[self.nearest[t, j]],
                float(-self.clearance[t, j]),
            )
            for t, j in np.argwhere(self.collision)
        ]

    @property
    def first_contact(self) -> BodyContact | None:
        """The deepest contact of the first cycle with any, or None."""
        rows = np.flatnonzero(self.collision.any(axis=1))
        if not len(rows):
            return None
        t = int(rows[0])
        j = int(np.argmin(self.clearance[t]))
        return BodyContact(
            t, j, self.obstacle_names[self.nearest[t, j]], float(-self.clearance[t, j])
        )

    def to_json(self) -> dict[str, Any]:
        first = self.first_contact
        return {
            "clear": not bool(self.collision.any()),
            "min_clearance": _json_float(self.min_clearance),
            "collision_rate": self.collision_rate,
            "first_contact": None if first is None else first.to_json(),
            "contacts": [contact.to_json() for contact in self.contacts()],
            "cycle_clearance": [_json_float(x) for x in self.cycle_clearance],
        }


def check_body(joints: np.ndarray, obstacles: Sequence[Obstacle], *, diameter: float) -> BodyReport:
    """Clearance of every link in every cycle against the obstacles.

    A link is the capsule of radius ``diameter / 2`` around the segment
    between consecutive joint points. Spheres and capsules are handled
    analytically (point-segment, segment-segment), boxes analytically
    (closest features plus the separating axis theorem for the depth), and
    meshes by exact segment-triangle distances to the nearest triangle (found
    through the mesh's bounding-volume hierarchy from
    :data:`~scdm.safety.kernels.BVH_MIN_TRIANGLES` triangles on), with a lower
    bound on the depth inside a watertight mesh. A link-obstacle pair is
    evaluated only where a ball around the obstacle says it could be the
    link's nearest (:func:`~scdm.safety.kernels.segment_clearances`); the
    result is the same as evaluating every pair.

    Args:
        joints: Joint points (T, N+1, 3), tail first, one row per cycle; a
            single configuration (N+1, 3) is accepted as T = 1.
        obstacles: The obstacles.
        diameter: The body's diameter (> 0).
    """
    joints = _as_joints(joints)
    radius = as_length(diameter, "diameter") / 2.0
    cycles, n_links = joints.shape[0], joints.shape[1] - 1
    names = tuple(obstacle.name for obstacle in obstacles)
    if not obstacles:
        return BodyReport(np.full((cycles, n_links), np.inf), np.full((cycles, n_links), -1), names)
    a = joints[:, :-1].reshape(-1, 3)
    b = joints[:, 1:].reshape(-1, 3)
    best = np.empty(len(a))
    nearest = np.empty(len(a), dtype=np.int64)
    # Links are independent: in chunks, so that the (links, obstacles) bounds stay small
    # (4,000,000 links against 1000 obstacles would be 32 GB at once).
    step = max(1, CHECK_PAIRS // len(obstacles))
    for start in range(0, len(a), step):
        sl = slice(start, start + step)
        best[sl], nearest[sl] = segment_clearances(a[sl], b[sl], obstacles, radius=radius)
    return BodyReport(best.reshape(cycles, n_links), nearest.reshape(cycles, n_links), names)


@dataclasses.dataclass(frozen=True)
class RegionExit:
    """A link that leaves the safety region.

    Attributes:
        cycle: Control cycle.
        link: Link index (tail first).
        excess: How far the link's surface reaches out of the region
            (:meth:`ControlRegion.capsule_excess`, >= 0).
    """

    cycle: int
    link: int
    excess: float

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True, eq=False)
class RegionExitReport:
    """Result of :func:`check_body_in_region`.

    Attributes:
        inside: (T, N) links certified inside the region.
        excess: (T, N) how far each uncertified link reaches out (0 for certified).
    """

    inside: np.ndarray
    excess: np.ndarray

    @property
    def all_inside(self) -> bool:
        return bool(self.inside.all())

    @property
    def max_excess(self) -> float:
        return float(self.excess.max()) if self.excess.size else 0.0

    def exits(self) -> list[RegionExit]:
        """Every (cycle, link) not certified inside, in cycle order."""
        return [
            RegionExit(int(t), int(j), float(self.excess[t, j]))
            for t, j in np.argwhere(~self.inside)
        ]

    def to_json(self) -> dict[str, Any]:
        return {
            "all_inside": self.all_inside,
            "max_excess": self.max_excess,
            "exits": [item.to_json() for item in self.exits()],
        }


def check_body_in_region(
    joints: np.ndarray, region: ControlRegion, *, diameter: float, tol: float = SAFETY_TOL
) -> RegionExitReport:
    """Check, rather than assume, that every link stays inside the region.

    Uses :meth:`ControlRegion.contains_capsules` (conservative: a link is
    reported only if it is not certified inside) and, for the reported links,
    :meth:`ControlRegion.capsule_excess` for how far they reach out (clipped at
    0 for a link refused only because it straddles two pieces).

    Args:
        joints: Joint points (T, N+1, 3), tail first.
        region: The control region.
        diameter: The body's diameter; links are capsules of radius diameter / 2.
        tol: Length slack for rounding.
    """
    joints = _as_joints(joints)
    radius = as_length(diameter, "diameter") / 2.0
    a, b = joints[:, :-1].reshape(-1, 3), joints[:, 1:].reshape(-1, 3)
    inside = np.empty(len(a), dtype=bool)
    excess = np.zeros(len(a))
    # In chunks of links, so that the candidate (link, core) pairs stay bounded.
    step = max(1, CHECK_PAIRS // 16)
    for start in range(0, len(a), step):
        sl = slice(start, start + step)
        inside[sl] = region.contains_capsules(a[sl], b[sl], radius, tol=tol)
    out = np.flatnonzero(~inside)
    for start in range(0, len(out), step):
        rows = out[start : start + step]
        excess[rows] = np.maximum(region.capsule_excess(a[rows], b[rows], radius), 0.0)
    shape = joints.shape[:2]
    shape = (shape[0], shape[1] - 1)
    return RegionExitReport(inside.reshape(shape), excess.reshape(shape))


def safety_report(
    *,
    control_points: np.ndarray,
    diameter: float,
    obstacles: Sequence[Obstacle],
    joints: np.ndarray | None = None,
    head_lengths: np.ndarray | None = None,
    free_links: np.ndarray | None = None,
    region: ControlRegion | None = None,
) -> dict[str, Any]:
    """All safety checks of a scene as one JSON-ready dict (for ``scdm check``).

    ``region`` is the region to check (by default the paper's region of
    ``control_points``; ``scdm check`` passes :meth:`ControlRegion.holding`,
    which holds the solver's whole body). ``free_links`` (T, N), when given,
    says which links the containment check applies to.

    Returns:
        ``{"region_collisions": [{"obstacle", "control_line", "depth"}],
        "body_collisions": [{"head_length", "link", "obstacle", "depth"}],
        "body_outside_region": [{"head_length", "link", "excess"}],
        "min_clearance": float | None, "clear": bool}``. Region collisions keep
        the deepest contact per (obstacle, control line). Body entries are one
        per colliding (cycle, link) with its deepest obstacle; ``head_length``
        is ``head_lengths[cycle]``, or the cycle index when not given.
        ``min_clearance`` is the smallest clearance of the region and, when
        joints are given, of the body (None without obstacles).

    Raises:
        SceneError: For malformed control points, diameter, joints or head lengths.
    """
    if region is None:
        region = ControlRegion.from_points(control_points, diameter=diameter)
    report = check_region(region, obstacles)
    deepest: dict[tuple[str, int], float] = {}
    for contact in report.contacts:
        key = (contact.obstacle, contact.control_line)
        deepest[key] = max(deepest.get(key, 0.0), contact.depth)
    region_collisions = [
        {"obstacle": name, "control_line": line, "depth": depth}
        for (name, line), depth in sorted(deepest.items(), key=lambda kv: (kv[0][1], -kv[1]))
    ]
    body_collisions: list[dict[str, Any]] = []
    outside: list[dict[str, Any]] = []
    min_clearance = report.min_clearance
    if joints is not None:
        joints = _as_joints(joints)
        labels = _head_labels(head_lengths, len(joints))
        body = check_body(joints, obstacles, diameter=diameter)
        body_collisions = [
            {
                "head_length": labels[c.cycle],
                "link": c.link,
                "obstacle": c.obstacle,
                "depth": c.depth,
            }
            for c in body.contacts()
        ]
        exits = check_body_in_region(joints, region, diameter=diameter)
        outside = [
            {"head_length": labels[e.cycle], "link": e.link, "excess": e.excess}
            for e in exits.exits()
            if free_links is None or free_links[e.cycle, e.link]
        ]
        min_clearance = min(min_clearance, body.min_clearance)
    return {
        "region_collisions": region_collisions,
        "body_collisions": body_collisions,
        "body_outside_region": outside,
        "min_clearance": _json_float(min_clearance),
        "clear": not (region_collisions or body_collisions or outside),
    }


def _head_labels(head_lengths: ArrayLike | None, cycles: int) -> list[float] | list[int]:
    """Per-cycle labels: the head sliding lengths, or the cycle indices."""
    if head_lengths is None:
        return list(range(cycles))
    values = np.asarray(head_lengths, dtype=np.float64).ravel()
    if len(values) != cycles or not np.all(np.isfinite(values)):
        message = (
            f"must be {cycles} finite numbers, one per cycle, got shape {np.shape(head_lengths)}"
        )
        raise SceneError([Problem("head_lengths", message)])
    return [float(x) for x in values]


__all__ = [
    "BodyContact",
    "block_clearances",
    "BodyReport",
    "RegionContact",
    "RegionExit",
    "RegionExitReport",
    "RegionReport",
    "check_body",
    "check_body_in_region",
    "check_region",
    "cores_meeting",
    "grown_contacts",
    "safety_report",
]
