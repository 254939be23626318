"""The control region of Section II-B and the clearance checks built on it.

The paper (Section II-B) plans the body's motion inside a safety region made of
the control points: joint points are interpolated on the control lines
(Eq. 4), so each link is a chord between two neighbouring control lines and,
swept by the segment's radius, stays inside "the central triangular block
formed by stretching the control lines symmetrically along their normal
direction by d_max" and "the cylindrical sections with a diameter of d_max".
If that region meets no obstacle, no intermediate motion collides.

This module implements that region exactly (:class:`ControlRegion`) and three
checks: the region against the obstacles (:func:`check_region`), the robot's
links against the obstacles (:func:`check_body`), and the paper's guarantee
itself, i.e. whether the links really stay in the region
(:func:`check_body_in_region`). :func:`safety_report` bundles them as JSON.

All distances are computed in closed form between convex "cores" (triangles,
segments, points) and obstacles, and a radius is subtracted afterwards: the
signed distance between ``core ⊕ ball(r)`` and a convex obstacle is the core's
signed distance minus ``r``, exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, cKDTree

from scdm._errors import Problem, SceneError
from scdm._obstacles import Box, Capsule, MeshGeometry, MeshObstacle, Obstacle, Sphere

__all__ = [
    "BodyContact",
    "BodyReport",
    "ControlRegion",
    "RegionContact",
    "RegionExit",
    "RegionExitReport",
    "RegionReport",
    "check_body",
    "check_body_in_region",
    "check_region",
    "safety_report",
]

#: Pairs evaluated per vectorised batch; bounds the temporary memory to tens of MB.
_BATCH_PAIRS = 65_536
#: Up to this many blocks, point queries evaluate every block instead of a KD-tree search.
_DENSE_BLOCKS = 32

# ============================================================================ primitives
# Every function below broadcasts over leading axes; the last axis is xyz.


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", u, v)


def _safe_div(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``num / den`` where ``den > 0``, else 0."""
    ok = den > 0.0
    return np.where(ok, num / np.where(ok, den, 1.0), 0.0)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a``-``b`` (a point when ``a == b``)."""
    d = b - a
    w = p - a
    t = np.clip(_safe_div(_dot(w, d), _dot(d, d)), 0.0, 1.0)
    return np.linalg.norm(w - t[..., None] * d, axis=-1)


def _segment_segment_distance(
    p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray
) -> np.ndarray:
    """Distance between segments ``p0``-``p1`` and ``q0``-``q1`` (Ericson's clamped solution).

    Degenerate (zero-length) segments are handled; the result is always the
    distance between two actual points of the segments.
    """
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = _dot(d1, d1)
    e = _dot(d2, d2)
    b = _dot(d1, d2)
    c = _dot(d1, r)
    f = _dot(d2, r)
    s = np.clip(_safe_div(b * f - c * e, a * e - b * b), 0.0, 1.0)
    t = _safe_div(b * s + f, e)
    s = np.where(
        t < 0.0,
        np.clip(_safe_div(-c, a), 0.0, 1.0),
        np.where(t > 1.0, np.clip(_safe_div(b - c, a), 0.0, 1.0), s),
    )
    t = np.clip(t, 0.0, 1.0)
    point_q = e <= 0.0
    s = np.where(point_q, np.clip(_safe_div(-c, a), 0.0, 1.0), s)
    t = np.where(point_q, 0.0, t)
    return np.linalg.norm(p0 + s[..., None] * d1 - q0 - t[..., None] * d2, axis=-1)


def _barycentric(
    x: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Barycentric (v, w) of ``x``'s projection on the plane of ``abc`` and a validity mask.

    The mask is False for (near-)degenerate triangles, whose plane is undefined.
    """
    v0 = b - a
    v1 = c - a
    v2 = x - a
    d00 = _dot(v0, v0)
    d01 = _dot(v0, v1)
    d11 = _dot(v1, v1)
    d20 = _dot(v2, v0)
    d21 = _dot(v2, v1)
    den = d00 * d11 - d01 * d01
    ok = den > 1e-20 * d00 * d11
    return _safe_div(d11 * d20 - d01 * d21, den), _safe_div(d00 * d21 - d01 * d20, den), ok


def _point_triangle_distance(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Distance from points to solid triangles; degenerate triangles act as segments."""
    v, w, ok = _barycentric(p, a, b, c)
    inside = ok & (v >= 0.0) & (w >= 0.0) & (v + w <= 1.0)
    foot = a + v[..., None] * (b - a) + w[..., None] * (c - a)
    edges = np.minimum(
        np.minimum(_point_segment_distance(p, a, b), _point_segment_distance(p, b, c)),
        _point_segment_distance(p, c, a),
    )
    return np.where(inside, np.minimum(np.linalg.norm(p - foot, axis=-1), edges), edges)


def _segment_triangle_distance(
    p0: np.ndarray, p1: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance between segments and solid triangles, and whether the segment pierces it.

    The minimum is attained at a segment end (point-triangle), between the
    segment and a triangle edge (segment-segment), or is 0 where the segment
    crosses the triangle's interior.
    """
    dist = np.minimum(_point_triangle_distance(p0, a, b, c), _point_triangle_distance(p1, a, b, c))
    for u, v in ((a, b), (b, c), (c, a)):
        dist = np.minimum(dist, _segment_segment_distance(p0, p1, u, v))
    n = np.cross(b - a, c - a)
    s0 = _dot(p0 - a, n)
    s1 = _dot(p1 - a, n)
    crosses = (s0 * s1 <= 0.0) & (s0 != s1)
    x = p0 + (s0 / np.where(crosses, s0 - s1, 1.0))[..., None] * (p1 - p0)
    bv, bw, ok = _barycentric(x, a, b, c)
    pierced = crosses & ok & (bv >= 0.0) & (bw >= 0.0) & (bv + bw <= 1.0)
    return np.where(pierced, 0.0, dist), pierced


def _cross_axis(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vector along ``u x v`` and whether it is defined (not near-parallel factors)."""
    axis = np.cross(u, v)
    norm = np.linalg.norm(axis, axis=-1)
    valid = norm > 1e-10 * np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1)
    return axis / np.where(valid, norm, 1.0)[..., None], valid


def _interval_overlap(
    lo_a: np.ndarray, hi_a: np.ndarray, lo_b: np.ndarray, hi_b: np.ndarray
) -> np.ndarray:
    """Overlap of intervals along an axis: negative when they are separated."""
    return np.minimum(hi_a - lo_b, hi_b - lo_a)


def _triangle_segment_signed_distance(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, p0: np.ndarray, p1: np.ndarray
) -> np.ndarray:
    """Signed distance between triangles and segments: distance, or minus the penetration depth.

    A segment piercing a triangle is separated by the shortest translation
    along one of the Minkowski difference's face normals: the triangle normal
    or an edge crossed with the segment (separating axis theorem), which is
    exact for two convex polytopes.
    """
    dist, pierced = _segment_triangle_distance(p0, p1, a, b, c)
    if not np.any(pierced):
        return dist
    a, b, c, p0, p1 = np.broadcast_arrays(a, b, c, p0, p1)
    tri = np.stack([a, b, c], axis=-2)
    seg = np.stack([p0, p1], axis=-2)
    edges = tri[..., [1, 2, 0], :] - tri
    normal, normal_ok = _cross_axis(b - a, c - a)
    crosses, crosses_ok = _cross_axis(edges, (p1 - p0)[..., None, :])
    unit = np.concatenate([normal[..., None, :], crosses], axis=-2)
    valid = np.concatenate([normal_ok[..., None], crosses_ok], axis=-1)
    pt = np.einsum("...vk,...mk->...mv", tri, unit)
    ps = np.einsum("...vk,...mk->...mv", seg, unit)
    overlap = _interval_overlap(pt.min(-1), pt.max(-1), ps.min(-1), ps.max(-1))
    depth = np.where(valid, overlap, np.inf).min(axis=-1)
    return np.where(pierced, -np.maximum(depth, 0.0), dist)


_BOX_SIGNS = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
_BOX_EDGES = np.array(
    [
        (i, j)
        for i in range(8)
        for j in range(i + 1, 8)
        if np.sum(_BOX_SIGNS[i] != _BOX_SIGNS[j]) == 1
    ]
)


def _triangle_box_signed_distance(tri: np.ndarray, boxes: Sequence[Box]) -> np.ndarray:
    """Signed distance between triangles (Q, 3, 3) and boxes: (Q, B).

    Separated pairs get the exact distance, the minimum over triangle corners
    to the box, box corners to the triangle and box edges to triangle edges.
    Intersecting pairs get minus the exact penetration depth, the smallest
    overlap over the 13 separating axes (3 box axes, the triangle normal, 9
    edge cross products). Degenerate triangles (segments, points) are handled.
    """
    centers = np.array([box.center for box in boxes])
    rotations = np.array([box.rotation for box in boxes])
    half = np.array([box.half_size for box in boxes])[None]  # (1, B, 3)
    # Box-local coordinates: local = (world - center) @ rotation.
    local = (
        np.einsum("qvk,bkj->qbvj", tri, rotations)
        - np.einsum("bk,bkj->bj", centers, rotations)[None, :, None, :]
    )
    a, b, c = local[:, :, 0], local[:, :, 1], local[:, :, 2]
    dist = np.linalg.norm(local - np.clip(local, -half[:, :, None], half[:, :, None]), axis=-1)
    dist = dist.min(axis=-1)
    corners = (_BOX_SIGNS[None] * half[0][:, None, :])[None]  # (1, B, 8, 3)
    corner_dist = _point_triangle_distance(corners, a[:, :, None], b[:, :, None], c[:, :, None])
    dist = np.minimum(dist, corner_dist.min(axis=-1))
    e0 = corners[:, :, _BOX_EDGES[:, 0], None, :]
    e1 = corners[:, :, _BOX_EDGES[:, 1], None, :]
    t0 = local[:, :, None, :, :]
    t1 = local[:, :, None, [1, 2, 0], :]
    dist = np.minimum(dist, _segment_segment_distance(e0, e1, t0, t1).min(axis=(-2, -1)))
    # Separating axes in box-local coordinates: box axes, triangle normal, edge crosses.
    tri_edges = local[:, :, [1, 2, 0], :] - local  # (Q, B, 3, 3)
    normal, normal_ok = _cross_axis(tri_edges[:, :, 0], -tri_edges[:, :, 2])
    crosses, crosses_ok = _cross_axis(np.eye(3)[:, None, :], tri_edges[:, :, None, :, :])
    lead = normal.shape[:2]
    unit = np.concatenate(
        [
            np.broadcast_to(np.eye(3), (*lead, 3, 3)),
            normal[:, :, None],
            crosses.reshape(*lead, 9, 3),
        ],
        axis=2,
    )
    valid = np.concatenate(
        [np.ones((*lead, 3), dtype=bool), normal_ok[:, :, None], crosses_ok.reshape(*lead, 9)],
        axis=2,
    )
    box_radius = np.einsum("qbmk,bk->qbm", np.abs(unit), half[0])
    proj = np.einsum("qbvk,qbmk->qbmv", local, unit)
    overlap = _interval_overlap(proj.min(-1), proj.max(-1), -box_radius, box_radius)
    depth = np.where(valid, overlap, np.inf).min(axis=-1)
    return np.where(depth >= 0.0, -depth, dist)


def _loosen(radius: np.ndarray | float) -> np.ndarray | float:
    """A search radius enlarged past rounding, so that ball queries never miss a boundary item."""
    return radius * (1.0 + 1e-9) + 1e-9


def _flatten_ball_query(lists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn cKDTree.query_ball_point's per-query lists into (query index, item index) pairs."""
    counts = np.fromiter((len(items) for items in lists), dtype=np.int64, count=len(lists))
    items = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=counts.sum())
    return np.repeat(np.arange(len(lists)), counts), items


def _pairwise_min(
    n_queries: int, qi: np.ndarray, values: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """``out[q] = min values(pairs of q)`` over candidate pairs, evaluated in batches."""
    out = np.full(n_queries, np.inf)
    for start in range(0, len(qi), _BATCH_PAIRS):
        sl = slice(start, start + _BATCH_PAIRS)
        np.minimum.at(out, qi[sl], values(np.arange(len(qi))[sl]))
    return out


def _triangle_triangle_distance(t1: np.ndarray, t2: np.ndarray) -> np.ndarray:
    """Distance between solid triangles (n, 3, 3), 0 where they intersect.

    Each triangle's three edges against the other triangle cover every
    closest-feature pair and every intersection (an edge piercing a face).
    """
    dist = np.full(len(t1), np.inf)
    for first, second in ((t1, t2), (t2, t1)):
        for i, j in ((0, 1), (1, 2), (2, 0)):
            d, _ = _segment_triangle_distance(
                first[:, i], first[:, j], second[:, 0], second[:, 1], second[:, 2]
            )
            dist = np.minimum(dist, d)
    return dist


def _mesh_point_distance(points: np.ndarray, geom: MeshGeometry) -> np.ndarray:
    """Distance from points (M, 3) to a mesh surface (exact; KD-tree pruned)."""
    ub = geom.vertex_tree.query(points)[0]
    reach = _loosen(ub + geom.max_radius)
    qi, fi = _flatten_ball_query(geom.centroid_tree.query_ball_point(points, reach))
    tris = geom.triangles
    return _pairwise_min(
        len(points),
        qi,
        lambda k: _point_triangle_distance(
            points[qi[k]], tris[fi[k], 0], tris[fi[k], 1], tris[fi[k], 2]
        ),
    )


def _mesh_core_distance(cores: np.ndarray, geom: MeshGeometry, *, segments: bool) -> np.ndarray:
    """Distance from cores (Q, 3, 3) to a mesh surface (exact).

    Two stages: the distance from each core to every triangle centroid (one
    matrix product per batch for segments) gives an upper bound ub (a centroid
    is a mesh point) and, minus the triangle's radius, a lower bound per
    triangle; only triangles whose lower bound is within ub are evaluated
    exactly. The first stage costs O(Q * F), which suits meshes of up to some
    thousands of triangles.
    """
    tris = geom.triangles
    rows = max(1, 4 * _BATCH_PAIRS // len(tris))
    found: list[tuple[np.ndarray, np.ndarray]] = []
    for start in range(0, len(cores), rows):
        chunk = cores[start : start + rows]
        if segments:
            to_centroid = _sphere_segment_distance(chunk[:, 0], chunk[:, 1], geom.centroids)
        else:
            to_centroid = _point_triangle_distance(
                geom.centroids[None], chunk[:, None, 0], chunk[:, None, 1], chunk[:, None, 2]
            )
        ub = to_centroid.min(axis=1)
        q, f = np.nonzero(to_centroid - geom.radii[None] <= _loosen(ub)[:, None])
        found.append((q + start, f))
    qi = np.concatenate([q for q, _ in found])
    fi = np.concatenate([f for _, f in found])

    def exact(sel: np.ndarray) -> np.ndarray:
        core, tri = cores[qi[sel]], tris[fi[sel]]
        if segments:
            return _segment_triangle_distance(
                core[:, 0], core[:, 1], tri[:, 0], tri[:, 1], tri[:, 2]
            )[0]
        return _triangle_triangle_distance(core, tri)

    return _pairwise_min(len(cores), qi, exact)


def _winding_number(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Generalised winding number of a closed mesh at each point (±1 inside, 0 outside).

    Sum of the triangles' solid angles (Van Oosterom and Strackee), robust
    away from the surface.
    """
    out = np.zeros(len(points))
    step = max(1, _BATCH_PAIRS // len(triangles))
    for start in range(0, len(points), step):
        rel = triangles[None] - points[start : start + step, None, None, :]
        a, b, c = rel[:, :, 0], rel[:, :, 1], rel[:, :, 2]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = _dot(a, np.cross(b, c))
        den = la * lb * lc + _dot(a, b) * lc + _dot(b, c) * la + _dot(c, a) * lb
        out[start : start + step] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def _mesh_signed_distance(cores: np.ndarray, mesh: MeshObstacle, *, segments: bool) -> np.ndarray:
    """Signed distance between cores and a mesh obstacle.

    Outside (or for a surface-only mesh): the exact distance to the triangles.
    For a watertight mesh, a core with a corner inside the solid gets minus
    the largest depth of its corners below the surface: a lower bound on the
    true penetration depth (any separating translation must move every corner
    out). A core crossing the surface with no corner inside gets 0.
    """
    geom = mesh.geometry
    dist = _mesh_core_distance(cores, geom, segments=segments)
    if not geom.solid:
        return dist
    corners = cores[:, :2] if segments else cores
    flat = corners.reshape(-1, 3)
    inside = np.zeros(len(flat), dtype=bool)
    in_box = np.all((flat >= geom.bounds[0]) & (flat <= geom.bounds[1]), axis=1)
    if np.any(in_box):
        inside[in_box] = np.abs(_winding_number(flat[in_box], geom.triangles)) > 0.5
    if not np.any(inside):
        return dist
    depth = np.zeros(len(flat))
    depth[inside] = _mesh_point_distance(flat[inside], geom)
    depth = depth.reshape(corners.shape[:2]).max(axis=1)
    return np.where(inside.reshape(corners.shape[:2]).any(axis=1), -depth, dist)


def _rowwise(fn: Callable[[slice], np.ndarray], rows: int, cols: int, cost: int) -> np.ndarray:
    """Evaluate ``fn`` on row slices so that each batch holds about ``_BATCH_PAIRS`` pairs."""
    step = max(1, _BATCH_PAIRS // max(1, cols * cost))
    parts = [fn(slice(start, min(start + step, rows))) for start in range(0, rows, step)]
    return np.concatenate(parts, axis=0) if parts else fn(slice(0, 0))


def _sphere_segment_distance(a: np.ndarray, b: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Distance from sphere centres (S, 3) to segments a-b (M, 3): (M, S).

    Written with matrix products (no (M, S, 3) temporaries) so that thousands
    of links against hundreds of spheres take milliseconds. Coordinates are
    centred first to limit cancellation; the error stays below 1e-9 of the
    scene's extent near distances of the order of the radii.
    """
    origin = centers.mean(axis=0)
    a = a - origin
    c = centers - origin
    d = b - origin - a
    dd = _dot(d, d)
    wd = d @ c.T - _dot(a, d)[:, None]
    ww = _dot(c, c)[None, :] - 2.0 * (a @ c.T) + _dot(a, a)[:, None]
    t = np.clip(wd * _safe_div(np.ones_like(dd), dd)[:, None], 0.0, 1.0)
    return np.sqrt(np.maximum(ww - 2.0 * t * wd + t * t * dd[:, None], 0.0))


def _obstacle_signed_distances(
    cores: np.ndarray, obstacles: Sequence[Obstacle], *, segments: bool
) -> np.ndarray:
    """Signed distance between each core and each obstacle solid: (Q, O).

    Args:
        cores: Triangles (Q, 3, 3); with ``segments`` the third corner repeats
            the second, i.e. each core is the segment ``cores[:, 0]``-``cores[:, 1]``.
        obstacles: The obstacles, in report order.
        segments: Whether all cores are segments (faster formulas apply).

    Returns:
        Distance where separated, minus the penetration depth where they
        intersect (exact for primitives, a lower bound on the depth for meshes).
    """
    out = np.empty((len(cores), len(obstacles)))
    a, b, c = cores[:, 0], cores[:, 1], cores[:, 2]
    groups: dict[type, list[int]] = {}
    for index, obstacle in enumerate(obstacles):
        groups.setdefault(type(obstacle), []).append(index)
    q = len(cores)
    if Sphere in groups:
        idx = groups[Sphere]
        centers = np.array([obstacles[i].center for i in idx])
        radii = np.array([obstacles[i].radius for i in idx])
        if segments:
            dist = _rowwise(lambda s: _sphere_segment_distance(a[s], b[s], centers), q, len(idx), 1)
        else:
            dist = _rowwise(
                lambda s: _point_triangle_distance(
                    centers[None], a[s, None], b[s, None], c[s, None]
                ),
                q,
                len(idx),
                8,
            )
        out[:, idx] = dist - radii
    if Capsule in groups:
        idx = groups[Capsule]
        ca = np.array([obstacles[i].a for i in idx])[None]
        cb = np.array([obstacles[i].b for i in idx])[None]
        radii = np.array([obstacles[i].radius for i in idx])
        if segments:
            sd = _rowwise(
                lambda s: _segment_segment_distance(a[s, None], b[s, None], ca, cb), q, len(idx), 4
            )
        else:
            sd = _rowwise(
                lambda s: _triangle_segment_signed_distance(
                    a[s, None], b[s, None], c[s, None], ca, cb
                ),
                q,
                len(idx),
                40,
            )
        out[:, idx] = sd - radii
    if Box in groups:
        idx = groups[Box]
        boxes = [obstacles[i] for i in idx]
        out[:, idx] = _rowwise(
            lambda s: _triangle_box_signed_distance(cores[s], boxes), q, len(idx), 400
        )
    for index in groups.get(MeshObstacle, []):
        out[:, index] = _mesh_signed_distance(cores, obstacles[index], segments=segments)
    return out


# ============================================================================ the region


def _as_points(value: object, location: str, *, min_count: int) -> np.ndarray:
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


def _as_length(value: object, location: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise SceneError([Problem(location, f"must be a positive number, got {value!r}")])
    if not (math.isfinite(value) and value > 0):
        raise SceneError([Problem(location, f"must be a positive number, got {value!r}")])
    return float(value)


@functools.lru_cache(maxsize=8)
def _ball_polytope(subdivisions: int, fit: Literal["outer", "inner"]) -> np.ndarray:
    """Vertices of a unit-ball polytope: inscribed in the ball ("inner") or containing it."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    vertices = np.asarray(sphere.vertices, dtype=np.float64)
    if fit == "inner":
        return vertices
    face_normals = np.asarray(sphere.face_normals)
    inradius = np.min(np.einsum("fk,fk->f", face_normals, vertices[sphere.faces[:, 0]]))
    return vertices / inradius


def _convex_hull_mesh(points: np.ndarray) -> trimesh.Trimesh:
    """Watertight, outward-oriented convex hull of ``points`` (qhull, no vertex merging)."""
    hull = ConvexHull(points)
    faces = hull.simplices.copy()
    corners = points[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    flip = np.einsum("fk,fk->f", normals, hull.equations[:, :3]) < 0.0
    faces[flip] = faces[flip][:, ::-1]
    used, faces = np.unique(faces, return_inverse=True)
    return trimesh.Trimesh(points[used], faces.reshape(-1, 3), process=False)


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

    Attributes:
        control_points: Control points (K, 3), K >= 2, read-only.
        diameter: d_max, the region's diameter (> 0), usually the body's.
    """

    control_points: np.ndarray
    diameter: float
    _meshes: dict[tuple[int, int, str], trimesh.Trimesh] = dataclasses.field(
        default_factory=dict, init=False, repr=False
    )

    def __post_init__(self) -> None:
        points = _as_points(self.control_points, "control_points", min_count=2)
        points.setflags(write=False)
        object.__setattr__(self, "control_points", points)
        object.__setattr__(self, "diameter", _as_length(self.diameter, "diameter"))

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
        p = self.control_points
        if len(p) == 2:
            return np.stack([p[0], p[1], p[1]])[None]
        return np.stack([p[:-2], p[1:-1], p[2:]], axis=1)

    @functools.cached_property
    def control_lines(self) -> np.ndarray:
        """Control lines as degenerate triangles (K - 1, 3, 3): (C_i, C_{i+1}, C_{i+1})."""
        p = self.control_points
        return np.stack([p[:-1], p[1:], p[1:]], axis=1)

    @functools.cached_property
    def _block_bounds(self) -> tuple[np.ndarray, np.ndarray, cKDTree]:
        """Block bounding balls (centres, radii) and a KD-tree over the centres."""
        centers = self.blocks.mean(axis=1)
        radii = np.linalg.norm(self.blocks - centers[:, None], axis=-1).max(axis=1)
        return centers, radii, cKDTree(centers)

    @functools.cached_property
    def _point_tree(self) -> cKDTree:
        return cKDTree(self.control_points)

    def _candidates(self, centers: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (query, block) whose balls (centre, reach) and block bounding balls meet."""
        block_centers, block_radii, tree = self._block_bounds
        query = tree.query_ball_point(centers, _loosen(reach + block_radii.max()))
        qi, bj = _flatten_ball_query(query)
        gap = np.linalg.norm(centers[qi] - block_centers[bj], axis=1)
        keep = gap <= _loosen(reach[qi] + block_radii[bj])
        return qi[keep], bj[keep]

    def _core_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from points (M, 3) to the union of block triangles (exact).

        Few blocks: all pairs. Many: the distance to the nearest control point
        bounds the answer, and only blocks within that bound are evaluated.
        """
        tri = self.blocks
        if len(tri) <= _DENSE_BLOCKS:
            return _rowwise(
                lambda s: _point_triangle_distance(
                    points[s, None], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
                ).min(axis=1),
                len(points),
                len(tri),
                4,
            )
        ub = self._point_tree.query(points)[0]
        qi, bj = self._candidates(points, ub)
        return _pairwise_min(
            len(points),
            qi,
            lambda k: _point_triangle_distance(
                points[qi[k]], tri[bj[k], 0], tri[bj[k], 1], tri[bj[k], 2]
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
        self, a: np.ndarray, b: np.ndarray, radius: float, *, tol: float = 1e-6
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
        rho = self.radius - float(radius) + tol
        inside = np.zeros(len(a), dtype=bool)
        if rho < 0.0 or len(a) == 0:
            return inside.reshape(shape)
        mid = (a + b) / 2.0
        half = np.linalg.norm(b - a, axis=1) / 2.0
        qi, bj = self._candidates(mid, half + rho)
        tri = self.blocks
        ends = np.empty(len(qi))
        for start in range(0, len(qi), _BATCH_PAIRS):
            sl = slice(start, start + _BATCH_PAIRS)
            t = tri[bj[sl]]
            ends[sl] = np.maximum(
                _point_triangle_distance(a[qi[sl]], t[:, 0], t[:, 1], t[:, 2]),
                _point_triangle_distance(b[qi[sl]], t[:, 0], t[:, 1], t[:, 2]),
            )
        np.logical_or.at(inside, qi[ends <= rho], True)
        rest = ~inside[qi] & (half[qi] > 0.0)
        if np.any(rest):
            qi, bj = qi[rest], bj[rest]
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
        tri = self.blocks
        rows = max(1, _BATCH_PAIRS // (4 * t.shape[1]))
        for start in range(0, len(qi), rows):
            q, j = qi[start : start + rows], bj[start : start + rows]
            points = a[q, None] + t[q][..., None] * (b - a)[q, None]
            corners = tri[j, None]
            dist = _point_triangle_distance(
                points, corners[..., 0, :], corners[..., 1, :], corners[..., 2, :]
            )
            np.minimum.at(out, q, dist)
        return out

    def block_mesh(
        self, block: int, *, subdivisions: int = 2, fit: Literal["outer", "inner"] = "outer"
    ) -> trimesh.Trimesh:
        """Closed convex mesh of one piece B_j ⊕ ball(r), cached.

        The ball is replaced by an icosphere polytope with ``subdivisions``;
        ``fit="outer"`` circumscribes it (the mesh contains the exact piece,
        overshooting by at most 1.8 % of r at 2 subdivisions) and
        ``fit="inner"`` inscribes it (the mesh lies inside the piece).
        """
        key = (block, subdivisions, fit)
        if key not in self._meshes:
            ball = _ball_polytope(subdivisions, fit) * self.radius
            points = (self.blocks[block][:, None, :] + ball[None]).reshape(-1, 3)
            self._meshes[key] = _convex_hull_mesh(points)
        return self._meshes[key]

    def mesh(
        self, *, subdivisions: int = 2, fit: Literal["outer", "inner"] = "outer"
    ) -> trimesh.Trimesh:
        """Mesh of the region for display and export: one closed convex shell per block.

        The shells overlap where the blocks do (no boolean union is computed:
        no boolean engine is available without extra dependencies), so the
        result is watertight and consistently oriented, but not a single
        boundary surface, and its ``volume`` counts overlaps more than once.
        Block shells are cached; see :meth:`with_point` for fast updates.
        """
        shells = [
            self.block_mesh(j, subdivisions=subdivisions, fit=fit) for j in range(self.n_blocks)
        ]
        offsets = np.cumsum([0] + [len(shell.vertices) for shell in shells[:-1]])
        vertices = np.concatenate([shell.vertices for shell in shells])
        faces = np.concatenate(
            [shell.faces + off for shell, off in zip(shells, offsets, strict=True)]
        )
        return trimesh.Trimesh(vertices, faces, process=False)

    def with_point(self, index: int, point: np.ndarray) -> ControlRegion:
        """A copy with control point ``index`` moved to ``point``, sharing unchanged meshes.

        Only the (at most three) blocks that use the moved point get new shells
        when :meth:`mesh` is next called; the others are reused as they are.
        """
        k = len(self.control_points)
        if not -k <= index < k:
            raise IndexError(f"control point index {index} out of range for {k} points")
        index %= k
        points = self.control_points.copy()
        points[index] = np.asarray(point, dtype=np.float64)
        region = ControlRegion(points, self.diameter)
        affected = set(range(max(index - 2, 0), index + 1)) if k > 2 else {0}
        region._meshes.update(
            {key: mesh for key, mesh in self._meshes.items() if key[0] not in affected}
        )
        return region


def _clip_halfspace(
    lo: np.ndarray, hi: np.ndarray, alpha: np.ndarray, beta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Intersect t-intervals with {t : alpha + beta * t >= 0}."""
    root = _safe_div(-alpha, np.abs(beta)) * np.sign(beta)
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
        has, _safe_div(-qb - root, qa), np.where((qa <= 0.0) & (qc <= 0.0), -np.inf, np.inf)
    )
    hi = np.where(
        has, _safe_div(-qb + root, qa), np.where((qa <= 0.0) & (qc <= 0.0), np.inf, -np.inf)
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
    p: np.ndarray, d: np.ndarray, tri: np.ndarray, rho: float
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
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    _, _, flat_ok = _barycentric(tri[:, 0], tri[:, 0], tri[:, 1], tri[:, 2])
    unit = normal / np.where(flat_ok, np.linalg.norm(normal, axis=1), 1.0)[:, None]
    plo = np.full(len(p), -np.inf)
    phi = np.full(len(p), np.inf)
    h0 = _dot(p - tri[:, 0], unit)
    hd = _dot(d, unit)
    plo, phi = _clip_halfspace(plo, phi, rho - h0, -hd)
    plo, phi = _clip_halfspace(plo, phi, rho + h0, hd)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        inward = np.cross(unit, tri[:, j] - tri[:, i])
        plo, phi = _clip_halfspace(plo, phi, _dot(p - tri[:, i], inward), _dot(d, inward))
    plo = np.where(flat_ok, plo, np.inf)
    phi = np.where(flat_ok, phi, -np.inf)
    return _hull(lo, hi, plo, phi)


def _line_sphere(w: np.ndarray, d: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """t-interval where |w + t d| <= rho."""
    return _quadratic_interval(_dot(d, d), _dot(w, d), _dot(w, w) - rho * rho)


def _line_cylinder(
    w: np.ndarray, d: np.ndarray, axis: np.ndarray, rho: float
) -> tuple[np.ndarray, np.ndarray]:
    """t-interval where w + t d is within rho of the axis segment's cylinder (no caps)."""
    length = np.linalg.norm(axis, axis=1)
    u = axis / np.where(length > 0.0, length, 1.0)[:, None]
    wu = _dot(w, u)
    du = _dot(d, u)
    wp = w - wu[:, None] * u
    dp = d - du[:, None] * u
    lo, hi = _quadratic_interval(_dot(dp, dp), _dot(dp, wp), _dot(wp, wp) - rho * rho)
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
    between the triangle and the obstacle minus r; it is exact when positive
    and, when negative, minus the obstacle's depth into the piece (exact for
    spheres, capsules and boxes, a lower bound for meshes). The control line
    named for a contact is the one of the block's two lines nearest the
    obstacle.
    """
    if not obstacles:
        return RegionReport((), math.inf, None, None, None)
    clearance = _obstacle_signed_distances(region.blocks, obstacles, segments=False)
    clearance -= region.radius
    lines = _obstacle_signed_distances(region.control_lines, obstacles, segments=True)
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
        nearest_obstacle=obstacles[o].name,
        nearest_block=int(j),
        nearest_control_line=int(nearest_line[j, o]),
    )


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
    meshes by exact segment-triangle distances after a centroid-distance
    pruning pass (O(links x triangles), fine up to some thousands of
    triangles), with a lower bound on the depth inside a watertight mesh.

    Args:
        joints: Joint points (T, N+1, 3), tail first, one row per cycle; a
            single configuration (N+1, 3) is accepted as T = 1.
        obstacles: The obstacles.
        diameter: The body's diameter (> 0).
    """
    joints = _as_joints(joints)
    radius = _as_length(diameter, "diameter") / 2.0
    cycles, n_links = joints.shape[0], joints.shape[1] - 1
    names = tuple(obstacle.name for obstacle in obstacles)
    if not obstacles:
        return BodyReport(np.full((cycles, n_links), np.inf), np.full((cycles, n_links), -1), names)
    a = joints[:, :-1].reshape(-1, 3)
    b = joints[:, 1:].reshape(-1, 3)
    cores = np.stack([a, b, b], axis=1)
    clearance = _obstacle_signed_distances(cores, obstacles, segments=True) - radius
    nearest = clearance.argmin(axis=1)
    best = clearance[np.arange(len(clearance)), nearest]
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
    joints: np.ndarray, region: ControlRegion, *, diameter: float, tol: float = 1e-6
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
    radius = _as_length(diameter, "diameter") / 2.0
    a, b = joints[:, :-1], joints[:, 1:]
    inside = region.contains_capsules(a, b, radius, tol=tol)
    excess = np.zeros(inside.shape)
    if not inside.all():
        excess[~inside] = np.maximum(region.capsule_excess(a[~inside], b[~inside], radius), 0.0)
    return RegionExitReport(inside, excess)


def safety_report(
    *,
    control_points: np.ndarray,
    diameter: float,
    obstacles: Sequence[Obstacle],
    joints: np.ndarray | None = None,
    head_lengths: np.ndarray | None = None,
    free_links: np.ndarray | None = None,
) -> dict[str, Any]:
    """All safety checks of a scene as one JSON-ready dict (for ``scdm check``).

    ``free_links`` (T, N), when given, says which links the region check
    applies to: links still wound on a drum lie on the drum's arc, not on
    the base control lines, and are the base's business, not the region's.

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


def _head_labels(head_lengths: object, cycles: int) -> list[float] | list[int]:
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
