"""The region's shell cache stays bounded over a long edit and never changes a region's answers.

Every drag frame of a control point makes a region with ``with_point``; the
shells a region builds must not pile up along that chain (issue 19, item 4).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from scdm.safety import ControlRegion, holding
from scdm.safety.kernels import point_triangle_distance
from scdm.safety.region import RECENT_SHELLS, RecentShells, _blocks_of
from scdm.scene import Scene, bundled_scene_path
from scdm.scp.solver import SlidingControlPoints


def _feeder_points() -> tuple[np.ndarray, float]:
    scene = Scene.load(bundled_scene_path("feeder_cavity"))
    solver = SlidingControlPoints.from_scene(scene)
    return np.asarray(solver.control_points), scene.robot.link_diameter


def _drag(region: ControlRegion, index: int, frames: int, seed: int) -> ControlRegion:
    """``frames`` random moves of one point, each a ``with_point`` whose mesh is drawn."""
    rng = np.random.default_rng(seed)
    start = region.control_points[index].copy()
    for _ in range(frames):
        region = region.with_point(index, start + rng.normal(scale=20.0, size=3))
        region.mesh(subdivisions=1)
    return region


def test_a_long_drag_keeps_the_cache_bounded() -> None:
    points, diameter = _feeder_points()
    first = ControlRegion.from_points(points, diameter=diameter)
    first.mesh(subdivisions=1)
    last = _drag(first, len(points) // 2, 300, seed=3)
    # The region holds one shell per core it drew, the pool at most its capacity: the
    # 300 frames built about 900 shells, which must not all be reachable.
    assert len(last._meshes) <= len(last.cores)
    assert len(last._recent) <= RECENT_SHELLS
    assert last._recent is first._recent
    # Still the right shells: the same as a region built afresh.
    fresh = ControlRegion.from_points(last.control_points, diameter=diameter)
    np.testing.assert_array_equal(
        last.mesh(subdivisions=1).vertices, fresh.mesh(subdivisions=1).vertices
    )


def test_dragging_back_reuses_the_shells_of_where_the_point_was() -> None:
    points, diameter = _feeder_points()
    index = len(points) // 2
    region = ControlRegion.from_points(points, diameter=diameter)
    before = [region.block_mesh(j, subdivisions=1) for j in range(region.n_blocks)]
    away = _drag(region, index, 10, seed=4)
    back = away.with_point(index, points[index])
    # `away` no longer has the original blocks around the point: the pool lends them.
    assert all(
        b is a
        for a, b in zip(
            before, (back.block_mesh(j, subdivisions=1) for j in range(back.n_blocks)), strict=True
        )
    )


def test_holding_takes_only_the_shells_it_uses() -> None:
    scene = Scene.load(bundled_scene_path("feeder_cavity"))
    solver = SlidingControlPoints.from_scene(scene)
    diameter = scene.robot.link_diameter
    paper = ControlRegion.from_points(solver.control_points, diameter=diameter)
    paper.mesh(subdivisions=1)
    moved = _drag(paper, 3, 20, seed=5)
    held = ControlRegion.holding(solver, diameter=diameter, previous=moved)
    assert held._recent is paper._recent
    keys = {
        (core.tobytes(), float(r))
        for core, r in zip(held.cores, held.radius + held.core_margins, strict=True)
    }
    assert all(key[:2] in keys for key in held._meshes)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 9), st.integers(0, 3)), min_size=1, max_size=60),
    st.integers(1, 8),
)
def test_the_pool_is_an_lru_of_bounded_size(ops: list[tuple[int, int]], capacity: int) -> None:
    pool = RecentShells(capacity)
    reference: list[int] = []  # keys, oldest first
    for key, action in ops:
        k = (bytes([key]), 1.0, 1, "outer")
        if action == 0:
            found = pool.get(k)
            assert (found is not None) == (key in reference)
            if key in reference:
                reference.remove(key)
                reference.append(key)
        else:
            pool.put(k, key)  # type: ignore[arg-type]  # any value does for the pool
            if key in reference:
                reference.remove(key)
            reference.append(key)
            del reference[:-capacity]
        assert len(pool) == len(reference) <= capacity


def test_a_derived_region_does_not_change_its_parents_answers() -> None:
    points, diameter = _feeder_points()
    parent = ControlRegion.from_points(points, diameter=diameter)
    mesh = parent.mesh(subdivisions=1)
    own = dict(parent._meshes)
    _drag(parent, 2, 200, seed=6)  # more shells than the pool holds
    assert parent._meshes == own
    np.testing.assert_array_equal(parent.mesh(subdivisions=1).vertices, mesh.vertices)
    np.testing.assert_array_equal(parent.mesh(subdivisions=1).faces, mesh.faces)


# ------------------------------------------------------------------ candidate search


def _wandering(n: int, rng: np.random.Generator) -> np.ndarray:
    steps = rng.normal(size=(n, 3)) * 60.0 + np.array([80.0, 0.0, 0.0])
    return np.cumsum(steps, axis=0)


def _dense_distance(region: ControlRegion, points: np.ndarray) -> np.ndarray:
    """Every point against every core: what the candidate search must reproduce."""

    tri, g = region.cores, region.core_margins
    return (
        point_triangle_distance(points[:, None], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2])
        - g[None, :]
    ).min(axis=1)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), far=st.floats(1e3, 1e6))
@example(seed=588, far=11235.0)
def test_a_far_control_point_widens_only_its_own_blocks_search(seed: int, far: float) -> None:
    """One control point up to a kilometre off (issue 22: 97.6M candidate pairs, a
    MemoryError): the distances stay exact, and the pairs stay near those of the path
    without that point, plus its own block's.

    Compared with the path without the point, not with the path before the move: the
    blocks' radius tiers are grouped from the radii present, so taking the last block's
    own radius out regroups the others and moves their pairs by a few either way
    (seed 588 at 11.2 m: 115 more pairs than before the move, 49 more than without the
    point). Over 400 draws the far block added at most one pair per query; two are
    allowed, where the blow-up added every block to every query.
    """
    rng = np.random.default_rng(seed)
    path = _wandering(60, rng)
    region = ControlRegion(path[:-1], 40.0)
    moved = path.copy()
    moved[-1] = moved[-2] + far * np.array([1.0, 0.3, -0.2])
    wide = ControlRegion(moved, 40.0)
    queries = path[:-3] + rng.normal(size=(57, 3)) * 30.0
    np.testing.assert_allclose(
        wide._core_distance(queries), _dense_distance(wide, queries), rtol=0, atol=1e-9
    )
    assert _pairs_looked_at(wide, queries) <= _pairs_looked_at(region, queries) + 2 * len(queries)


def _pairs_looked_at(region: ControlRegion, queries: np.ndarray) -> int:
    """How many (query, block) pairs the KD-tree searches hand over before the exact filter."""
    import scdm.safety.region as module

    seen = [0]
    plain = module.flatten_ball_query

    def counting(lists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qi, bj = plain(lists)
        seen[0] += len(qi)
        return qi, bj

    module.flatten_ball_query = counting
    try:
        region._candidates(queries, region._point_tree.query(queries)[0])
    finally:
        module.flatten_ball_query = plain
    return seen[0]


def _core_keys(region: ControlRegion) -> set[tuple[bytes, float]]:
    radii = region.radius + region.core_margins
    return {(core.tobytes(), float(r)) for core, r in zip(region.cores, radii, strict=True)}


@settings(max_examples=30, deadline=None)
@given(count=st.integers(2, 9), data=st.data())
def test_a_moved_point_drops_the_shells_of_its_own_blocks_only(count: int, data) -> None:
    """with_point keeps every unmoved block's shell (the same object) and none of the moved
    blocks' old ones, at any point of any length of path (ends included)."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    points = np.cumsum(rng.normal(scale=80.0, size=(count, 3)), axis=0)
    parent = ControlRegion.from_points(points, diameter=30.0)
    parent.mesh(subdivisions=1)
    index = data.draw(st.integers(0, count - 1))
    child = parent.with_point(index, points[index] + rng.normal(scale=15.0, size=3))
    assert all(key[:2] in _core_keys(child) for key in child._meshes)  # nothing stale
    moved = {
        j for j in range(child.n_blocks) if not np.array_equal(child.cores[j], parent.cores[j])
    }
    assert moved <= {index - 2, index - 1, index} and moved  # the blocks with it as a corner
    for j in set(range(child.n_blocks)) - moved:
        assert child.block_mesh(j, subdivisions=1) is parent.block_mesh(j, subdivisions=1)
    fresh = ControlRegion.from_points(child.control_points, diameter=30.0)
    np.testing.assert_array_equal(
        child.mesh(subdivisions=1).vertices, fresh.mesh(subdivisions=1).vertices
    )


def _exhaustive_holder(pieces: np.ndarray, blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The holding block and its farthest-corner distance by trying every candidate block
    (the search before its pruning)."""
    from scipy.spatial import KDTree

    k = min(holding.CANDIDATE_BLOCKS, len(blocks))
    _, near = KDTree(blocks.mean(axis=1)).query(pieces.mean(axis=1), k=k)
    near = np.asarray(near).reshape(len(pieces), k)
    # The sweep's own distance (checked against the general kernel below), every candidate.
    dist = np.stack([holding._farthest_corner(pieces, blocks[near[:, c]]) for c in range(k)], 1)
    best = dist.argmin(axis=1)
    rows = np.arange(len(pieces))
    return near[rows, best], dist[rows, best]


@settings(max_examples=40)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_points=st.integers(3, 40),
    flat=st.floats(0.0, 1.0),
    collinear=st.booleans(),
)
def test_the_pruned_holder_search_finds_what_trying_every_block_finds(
    seed: int, n_points: int, flat: float, collinear: bool
) -> None:
    """Pieces near a path's blocks (nearly coplanar, as a gentle path's trail; straight runs
    whose blocks have no plane): the same block and growth as the exhaustive search."""
    rng = np.random.default_rng(seed)
    points, pieces = _pieces_near_a_path(rng, n_points, flat, collinear)
    blocks = _blocks_of(points)
    found = holding._nearest_holders(pieces, blocks, None)
    holder, dist = _exhaustive_holder(pieces, blocks)
    np.testing.assert_array_equal(found.holder, holder)
    np.testing.assert_array_equal(found.dist, dist)


def _pieces_near_a_path(
    rng: np.random.Generator, n_points: int, flat: float, collinear: bool, count: int = 300
) -> tuple[np.ndarray, np.ndarray]:
    """A random path's points and ``count`` triangles in or near its blocks."""
    steps = rng.normal(size=(n_points, 3)) * [100.0, 100.0, 100.0 * flat]
    if collinear:
        steps[: n_points // 2] = [80.0, 0.0, 0.0]
    points = np.cumsum(steps, axis=0)
    blocks = _blocks_of(points)
    pick = rng.integers(0, len(blocks), size=count)
    weights = rng.dirichlet(np.ones(3), size=(count, 3))
    pieces = np.einsum("pcj,pjk->pck", weights, blocks[pick])
    pieces += rng.normal(scale=rng.choice([0.0, 1e-9, 0.5, 20.0]), size=pieces.shape)
    return points, pieces


@settings(max_examples=40)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_points=st.integers(3, 40),
    shift=st.floats(0.0, 300.0),
    changed=st.floats(0.0, 1.0),
)
def test_holders_reused_after_an_edit_are_the_ones_a_new_search_finds(
    seed: int, n_points: int, shift: float, changed: float
) -> None:
    """One point moved (its blocks with it, even into unchanged pieces) and some pieces
    changed, by a trail's ripple (1e-9 mm, 0.01 mm) or more: the holders a sweep reuses
    from the last one (the same triangles, or ones that moved too little to change
    holder) are those of a search afresh."""
    rng = np.random.default_rng(seed)
    points, pieces = _pieces_near_a_path(rng, n_points, 0.5, False)
    last = holding._nearest_holders(pieces, _blocks_of(points), None)
    moved = points.copy()
    moved[rng.integers(0, n_points)] += rng.normal(size=3) * shift
    edited = pieces.copy()
    redo = rng.random(len(pieces)) < changed
    ripple = float(rng.choice([1e-9, 0.01, 5.0]))
    edited[redo] += rng.normal(scale=ripple, size=(int(redo.sum()), 3, 3))
    reused = holding._nearest_holders(edited, _blocks_of(moved), last)
    fresh = holding._nearest_holders(edited, _blocks_of(moved), None)
    for field in ("near", "best", "dist"):
        np.testing.assert_array_equal(getattr(reused, field), getattr(fresh, field), err_msg=field)


def _edited(path: np.ndarray, data) -> np.ndarray:
    """``path`` with one point moved, inserted or deleted (path[0], the start, kept)."""
    kind = data.draw(st.sampled_from(["move", "insert", "delete"]))
    i = data.draw(st.integers(1, len(path) - 1))
    offset = np.array(data.draw(st.tuples(*[st.floats(-8.0, 8.0)] * 3)))
    if kind == "move":
        out = path.copy()
        out[i] += offset
        return out
    if kind == "insert":
        return np.insert(path, i, (path[i - 1] + path[i]) / 2 + offset, axis=0)
    return np.delete(path, i, axis=0) if len(path) > 3 else path


@settings(max_examples=12)
@given(
    name=st.sampled_from(["first_reach", "feeder_cavity", "external_maintenance"]), data=st.data()
)
def test_a_region_built_after_an_edit_is_the_one_built_afresh(name: str, data) -> None:
    """``holding(previous=)`` reuses the last sweep's holders where the edit left the body: the
    region is bit for bit the one built without it, as a drag's end (via ``with_point``) too."""
    scene = Scene.load(bundled_scene_path(name))
    solver = SlidingControlPoints.from_scene(scene)
    diameter = scene.robot.link_diameter
    before = ControlRegion.holding(solver, diameter=diameter)
    path = _edited(np.asarray(scene.path, dtype=float), data)
    edited = SlidingControlPoints.from_scene(dataclasses.replace(scene, path=path))
    previous = before
    moved = np.flatnonzero(
        np.any(before.control_points != edited.control_points, axis=1)
        if before.control_points.shape == edited.control_points.shape
        else [False]
    )
    if moved.size == 1:  # a drag: its frames' regions carry the sweep along
        previous = before.with_point(int(moved[0]), edited.control_points[moved[0]])
    reused = ControlRegion.holding(edited, diameter=diameter, previous=previous)
    # Handed on: the regions kept behind (an app's undo) do not each hold a sweep.
    assert before._sweep.sweep is None and previous._sweep.sweep is None
    fresh = ControlRegion.holding(edited, diameter=diameter)
    for field in ("control_points", "pieces", "margins", "growth"):
        np.testing.assert_array_equal(getattr(reused, field), getattr(fresh, field), err_msg=field)


@settings(max_examples=60)
@given(
    seed=st.integers(0, 2**32 - 1),
    degenerate=st.sampled_from(["none", "segment", "point", "collinear"]),
    scale=st.sampled_from([1e-3, 1.0, 1e3]),
)
def test_the_farthest_corner_is_the_general_kernels(
    seed: int, degenerate: str, scale: float
) -> None:
    """The specialised distance a sweep measures pieces with is the general point-triangle
    distance's, blocks that are segments or points included."""

    rng = np.random.default_rng(seed)
    pieces = rng.normal(size=(200, 3, 3)) * scale
    blocks = rng.normal(size=(200, 3, 3)) * scale
    if degenerate == "segment":
        blocks[:, 2] = blocks[:, 1]
    elif degenerate == "point":
        blocks[:, 1] = blocks[:, 2] = blocks[:, 0]
    elif degenerate == "collinear":
        blocks[:, 2] = blocks[:, 0] + rng.uniform(-2, 2, size=(200, 1)) * (
            blocks[:, 1] - blocks[:, 0]
        )
    expected = point_triangle_distance(
        pieces, blocks[:, None, 0], blocks[:, None, 1], blocks[:, None, 2]
    ).max(axis=1)
    np.testing.assert_allclose(
        holding._farthest_corner(pieces, blocks), expected, rtol=1e-9, atol=1e-12 * scale
    )


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_points=st.integers(3, 30),
    n_pieces=st.integers(1, 200),
    moves=st.integers(1, 6),
    scale=st.sampled_from([1.0, 30.0, 400.0]),
)
def test_a_dragged_regions_cores_are_named_as_a_fresh_regions(
    seed: int, n_points: int, n_pieces: int, moves: int, scale: float
) -> None:
    """with_point renames only the pieces its moved blocks can win or lose, and the
    names are those a region built afresh gives (its nearest block by centre)."""
    rng = np.random.default_rng(seed)
    points = np.cumsum(rng.normal(scale=100.0, size=(n_points, 3)), axis=0)
    anchors = points[rng.integers(0, n_points, size=n_pieces)]
    pieces = anchors[:, None] + rng.normal(scale=scale, size=(n_pieces, 3, 3))
    region = ControlRegion(points, 30.0, pieces, np.zeros(n_pieces))
    assert len(region.core_blocks) == len(region.cores)  # a drag starts from named cores
    for _ in range(moves):
        index = int(rng.integers(0, n_points))
        region = region.with_point(index, points[index] + rng.normal(scale=scale, size=3))
        assert "core_blocks" in region.__dict__  # carried, not searched again
        fresh = ControlRegion(region.control_points, 30.0, pieces, np.zeros(n_pieces))
        np.testing.assert_array_equal(region.core_blocks, fresh.core_blocks)


def test_many_pieces_losing_their_block_are_searched_among_all() -> None:
    """Past SEARCH_ALL pieces whose nearest block moved, the KD-tree path names them."""
    from scdm.safety.region import SEARCH_ALL

    rng = np.random.default_rng(7)
    points = np.cumsum(rng.normal(scale=100.0, size=(12, 3)), axis=0)
    centre = points[5:8].mean(axis=0)
    pieces = centre + rng.normal(scale=5.0, size=(3 * SEARCH_ALL, 3, 3))
    region = ControlRegion(points, 30.0, pieces, np.zeros(len(pieces)))
    assert (region.core_blocks[region.n_blocks :] == 5).mean() > 0.5
    moved = region.with_point(6, points[6] + np.array([900.0, -700.0, 300.0]))
    fresh = ControlRegion(moved.control_points, 30.0, pieces, np.zeros(len(pieces)))
    np.testing.assert_array_equal(moved.core_blocks, fresh.core_blocks)


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_pieces=st.integers(1, 300),
    n_moved=st.integers(1, 3),
    scale=st.sampled_from([1.0, 100.0, 1e4]),
)
def test_the_moved_blocks_prefilter_answers_as_measuring_every_piece(
    seed: int, n_pieces: int, n_moved: int, scale: float
) -> None:
    """A reused piece loses its holder when a moved block's centre came within its reach:
    the prefilter from the moved centres' mean must not miss one, even at the reach's edge."""
    from scdm.safety.holding import _moved_block_near

    rng = np.random.default_rng(seed)
    pieces = rng.normal(scale=scale, size=(n_pieces, 3, 3))
    moved = rng.normal(scale=scale, size=(n_moved, 3, 3))
    rows = np.flatnonzero(rng.random(n_pieces) < 0.8)
    centres = (pieces[rows, 0] + pieces[rows, 1] + pieces[rows, 2]) / 3.0
    gaps = np.linalg.norm(centres[:, None] - moved.mean(axis=1)[None], axis=2).min(axis=1)
    # Reaches around the true distances, some exactly at them (the test's edge).
    reach = gaps * rng.choice([0.5, 1.0, 1.0 - 1e-12, 1.0 + 1e-12, 2.0], size=len(rows))
    limit = reach * (1 + 1e-12) + 1e-9
    expected = np.zeros(len(rows), dtype=bool)
    for centre in moved.mean(axis=1):
        gap = centres - centre
        expected |= np.einsum("pk,pk->p", gap, gap) <= limit * limit
    np.testing.assert_array_equal(_moved_block_near(pieces, rows, moved, reach), expected)
