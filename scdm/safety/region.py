"""The control region of Section II-B (:class:`ControlRegion`).

The paper (Section II-B) plans the body's motion inside a safety region made of
the control points: joint points are interpolated on the control lines
(Eq. 4), so each link is a chord between two neighbouring control lines and,
swept by the segment's radius, stays inside "the central triangular block
formed by stretching the control lines symmetrically along their normal
direction by d_max" and "the cylindrical sections with a diameter of d_max".
If that region meets no obstacle, no intermediate motion collides. This module
implements that region exactly; :mod:`scdm.safety.checks` checks it, and the
body, against the obstacles.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import math
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal, TypeAlias

import numpy as np

from scdm.errors import Problem, SceneError
from scdm.safety.kernels import (
    BATCH_PAIRS,
    DENSE_BLOCKS,
    dot,
    flatten_ball_query,
    loosen,
    pairwise_min,
    point_triangle_distance,
    rowwise,
    safe_div,
)
from scdm.tolerances import SAFETY_TOL

if TYPE_CHECKING:
    import trimesh
    from scipy.spatial import KDTree

    from scdm.safety.holding import Sweep
    from scdm.scp.solver import SlidingControlPoints

# ============================================================================ the region

ShellKey: TypeAlias = tuple[bytes, float, int, str]
"""A shell's cache key: the core's corners (bytes), its ball radius, subdivisions and fit."""

_Tier: TypeAlias = "tuple[np.ndarray, float, KDTree]"
"""Block indices of one radius tier, its largest radius and a KD-tree over their centres."""

RADIUS_TIER = 4.0
"""Blocks whose bounding radii lie within this factor share a candidate search (a tier)."""
TIER_FLOOR = 1e-6
"""Radii below this (mm) count as this when grouping tiers (degenerate blocks)."""

RECENT_SHELLS = 128
"""Shells a family of regions keeps beyond those in use (a few hundred kB to a few MB).

Enough for the last few dozen frames of a drag (each moves at most three
blocks), so dragging a point back to where it was reuses its shells."""


@dataclasses.dataclass(frozen=True, eq=False)
class Shell:
    """One core's closed convex shell: its vertices and faces, a trimesh made on demand.

    The app draws shells by the hundred after every edit and needs only their
    arrays; building a ``trimesh.Trimesh`` for each was a quarter of the
    region's redraw when a drag ended at 100 links.
    """

    vertices: np.ndarray
    faces: np.ndarray

    @functools.cached_property
    def trimesh(self) -> trimesh.Trimesh:
        """The shell as a mesh (the same object on every call)."""
        import trimesh  # only where a mesh is made or read: trimesh loads scipy.optimize (slow)

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def stack_shells(shells: Sequence[Shell]) -> tuple[np.ndarray, np.ndarray]:
    """The shells as one mesh's arrays: their vertices stacked, their faces renumbered."""
    offsets = np.cumsum([0] + [len(shell.vertices) for shell in shells[:-1]])
    vertices = np.concatenate([shell.vertices for shell in shells])
    faces = np.concatenate([shell.faces + off for shell, off in zip(shells, offsets, strict=True)])
    return vertices, faces


class RecentShells:
    """A thread-safe LRU of the shells recently built or used, shared by derived regions.

    Shells are keyed by their content (:data:`ShellKey`), so sharing the pool
    never changes a region's answers: any region that finds a key finds the
    very mesh it would have built. Only the pool's membership changes.
    """

    def __init__(self, capacity: int = RECENT_SHELLS) -> None:
        self.capacity = int(capacity)
        self._items: collections.OrderedDict[ShellKey, Shell] = collections.OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: ShellKey) -> Shell | None:
        """The shell of ``key`` (now the most recent), or None."""
        with self._lock:
            shell = self._items.get(key)
            if shell is not None:
                self._items.move_to_end(key)
            return shell

    def put(self, key: ShellKey, shell: Shell) -> None:
        """Remember ``shell`` as the most recent, forgetting the oldest beyond the capacity."""
        with self._lock:
            self._items[key] = shell
            self._items.move_to_end(key)
            while len(self._items) > self.capacity:
                self._items.popitem(last=False)


def as_points(value: object, location: str, *, min_count: int) -> np.ndarray:
    """``value`` as a finite (K, 3) float array with K >= ``min_count``, or SceneError."""
    try:
        points = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SceneError(
            [Problem(location, f"must be a list of [x, y, z] points ({exc})")]
        ) from exc
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < min_count:
        message = f"must be at least {min_count} points [x, y, z], got shape {points.shape}"
        raise SceneError([Problem(location, message)])
    bad = np.flatnonzero(~np.all(np.isfinite(points), axis=1))
    if len(bad):
        raise SceneError(
            [Problem(f"{location}[{i}]", f"must be finite, got {points[i].tolist()}") for i in bad]
        )
    return points


def as_length(value: object, location: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise SceneError([Problem(location, f"must be a positive number, got {value!r}")])
    if not (math.isfinite(value) and value > 0):
        raise SceneError([Problem(location, f"must be a positive number, got {value!r}")])
    return float(value)


@functools.lru_cache(maxsize=8)
def _ball_polytope(subdivisions: int, fit: Literal["outer", "inner"]) -> np.ndarray:
    """Vertices of a unit-ball polytope: inscribed in the ball ("inner") or containing it."""
    import trimesh  # only where a mesh is made or read: trimesh loads scipy.optimize (slow)

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    vertices = np.asarray(sphere.vertices, dtype=np.float64)
    if fit == "inner":
        return vertices
    face_normals = np.asarray(sphere.face_normals)
    inradius = np.min(np.einsum("fk,fk->f", face_normals, vertices[sphere.faces[:, 0]]))
    return vertices / inradius


def _convex_hull(points: np.ndarray) -> Shell:
    """Watertight, outward-oriented convex hull of ``points`` (qhull, no vertex merging)."""
    from scipy.spatial import ConvexHull  # here: scipy.spatial is slow to import

    hull = ConvexHull(points)
    faces = hull.simplices.copy()
    corners = points[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    flip = np.einsum("fk,fk->f", normals, hull.equations[:, :3]) < 0.0
    faces[flip] = faces[flip][:, ::-1]
    used, faces = np.unique(faces, return_inverse=True)
    return Shell(points[used], faces.reshape(-1, 3))


SEARCH_ALL = 64
"""Pieces whose nearest block moved, above which a drag frame searches them with a KD-tree."""


class _HandedSweep:
    """A holding region's sweep, shared with the regions :meth:`ControlRegion.with_point`
    derives from it, and handed on to the next :meth:`ControlRegion.holding` built from any
    of them: only the newest keeps one (about 14 MB at 100 links on 500 control points), so
    the settled regions an app keeps for undo do not each hold theirs."""

    __slots__ = ("sweep",)

    def __init__(self) -> None:
        self.sweep: Sweep | None = None

    def take(self) -> Sweep | None:
        sweep, self.sweep = self.sweep, None
        return sweep


@dataclasses.dataclass(frozen=True, eq=False)
class ControlRegion:
    """The safety region of a control polyline (paper, Section II-B).

    Definition used here (exact): with control points C_0..C_{K-1}, blocks
    B_j = triangle(C_j, C_{j+1}, C_{j+2}) for j = 0..K-3, and r = d_max / 2,

        region = union over j of (B_j ⊕ ball(r)),

    the Minkowski sum of each triangle with a ball of radius r; for K = 2 the
    single block is the segment C_0 C_1 (a capsule). Each piece is the
    paper's triangular block stretched by d_max/2 on either side of its plane
    (the prism of thickness d_max), together with the cylinders (capsules) of
    diameter d_max along its three edges, which include the two control lines
    C_j C_{j+1} and C_{j+1} C_{j+2}. A link whose ends lie on two
    neighbouring control lines (Eq. 4) is a chord of B_j, so its capsule of
    radius <= r lies in B_j ⊕ ball(r), whatever the interpolation factors.
    Conversely every point of B_j lies on some such chord, so with the link
    length left free the region is exactly the set those capsules can sweep:
    nothing smaller is safe. It adds to the paper's literal prism plus
    cylinders only the rounded rim along the third edge C_j C_{j+2}, which a
    link with ends near C_j and C_{j+2} reaches.

    :meth:`holding` adds *pieces*: triangles T_p, each grown by its own
    margin m_p (then by r, as the blocks are), where the solver's own body
    goes beyond the blocks (Algorithm 2's trail cuts the polygon's corners,
    the wound body rides the drum's arc, and released joints blend near the
    exit; :mod:`scdm.safety.holding`). The region is then the union of
    B_j ⊕ ball(r) and T_p ⊕ ball(r + m_p), and holds every link the solver
    outputs for the path, by construction.

    Pieces that a block holds once grown by a little are absorbed instead:
    that block B_j grows to B_j ⊕ ball(r + g_j).

    Attributes:
        control_points: Control points (K, 3), K >= 2, read-only.
        diameter: d_max, the region's diameter (> 0), usually the body's.
        pieces: (P, 3, 3) the pieces' triangles (none for the paper's region).
        margins: (P,) each piece's margin (mm, >= 0).
        growth: (n_blocks,) each block's growth (mm, >= 0; zero for the paper's).
    """

    control_points: np.ndarray
    diameter: float
    pieces: np.ndarray | None = None
    margins: np.ndarray | None = None
    growth: np.ndarray | None = None
    # The shells this region has used (at most one per core and variant), and the
    # pool of recent ones it shares with the regions derived from it. A derived
    # region takes from its parent only the shells of the cores it still has, so
    # nothing accumulates over a long edit (a drag makes a region per frame).
    _meshes: dict[ShellKey, Shell] = dataclasses.field(default_factory=dict, init=False, repr=False)
    _recent: RecentShells = dataclasses.field(
        default_factory=RecentShells, init=False, repr=False, compare=False
    )
    # The (subdivisions, fit) variants of shells this region or its parents have built.
    _variants: set[tuple[int, str]] = dataclasses.field(
        default_factory=set, init=False, repr=False, compare=False
    )
    # The body sweep a holding region was built from (its pieces before absorption and
    # their holders), which the next :meth:`holding` reuses where an edit left it alone.
    _sweep: _HandedSweep = dataclasses.field(
        default_factory=_HandedSweep, init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        points = as_points(self.control_points, "control_points", min_count=2)
        points.setflags(write=False)
        object.__setattr__(self, "control_points", points)
        object.__setattr__(self, "diameter", as_length(self.diameter, "diameter"))
        pieces = np.zeros((0, 3, 3)) if self.pieces is None else np.array(self.pieces, float)
        margins = np.zeros(len(pieces)) if self.margins is None else np.array(self.margins, float)
        if pieces.ndim != 3 or pieces.shape[1:] != (3, 3) or margins.shape != (len(pieces),):
            raise SceneError([Problem("pieces", "need (P, 3, 3) triangles and (P,) margins")])
        if not (np.isfinite(pieces).all() and np.isfinite(margins).all() and (margins >= 0).all()):
            raise SceneError([Problem("pieces", "must be finite, with margins >= 0")])
        n_blocks = max(len(points) - 2, 1)
        growth = np.zeros(n_blocks) if self.growth is None else np.array(self.growth, float)
        if growth.shape != (n_blocks,) or not (np.isfinite(growth).all() and (growth >= 0).all()):
            raise SceneError([Problem("growth", f"must be {n_blocks} finite values >= 0")])
        for array in (pieces, margins, growth):
            array.setflags(write=False)
        object.__setattr__(self, "pieces", pieces)
        object.__setattr__(self, "margins", margins)
        object.__setattr__(self, "growth", growth)

    @classmethod
    def holding(
        cls,
        solver: SlidingControlPoints,
        *,
        diameter: float,
        previous: ControlRegion | None = None,
    ) -> ControlRegion:
        """The paper's region of ``solver``'s control points plus the pieces that hold its body.

        Every link :meth:`~scdm.scp.solver.SlidingControlPoints.follow` can
        return for this path lies inside (:mod:`scdm.safety.holding`).
        ``previous`` (the region before an edit) lends its meshes to every
        block and piece that did not change, and its sweep's holders to the
        pieces that did not; the region is the same as without it.
        """
        from scdm.safety.holding import body_sweep

        points = solver.control_points
        before = None if previous is None else previous._sweep.take()
        pieces, margins, growth, sweep = body_sweep(solver, _blocks_of(points), previous=before)
        region = cls(points, diameter, pieces, margins, growth)
        region._sweep.sweep = sweep
        if previous is not None:
            region._adopt_shells(previous)
        return region

    def _core_keys(self) -> set[tuple[bytes, float]]:
        """(corners, ball radius) of every core: the content part of its shells' keys."""
        radii = self.radius + self.core_margins
        return {(core.tobytes(), float(r)) for core, r in zip(self.cores, radii, strict=True)}

    def _adopt_shells(self, parent: ControlRegion) -> None:
        """Take over ``parent``'s pool and those of its shells this region's cores still use."""
        object.__setattr__(self, "_recent", parent._recent)
        self._variants.update(parent._variants)
        wanted = self._core_keys()
        self._meshes.update(
            (key, shell) for key, shell in parent._meshes.items() if key[:2] in wanted
        )

    def _adopt_unmoved_shells(self, parent: ControlRegion, moved: range) -> None:
        """:meth:`_adopt_shells` for a region whose cores differ from ``parent``'s at ``moved``.

        Only those blocks' old shells go (every variant of them); keying all the
        cores again, as a region built afresh needs, was most of a drag frame's
        region time at 100 links. A core equal to a moved one elsewhere loses
        its shell too and rebuilds it (from the shared pool): a cost, never a
        wrong shell, since shells are keyed by their content.
        """
        object.__setattr__(self, "_recent", parent._recent)
        self._variants.update(parent._variants)
        radii = parent.radius + parent.core_margins
        # A copy of the whole dict, then the stale keys out: filtering every key in Python
        # took 1.6 ms of each drag frame at 100 links (1,600 shells).
        meshes = dict(parent._meshes)
        for j in moved:
            pair = (parent.cores[j].tobytes(), float(radii[j]))
            for variant in parent._variants:
                meshes.pop(pair + variant, None)
        object.__setattr__(self, "_meshes", meshes)

    @property
    def n_pieces(self) -> int:
        """Number of pieces beyond the paper's blocks (0 for the paper's region)."""
        return len(self.core_margins) - self.n_blocks

    @functools.cached_property
    def cores(self) -> np.ndarray:
        """(n_blocks + n_pieces, 3, 3) the blocks' triangles, then the pieces'."""
        assert self.pieces is not None  # set in __post_init__
        return np.concatenate([self.blocks, self.pieces])

    @functools.cached_property
    def core_margins(self) -> np.ndarray:
        """(n_blocks + n_pieces,) extra radius of every core: g_j for blocks, m_p for pieces."""
        assert self.margins is not None and self.growth is not None  # set in __post_init__
        return np.concatenate([self.growth, self.margins])

    @functools.cached_property
    def core_blocks(self) -> np.ndarray:
        """(n_blocks + n_pieces,) the block each core is named after: itself, or the nearest."""
        own = np.arange(self.n_blocks)
        if not self.n_pieces:
            return own
        from scipy.spatial import KDTree  # here: scipy.spatial is slow to import

        assert self.pieces is not None
        blocks, pieces = self._centres
        _, nearest = KDTree(blocks).query(pieces)
        return np.concatenate([own, np.asarray(nearest, dtype=int).reshape(-1)])

    @functools.cached_property
    def _centres(self) -> tuple[np.ndarray, np.ndarray]:
        """The blocks' and the pieces' centres (corner means), as :attr:`core_blocks` names."""
        assert self.pieces is not None
        return self.blocks.mean(axis=1), self.pieces.mean(axis=1)

    def _renamed_cores(self, parent: ControlRegion, moved: range) -> np.ndarray | None:
        """:attr:`core_blocks` of this region, whose blocks ``moved`` differ from ``parent``'s.

        The pieces are the parent's and no other block moved, so a piece's nearest
        block is its old one or a moved one, unless its old one moved: only those
        pieces are searched among all blocks. A new KD-tree per drag frame was most of
        its contact check at 100 links. None when the parent has not named its cores.
        """
        named = parent.__dict__.get("core_blocks")
        if named is None or not self.n_pieces:
            return None
        moved_ids = np.arange(moved.start, moved.stop)
        centres, pieces = parent._centres  # the pieces are the parent's
        centres = centres.copy()
        centres[moved_ids] = self.blocks[moved_ids].mean(axis=1)  # the same bits as all rows'
        self.__dict__["_centres"] = (centres, pieces)
        nearest = named[self.n_blocks :].copy()
        moved_from = (nearest >= moved.start) & (nearest < moved.stop)
        lost, keep = np.flatnonzero(moved_from), np.flatnonzero(~moved_from)
        if keep.size and moved_ids.size:
            kept = nearest[keep]
            best = np.linalg.norm(pieces[keep] - centres[kept], axis=1)
            to_moved = np.linalg.norm(pieces[keep, None] - centres[moved_ids][None], axis=2)
            closer = to_moved.min(axis=1) < best
            nearest[keep[closer]] = moved_ids[to_moved[closer].argmin(axis=1)]
        if lost.size > SEARCH_ALL:
            from scipy.spatial import KDTree

            nearest[lost] = np.asarray(KDTree(centres).query(pieces[lost])[1], dtype=int)
        elif lost.size:
            gaps = np.linalg.norm(pieces[lost, None] - centres[None], axis=2)
            nearest[lost] = gaps.argmin(axis=1)
        return np.concatenate([np.arange(self.n_blocks), nearest])

    @classmethod
    def from_points(cls, control_points: object, *, diameter: float) -> ControlRegion:
        """Build the region of ``control_points`` (K, 3) for a body of diameter ``diameter``.

        Raises:
            SceneError: When the points are not a finite (K, 3) array with K >= 2
                or the diameter is not a positive number.
        """
        return cls(control_points, diameter)  # type: ignore[arg-type]  # validated on init

    @property
    def radius(self) -> float:
        """d_max / 2."""
        return self.diameter / 2.0

    @property
    def n_blocks(self) -> int:
        """Number of triangular blocks: K - 2 (1 when K = 2)."""
        return max(len(self.control_points) - 2, 1)

    @property
    def n_control_lines(self) -> int:
        """Number of control lines C_i C_{i+1}: K - 1."""
        return len(self.control_points) - 1

    def block_point_indices(self, block: int) -> tuple[int, int, int]:
        """Indices of the control points spanning ``block`` (repeated when K = 2)."""
        last = len(self.control_points) - 1
        return block, min(block + 1, last), min(block + 2, last)

    @functools.cached_property
    def blocks(self) -> np.ndarray:
        """Block triangles (n_blocks, 3, 3); for K = 2 the degenerate (C_0, C_1, C_1)."""
        return _blocks_of(self.control_points)

    @functools.cached_property
    def control_lines(self) -> np.ndarray:
        """Control lines as degenerate triangles (K - 1, 3, 3): (C_i, C_{i+1}, C_{i+1})."""
        p = self.control_points
        return np.stack([p[:-1], p[1:], p[1:]], axis=1)

    @functools.cached_property
    def _block_bounds(self) -> tuple[np.ndarray, np.ndarray, list[_Tier]]:
        """Core bounding balls (centres, radii with margins) and their radius tiers.

        A tier holds blocks whose radii lie within :data:`RADIUS_TIER` of each
        other, with a KD-tree over their centres: a query widened by a tier's
        largest radius then takes few blocks too many. With one tree, one huge
        block (a control point a kilometre off) widened every query to all blocks.
        """
        centers = self.cores.mean(axis=1)
        radii = np.linalg.norm(self.cores - centers[:, None], axis=-1).max(axis=1)
        radii = radii + self.core_margins
        from scipy.spatial import KDTree  # here: scipy.spatial is slow to import

        order = np.argsort(radii, kind="stable")
        ranked = radii[order]
        tiers = []
        start = 0
        while start < order.size:
            top = max(float(ranked[start]), TIER_FLOOR) * RADIUS_TIER
            stop = max(int(np.searchsorted(ranked, top, side="right")), start + 1)
            idx = order[start:stop]
            tiers.append((idx, float(radii[idx].max()), KDTree(centers[idx])))
            start = stop
        return centers, radii, tiers

    @functools.cached_property
    def _point_tree(self) -> KDTree:
        """A KD-tree over the control points (block corners, so they bound the distance)."""
        from scipy.spatial import KDTree  # here: scipy.spatial is slow to import

        return KDTree(self.control_points)

    def _candidates(self, centers: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (query, block) whose balls (centre, reach) and block bounding balls meet."""
        block_centers, block_radii, tiers = self._block_bounds
        found_q, found_b = [], []
        for idx, widest, tree in tiers:
            qi, k = flatten_ball_query(tree.query_ball_point(centers, loosen(reach + widest)))
            bj = idx[k]
            gap = np.linalg.norm(centers[qi] - block_centers[bj], axis=1)
            keep = gap <= loosen(reach[qi] + block_radii[bj])
            found_q.append(qi[keep])
            found_b.append(bj[keep])
        return np.concatenate(found_q), np.concatenate(found_b)

    def _core_distance(self, points: np.ndarray) -> np.ndarray:
        """min over cores of (distance to the core - its margin) for points (M, 3) (exact).

        Few cores: all pairs. Many: the distance to the nearest core corner
        bounds the answer, and only cores within that bound are evaluated.
        """
        tri, g = self.cores, self.core_margins
        if len(tri) <= DENSE_BLOCKS:
            return rowwise(
                lambda s: (
                    point_triangle_distance(
                        points[s, None], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
                    )
                    - g[None, :]
                ).min(axis=1),
                len(points),
                len(tri),
                4,
            )
        ub = self._point_tree.query(points)[0]
        qi, bj = self._candidates(points, ub)
        return pairwise_min(
            len(points),
            qi,
            lambda k: (
                point_triangle_distance(points[qi[k]], tri[bj[k], 0], tri[bj[k], 1], tri[bj[k], 2])
                - g[bj[k]]
            ),
        )

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance to the region: negative inside; shape ``points.shape[:-1]``.

        Exact outside and on the boundary. Inside it is minus the depth in the
        deepest single piece (the exact value whenever that piece's boundary is
        the nearest part of the region's boundary, a conservative, smaller
        depth otherwise).
        """
        points = np.asarray(points, dtype=np.float64)
        flat = points.reshape(-1, 3)
        return (self._core_distance(flat) - self.radius).reshape(points.shape[:-1])

    def contains_capsules(
        self, a: np.ndarray, b: np.ndarray, radius: float, *, tol: float = SAFETY_TOL
    ) -> np.ndarray:
        """Whether each capsule (segment a-b swept by ``radius``) lies inside the region.

        Conservative (never True for a capsule that leaves the region by more
        than ``tol``): True exactly when every ball of the capsule's axis fits
        inside one single piece B_j ⊕ ball(r). That holds for a whole segment in
        one piece iff both ends are within r - radius of B_j (distance to a
        convex set is convex); a segment spread over several pieces is
        accepted when the exact intervals where its axis is within
        r - radius of each B_j (line against prism and edge capsules) cover it.
        A ball straddling two pieces is refused although the union may hold it.

        Args:
            a: Axis starts (..., 3).
            b: Axis ends, same shape.
            radius: The capsules' radius (the link's diameter / 2).
            tol: Length slack that absorbs rounding (scene units).

        Returns:
            Boolean array of shape ``a.shape[:-1]``.
        """
        a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
        shape = a.shape[:-1]
        a, b = a.reshape(-1, 3), b.reshape(-1, 3)
        slack = self.radius - float(radius) + tol
        inside = np.zeros(len(a), dtype=bool)
        if slack + float(self.core_margins.max()) < 0.0 or len(a) == 0:
            return inside.reshape(shape)
        mid = (a + b) / 2.0
        half = np.linalg.norm(b - a, axis=1) / 2.0
        qi, bj = self._candidates(mid, half + max(slack, 0.0))
        rho = slack + self.core_margins[bj]
        keep = rho >= 0.0
        qi, bj, rho = qi[keep], bj[keep], rho[keep]
        tri = self.cores
        ends = np.empty(len(qi))
        for start in range(0, len(qi), BATCH_PAIRS):
            sl = slice(start, start + BATCH_PAIRS)
            t = tri[bj[sl]]
            ends[sl] = np.maximum(
                point_triangle_distance(a[qi[sl]], t[:, 0], t[:, 1], t[:, 2]),
                point_triangle_distance(b[qi[sl]], t[:, 0], t[:, 1], t[:, 2]),
            )
        np.logical_or.at(inside, qi[ends <= rho], True)
        rest = ~inside[qi] & (half[qi] > 0.0)
        if np.any(rest):
            qi, bj, rho = qi[rest], bj[rest], rho[rest]
            lo, hi = _line_block_intervals(a[qi], b[qi] - a[qi], tri[bj], rho)
            covered = _intervals_cover(qi, lo, hi, eps=tol / np.maximum(2.0 * half[qi], tol))
            inside[covered] = True
        return inside.reshape(shape)

    def capsule_excess(
        self, a: np.ndarray, b: np.ndarray, radius: float, *, samples: int = 33
    ) -> np.ndarray:
        """How far each capsule reaches out of the region: max over its axis of sd + radius.

        ``sd`` is :meth:`signed_distance`; positive means the capsule leaves the
        region by that much (it is inside iff <= 0, up to the sampling). The axis
        is sampled at ``samples`` points and refined around the worst one, so
        the result is a lower bound within ``|b - a| / (2 * (samples - 1))`` of
        the maximum (the signed distance is 1-Lipschitz), usually far closer.

        Returns:
            Array of shape ``a.shape[:-1]``.
        """
        a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
        shape = a.shape[:-1]
        a, b = a.reshape(-1, 3), b.reshape(-1, 3)
        if len(a) == 0:
            return np.empty(shape)
        t = np.broadcast_to(np.linspace(0.0, 1.0, samples), (len(a), samples))
        values = self._axis_distance(a, b, t)
        step = 1.0 / (samples - 1)
        best = t[np.arange(len(a)), values.argmax(axis=1)]
        fine = np.clip(best[:, None] + np.linspace(-step, step, samples)[None], 0.0, 1.0)
        worst = np.maximum(values.max(axis=1), self._axis_distance(a, b, fine).max(axis=1))
        return (worst - self.radius + radius).reshape(shape)

    def _axis_distance(self, a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Core distance at points a + t (b - a) of each segment: (M, S) for t (M, S).

        Only blocks that can be nearest to some point of a segment are
        evaluated: the core distance is 1-Lipschitz, so along the segment it
        stays below the mean of its end values plus half the length.
        """
        mid = (a + b) / 2.0
        half = np.linalg.norm(b - a, axis=1) / 2.0
        ends = self._core_distance(np.concatenate([a, b])).reshape(2, -1)
        qi, bj = self._candidates(mid, ends.mean(axis=0) + 2.0 * half)
        out = np.full(t.shape, np.inf)
        tri = self.cores
        rows = max(1, BATCH_PAIRS // (4 * t.shape[1]))
        for start in range(0, len(qi), rows):
            q, j = qi[start : start + rows], bj[start : start + rows]
            points = a[q, None] + t[q][..., None] * (b - a)[q, None]
            corners = tri[j, None]
            dist = point_triangle_distance(
                points, corners[..., 0, :], corners[..., 1, :], corners[..., 2, :]
            )
            np.minimum.at(out, q, dist - self.core_margins[j, None])
        return out

    def block_mesh(
        self, block: int, *, subdivisions: int = 2, fit: Literal["outer", "inner"] = "outer"
    ) -> trimesh.Trimesh:
        """Closed convex mesh of one core (block j < n_blocks, else a piece) ⊕ its ball, cached.

        See :meth:`block_meshes`, which builds many at once.
        """
        (shell,) = self.block_meshes([block], subdivisions=subdivisions, fit=fit)
        return shell

    def block_meshes(
        self,
        blocks: Sequence[int] | range,
        *,
        subdivisions: int = 2,
        fit: Literal["outer", "inner"] = "outer",
    ) -> list[trimesh.Trimesh]:
        """Closed convex meshes of cores ``blocks`` ⊕ their balls, cached; the missing at once.

        The meshes of :meth:`block_shells` (the same object for a cached shell).
        """
        shells = self.block_shells(blocks, subdivisions=subdivisions, fit=fit)
        return [shell.trimesh for shell in shells]

    def block_shells(
        self,
        blocks: Sequence[int] | range,
        *,
        subdivisions: int = 2,
        fit: Literal["outer", "inner"] = "outer",
    ) -> list[Shell]:
        """Closed convex shells of cores ``blocks`` ⊕ their balls, cached; the missing at once.

        A shell is the latitude-longitude grid of :mod:`scdm.safety.shells` at
        ``subdivisions`` (0: a ring of 12 directions, 1: 21, 2: 39; each corner's
        arc cut alike). ``fit="outer"`` contains the exact piece, overshooting by
        at most 22.7 %, 6.9 % and 1.7 % of the radius at 0, 1 and 2 subdivisions;
        ``fit="inner"`` lies inside it, with its vertices on its boundary. A
        core too thin for a plane (collinear or repeated corners) gets the hull
        of its corners ⊕ an icosphere polytope instead. Meshes are cached by the
        core's corners and radius, so regions built from one another share
        them: a derived region keeps its parent's shells of unchanged cores,
        and a pool of the :data:`RECENT_SHELLS` most recent others is shared by
        the whole family.
        """
        from scdm.safety.shells import grown_triangle_shells

        blocks = list(blocks)
        self._variants.add((subdivisions, fit))
        radii = self.radius + self.core_margins[blocks]
        keys: list[ShellKey] = [
            (self.cores[j].tobytes(), float(r), subdivisions, fit)
            for j, r in zip(blocks, radii, strict=True)
        ]
        found: list[Shell | None] = []
        for key in keys:
            shell = self._meshes.get(key)
            if shell is None:
                shell = self._recent.get(key)
                if shell is not None:
                    self._meshes[key] = shell
            found.append(shell)
        missing = [i for i, shell in enumerate(found) if shell is None]
        if missing:
            cores = self.cores[[blocks[i] for i in missing]]
            vertices, faces, ok = grown_triangle_shells(
                cores, radii[missing], subdivisions=subdivisions, fit=fit
            )
            for i, core, points, good in zip(missing, cores, vertices, ok, strict=True):
                if good:
                    shell = Shell(points, faces)
                else:
                    ball = _ball_polytope(subdivisions, fit) * radii[i]
                    shell = _convex_hull((core[:, None, :] + ball[None]).reshape(-1, 3))
                found[i] = shell
                self._meshes[keys[i]] = shell
                self._recent.put(keys[i], shell)
        shells = [shell for shell in found if shell is not None]
        assert len(shells) == len(keys)
        return shells

    def mesh(
        self, *, subdivisions: int = 2, fit: Literal["outer", "inner"] = "outer"
    ) -> trimesh.Trimesh:
        """Mesh of the region for display and export: one closed convex shell per block.

        The shells overlap where the blocks do (no boolean union is computed:
        no boolean engine is available without extra dependencies), so the
        result is watertight and consistently oriented, but not a single
        boundary surface, and its ``volume`` counts overlaps more than once.
        Shells are cached by their corners; see :meth:`with_point` and :meth:`holding`.
        """
        import trimesh  # only where a mesh is made or read: trimesh loads scipy.optimize (slow)

        shells = self.block_shells(range(len(self.cores)), subdivisions=subdivisions, fit=fit)
        return trimesh.Trimesh(*stack_shells(shells), process=False)

    def with_point(self, index: int, point: np.ndarray) -> ControlRegion:
        """A copy with control point ``index`` moved to ``point``, sharing unchanged meshes.

        The pieces stay as they are (use :meth:`holding` for a region that
        follows the solver's body). Only the (at most three) blocks that use
        the moved point get new shells when :meth:`mesh` is next called; the
        others are reused as they are (meshes are cached by their corners).
        """
        k = len(self.control_points)
        if not -k <= index < k:
            raise IndexError(f"control point index {index} out of range for {k} points")
        index %= k
        points = self.control_points.copy()
        points[index] = np.asarray(point, dtype=np.float64)
        region = ControlRegion(points, self.diameter, self.pieces, self.margins, self.growth)
        moved = _blocks_using(index, self.n_blocks)
        region._adopt_unmoved_shells(self, moved)
        object.__setattr__(region, "_sweep", self._sweep)  # the same body: the same sweep
        named = region._renamed_cores(self, moved)
        if named is not None:
            region.__dict__["core_blocks"] = named  # functools.cached_property's slot
        return region


def _blocks_using(index: int, n_blocks: int) -> range:
    """The blocks (C_j, C_j+1, C_j+2) with control point ``index`` as a corner."""
    return range(max(index - 2, 0), min(index, n_blocks - 1) + 1)


def _blocks_of(points: np.ndarray) -> np.ndarray:
    """Block triangles (K - 2, 3, 3) of control points (K, 3); (C_0, C_1, C_1) for K = 2."""
    if len(points) == 2:
        return np.stack([points[0], points[1], points[1]])[None]
    return np.stack([points[:-2], points[1:-1], points[2:]], axis=1)


def _clip_halfspace(
    lo: np.ndarray, hi: np.ndarray, alpha: np.ndarray, beta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Intersect t-intervals with {t : alpha + beta * t >= 0}."""
    # A denormal |beta| sends the root to +-inf: the bound it is (t >= inf: empty; t >= -inf:
    # none), so the overflow is not a fault.
    with np.errstate(over="ignore"):
        root = safe_div(-alpha, np.abs(beta)) * np.sign(beta)
    lo = np.where(beta > 0.0, np.maximum(lo, root), lo)
    hi = np.where(beta < 0.0, np.minimum(hi, root), hi)
    empty = (beta == 0.0) & (alpha < 0.0)
    return np.where(empty, np.inf, lo), np.where(empty, -np.inf, hi)


def _quadratic_interval(
    qa: np.ndarray, qb: np.ndarray, qc: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The t-interval where qa t^2 + 2 qb t + qc <= 0 (qa >= 0); empty as (inf, -inf)."""
    disc = qb * qb - qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    has = (qa > 0.0) & (disc >= 0.0)
    lo = np.where(
        has, safe_div(-qb - root, qa), np.where((qa <= 0.0) & (qc <= 0.0), -np.inf, np.inf)
    )
    hi = np.where(
        has, safe_div(-qb + root, qa), np.where((qa <= 0.0) & (qc <= 0.0), np.inf, -np.inf)
    )
    return lo, hi


def _hull(
    lo: np.ndarray, hi: np.ndarray, lo2: np.ndarray, hi2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Hull of two intervals, ignoring empty ones (lo > hi)."""
    e1 = lo > hi
    e2 = lo2 > hi2
    return (
        np.where(e1, lo2, np.where(e2, lo, np.minimum(lo, lo2))),
        np.where(e1, hi2, np.where(e2, hi, np.maximum(hi, hi2))),
    )


def _line_block_intervals(
    p: np.ndarray, d: np.ndarray, tri: np.ndarray, rho: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact t-interval where p + t d lies in triangle ⊕ ball(rho), for (n,) pairs.

    The piece is convex and equals the prism (triangle ± rho along its normal)
    united with the capsules of radius rho around its edges; the line meets
    each part in an interval and, the whole being convex, the answer is the
    hull of those intervals.
    """
    lo = np.full(len(p), np.inf)
    hi = np.full(len(p), -np.inf)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        s, e = tri[:, i], tri[:, j]
        w = p - s
        for cap in (_line_sphere(w, d, rho), _line_cylinder(w, d, e - s, rho)):
            lo, hi = _hull(lo, hi, *cap)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    normal = np.cross(e1, e2)
    # The prism needs a plane: from the cross product (|n|^2 = |e1|^2 |e2|^2 sin^2), not
    # barycentric's test, whose d00 d11 - d01^2 is rounding noise for nearly collinear
    # corners (a straight path): there it passed a zero normal, and the prism, all NaN,
    # took in the whole line. Below sin 1e-7 the edge capsules hold the block alone.
    norm2 = dot(normal, normal)
    flat_ok = norm2 > 1e-14 * dot(e1, e1) * dot(e2, e2)
    unit = normal / np.where(flat_ok, np.sqrt(norm2), 1.0)[:, None]
    plo = np.full(len(p), -np.inf)
    phi = np.full(len(p), np.inf)
    h0 = dot(p - tri[:, 0], unit)
    hd = dot(d, unit)
    plo, phi = _clip_halfspace(plo, phi, rho - h0, -hd)
    plo, phi = _clip_halfspace(plo, phi, rho + h0, hd)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        inward = np.cross(unit, tri[:, j] - tri[:, i])
        plo, phi = _clip_halfspace(plo, phi, dot(p - tri[:, i], inward), dot(d, inward))
    plo = np.where(flat_ok, plo, np.inf)
    phi = np.where(flat_ok, phi, -np.inf)
    return _hull(lo, hi, plo, phi)


def _line_sphere(
    w: np.ndarray, d: np.ndarray, rho: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """t-interval where |w + t d| <= rho."""
    return _quadratic_interval(dot(d, d), dot(w, d), dot(w, w) - rho * rho)


def _line_cylinder(
    w: np.ndarray, d: np.ndarray, axis: np.ndarray, rho: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """t-interval where w + t d is within rho of the axis segment's cylinder (no caps)."""
    length = np.linalg.norm(axis, axis=1)
    u = axis / np.where(length > 0.0, length, 1.0)[:, None]
    wu = dot(w, u)
    du = dot(d, u)
    wp = w - wu[:, None] * u
    dp = d - du[:, None] * u
    lo, hi = _quadratic_interval(dot(dp, dp), dot(dp, wp), dot(wp, wp) - rho * rho)
    lo, hi = _clip_halfspace(lo, hi, wu, du)
    lo, hi = _clip_halfspace(lo, hi, length - wu, -du)
    return np.where(length > 0.0, lo, np.inf), np.where(length > 0.0, hi, -np.inf)


def _intervals_cover(
    group: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, eps: np.ndarray
) -> np.ndarray:
    """Groups (capsule indices) whose intervals cover [0, 1] up to ``eps``.

    Intervals are clipped to [0, 1] and swept in order of their start; a gap is
    a start beyond the reach of all earlier intervals of the same group.
    """
    lo = np.clip(lo, 0.0, 1.0)
    hi = np.clip(hi, 0.0, 1.0)
    keep = hi + eps >= lo
    group, lo, hi, eps = group[keep], lo[keep], hi[keep], eps[keep]
    if len(group) == 0:
        return np.empty(0, dtype=np.int64)
    order = np.lexsort((lo, group))
    group, lo, hi, eps = group[order], lo[order], hi[order], eps[order]
    reach = np.maximum.accumulate(hi + 4.0 * group) - 4.0 * group  # per-group running max
    first = np.r_[True, group[1:] != group[:-1]]
    before = np.where(first, 0.0, np.r_[0.0, reach[:-1]])
    gap = (lo > before + eps) & (before + eps < 1.0)
    starts = np.flatnonzero(first)
    has_gap = np.logical_or.reduceat(gap, starts)
    ends = np.r_[starts[1:] - 1, len(group) - 1]
    ok = ~has_gap & (reach[ends] + eps[ends] >= 1.0)
    return group[starts][ok]


__all__ = [
    "RECENT_SHELLS",
    "ControlRegion",
    "RecentShells",
    "Shell",
    "ShellKey",
    "stack_shells",
    "as_length",
    "as_points",
]
