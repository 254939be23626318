"""Free space for the body's tube: clearances of points, segments and blocks, and a grid.

The route's obstacle test is the safety region's own (Section II-B): a block
``B_j`` is the triangle of three consecutive control points, grown by the
body's radius, and it must clear every obstacle, here by a margin as well.
The grid gives the search its heuristic (the shortest free distance to the
goal) and the route its yardstick (the shortest free path of the tube).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from scdm.safety.kernels import bounding_balls, obstacle_signed_distances
from scdm.scene.obstacles import Obstacle

#: The most nodes a grid has: a larger space gets a coarser grid (memory and time bounded).
MAX_GRID_NODES = 300_000
#: Stands for "cut off from the goal" in the interpolated field (mm).
_CUT = 1e12
#: The 26 neighbour offsets of a grid node.
_OFFSETS = np.array(
    [
        (i, j, k)
        for i in (-1, 0, 1)
        for j in (-1, 0, 1)
        for k in (-1, 0, 1)
        if (i, j, k) != (0, 0, 0)
    ]
)


@dataclasses.dataclass(frozen=True)
class Clearance:
    """Signed clearances (mm) against the obstacles, less the tube's radius and margin.

    Attributes:
        obstacles: the scene's obstacles.
        radius: the body's radius (mm).
        margin: the clearance the route keeps on top of the radius (mm).
    """

    obstacles: tuple[Obstacle, ...]
    radius: float
    margin: float

    @property
    def keep(self) -> float:
        """The distance a core must keep from every obstacle: radius plus margin (mm)."""
        return self.radius + self.margin

    def _table(self, cores: np.ndarray, *, segments: bool) -> np.ndarray:
        if not self.obstacles or not len(cores):
            return np.full((len(cores), max(len(self.obstacles), 1)), math.inf)
        return obstacle_signed_distances(cores, self.obstacles, segments=segments) - self.keep

    def points(self, p: np.ndarray) -> np.ndarray:
        """(M,) clearance of points (M, 3)."""
        p = np.asarray(p, dtype=float).reshape(-1, 3)
        return self._table(np.stack([p, p, p], axis=1), segments=True).min(axis=1)

    def segments(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(M,) clearance of segments a-b (M, 3 each)."""
        a, b = np.atleast_2d(a), np.atleast_2d(b)
        return self._table(np.stack([a, b, b], axis=1), segments=True).min(axis=1)

    def blocks(self, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
        """(M,) clearance of the blocks (triangles a, b, c), as the region checks them."""
        return self.block_table(a, b, c).min(axis=1)

    def block_table(self, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
        """(M, O) clearance of each block against each obstacle."""
        a, b, c = np.atleast_2d(a), np.atleast_2d(b), np.atleast_2d(c)
        return self._table(np.stack([a, b, c], axis=1), segments=False)

    def near(self, centre: np.ndarray, radius: float) -> Clearance:
        """The same clearance with only the obstacles whose bounding ball comes within
        ``radius`` + radius + margin of ``centre`` (the others cannot matter there)."""
        if not self.obstacles:
            return self
        centres, radii = self._balls
        gap = np.linalg.norm(centres - centre, axis=1) - radii - radius - self.keep
        kept = tuple(self.obstacles[i] for i in np.flatnonzero(gap <= 0.0))
        return Clearance(kept, self.radius, self.margin)

    @functools.cached_property
    def _balls(self) -> tuple[np.ndarray, np.ndarray]:
        return bounding_balls(self.obstacles)

    def nearest(self, p: np.ndarray) -> tuple[int, float]:
        """The obstacle nearest the point ``p`` and the point's clearance from it."""
        row = self._table(np.stack([p, p, p])[None], segments=True)[0]
        o = int(np.argmin(row))
        return o, float(row[o])


@dataclasses.dataclass(frozen=True)
class FreeGrid:
    """A grid of the space within reach, its free nodes and their distances to the goal.

    Only nodes inside the ellipsoid of foci ``start`` and ``goal`` whose
    axis is the body's length can lie on a route. A node is free when a
    point within half a cell diagonal of it could be: its clearance plus
    that half diagonal is positive. Free space is thus over-approximated, so
    a goal that no free node path reaches has no route at all.

    Attributes:
        origin: the grid's corner (3,).
        step: the cell size (mm).
        shape: nodes per axis.
        free: (nx, ny, nz) free nodes.
        to_goal: (nx, ny, nz) shortest 26-neighbour distance over free nodes to the
            goal's node (inf where none).
        goal_node: the goal's node index (flat).
    """

    origin: np.ndarray
    step: float
    shape: tuple[int, ...]
    free: np.ndarray
    to_goal: np.ndarray
    goal_node: int
    predecessors: np.ndarray

    @staticmethod
    def build(
        clearance: Clearance,
        *,
        start: np.ndarray,
        goal: np.ndarray,
        reach: float,
        step: float,
        strict: bool = False,
    ) -> FreeGrid:
        """The grid around ``start`` and ``goal`` for a body of length ``reach``.

        With ``strict`` a node is free only where its own clearance is (free
        space under-approximated: a goal cut off on it has no passage that
        the grid's nodes could find, the diagnosis of a failed search).
        """
        centre = 0.5 * (start + goal)
        half = reach_box(start, goal, reach) + step
        step = max(step, float(np.prod(2.0 * half)) ** (1.0 / 3.0) / MAX_GRID_NODES ** (1.0 / 3.0))
        half = half + step
        origin = centre - half
        shape = tuple(int(v) for v in np.ceil(2.0 * half / step).astype(int) + 1)
        axes = [origin[i] + step * np.arange(shape[i]) for i in range(3)]
        nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        within = (
            np.linalg.norm(nodes - start, axis=1) + np.linalg.norm(nodes - goal, axis=1)
            <= reach + 2.0 * step
        )
        free = np.zeros(len(nodes), dtype=bool)
        slack = 0.0 if strict else 0.5 * math.sqrt(3.0) * step
        free[within] = clearance.points(nodes[within]) + slack > 0.0
        goal_node = _flat(np.round((goal - origin) / step).astype(int), shape)
        free[goal_node] = True
        free[_flat(np.round((start - origin) / step).astype(int), shape)] = True
        graph = _graph(free, shape, step)
        dist, pred = csgraph.dijkstra(
            graph, directed=False, indices=goal_node, return_predecessors=True
        )
        return FreeGrid(
            origin, step, shape, free.reshape(shape), dist.reshape(shape), goal_node, pred
        )

    def node_of(self, p: np.ndarray) -> int:
        """The flat index of the node nearest ``p`` (clipped to the grid)."""
        ijk = np.clip(
            np.round((p - self.origin) / self.step).astype(int), 0, np.array(self.shape) - 1
        )
        return _flat(ijk, self.shape)

    def position(self, node: int) -> np.ndarray:
        return self.origin + self.step * np.array(np.unravel_index(node, self.shape), dtype=float)

    def distance_to_goal(self, p: np.ndarray) -> np.ndarray:
        """(M,) estimate of the free distance from points (M, 3) to the goal.

        The grid's distances interpolated (trilinear); inf off the grid, or
        where a corner of the cell is cut off from the goal.
        """
        rel = (np.atleast_2d(p) - self.origin) / self.step
        d = ndimage.map_coordinates(self._finite, rel.T, order=1, mode="constant", cval=_CUT)
        return np.where(d < 0.5 * _CUT, d, np.inf)

    @functools.cached_property
    def _finite(self) -> np.ndarray:
        # A node cut off next to one that is not gets that one's distance plus a cell
        # diagonal, so that points between them (free, near an obstacle) stay searchable.
        beside = ndimage.minimum_filter(self.to_goal, size=3, mode="constant", cval=np.inf)
        field = np.where(
            np.isfinite(self.to_goal), self.to_goal, beside + math.sqrt(3.0) * self.step
        )
        return np.where(np.isfinite(field), field, _CUT)

    def node_path(self, start: np.ndarray) -> np.ndarray | None:
        """The grid's shortest node path from ``start``'s node to the goal (positions), or None."""
        node = self.node_of(start)
        if not math.isfinite(float(self.to_goal.reshape(-1)[node])):
            return None
        chain = [node]
        while chain[-1] != self.goal_node:
            chain.append(int(self.predecessors[chain[-1]]))
        return np.array([self.position(n) for n in chain])


def reach_box(start: np.ndarray, goal: np.ndarray, reach: float) -> np.ndarray:
    """(3,) half extents of the box around the ellipsoid of foci ``start``, ``goal``.

    The ellipsoid's major axis is ``reach``.

    Every point a path of length ``reach`` from ``start`` to ``goal`` passes lies in it.
    """
    a = 0.5 * reach
    c = 0.5 * float(np.linalg.norm(goal - start))
    b = math.sqrt(max(a * a - c * c, 0.0))
    u = (goal - start) / (2.0 * c) if c > 0.0 else np.zeros(3)
    return np.sqrt(a * a * u * u + b * b * (1.0 - u * u))


def _flat(ijk: np.ndarray, shape: tuple[int, ...]) -> int:
    """The flat index of one node (ijk of shape (3,))."""
    return int(np.ravel_multi_index(tuple(int(v) for v in ijk), shape))


def _graph(free: np.ndarray, shape: tuple[int, ...], step: float) -> sparse.csr_matrix:
    """The 26-neighbour graph of the free nodes, edges weighted by length."""
    n = free.size
    idx = np.flatnonzero(free)
    ijk = np.array(np.unravel_index(idx, shape)).T
    rows, cols, weights = [], [], []
    hi = np.array(shape) - 1
    for off in _OFFSETS[:13]:  # one of each opposite pair: the graph is undirected
        nb = ijk + off
        ok = np.all((nb >= 0) & (nb <= hi), axis=1)
        target = np.asarray(np.ravel_multi_index(tuple(nb[ok].T), shape))
        keep = free[target]
        rows.append(idx[ok][keep])
        cols.append(target[keep])
        weights.append(np.full(int(keep.sum()), step * float(np.linalg.norm(off))))
    return sparse.csr_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )


def pulled_length(points: np.ndarray, clearance: Clearance) -> tuple[np.ndarray, float]:
    """A node path with its corners cut where the straight segment is clear; its length.

    The shortest free path of the tube is approximated this way (the grid
    path shortened greedily, farthest visible point first).
    """
    kept = [0]
    i = 0
    while i < len(points) - 1:
        later = np.arange(len(points) - 1, i, -1)
        ok = clearance.segments(np.repeat(points[i][None], len(later), axis=0), points[later]) > 0.0
        j = int(later[np.argmax(ok)]) if ok.any() else i + 1
        kept.append(j)
        i = j
    pulled = points[kept]
    return pulled, float(np.linalg.norm(np.diff(pulled, axis=0), axis=1).sum())
