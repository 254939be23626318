"""Exact distance kernels between convex cores (points, segments, triangles) and obstacles.

All distances are computed in closed form between convex "cores" and
obstacles, and a radius is subtracted afterwards: the signed distance
between ``core (+) ball(r)`` and a convex obstacle is the core's signed
distance minus ``r``, exactly. Every function broadcasts over leading axes;
the last axis is xyz.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from scdm.scene.obstacles import Box, Capsule, MeshGeometry, MeshObstacle, Obstacle, Sphere
from scdm.tolerances import QUERY_LOOSEN_RTOL

#: Pairs evaluated per vectorised batch; bounds the temporary memory to tens of MB.
BATCH_PAIRS = 65_536
#: Up to this many blocks, point queries evaluate every block instead of a KD-tree search.
DENSE_BLOCKS = 32
#: From this many triangles on, segments and points find their nearest triangle of a mesh
#: through its bounding-volume hierarchy (python-fcl, one query each) instead of the
#: vectorised all-centroids pass, whose cost grows with links x triangles.
BVH_MIN_TRIANGLES = 256
#: A pseudonormal sign is trusted when |(p - q) . n| exceeds this share of |p - q| |n|;
#: below it (a point almost tangent to a sharp feature) the winding number decides.
SIGN_SHARE = 1e-3

# ============================================================================ primitives
# Every function below broadcasts over leading axes; the last axis is xyz.


def dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", u, v)


def safe_div(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``num / den`` where ``den > 0``, else 0."""
    ok = den > 0.0
    return np.where(ok, num / np.where(ok, den, 1.0), 0.0)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a``-``b`` (a point when ``a == b``)."""
    d = b - a
    w = p - a
    t = np.clip(safe_div(dot(w, d), dot(d, d)), 0.0, 1.0)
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
    a = dot(d1, d1)
    e = dot(d2, d2)
    b = dot(d1, d2)
    c = dot(d1, r)
    f = dot(d2, r)
    s = np.clip(safe_div(b * f - c * e, a * e - b * b), 0.0, 1.0)
    t = safe_div(b * s + f, e)
    s = np.where(
        t < 0.0,
        np.clip(safe_div(-c, a), 0.0, 1.0),
        np.where(t > 1.0, np.clip(safe_div(b - c, a), 0.0, 1.0), s),
    )
    t = np.clip(t, 0.0, 1.0)
    point_q = e <= 0.0
    s = np.where(point_q, np.clip(safe_div(-c, a), 0.0, 1.0), s)
    t = np.where(point_q, 0.0, t)
    return np.linalg.norm(p0 + s[..., None] * d1 - q0 - t[..., None] * d2, axis=-1)


def barycentric(
    x: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Barycentric (v, w) of ``x``'s projection on the plane of ``abc`` and a validity mask.

    The mask is False for (near-)degenerate triangles, whose plane is undefined.
    """
    v0 = b - a
    v1 = c - a
    v2 = x - a
    d00 = dot(v0, v0)
    d01 = dot(v0, v1)
    d11 = dot(v1, v1)
    d20 = dot(v2, v0)
    d21 = dot(v2, v1)
    den = d00 * d11 - d01 * d01
    ok = den > 1e-20 * d00 * d11
    return safe_div(d11 * d20 - d01 * d21, den), safe_div(d00 * d21 - d01 * d20, den), ok


def point_triangle_distance(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Distance from points to solid triangles; degenerate triangles act as segments."""
    v, w, ok = barycentric(p, a, b, c)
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
    dist = np.minimum(point_triangle_distance(p0, a, b, c), point_triangle_distance(p1, a, b, c))
    for u, v in ((a, b), (b, c), (c, a)):
        dist = np.minimum(dist, _segment_segment_distance(p0, p1, u, v))
    n = np.cross(b - a, c - a)
    s0 = dot(p0 - a, n)
    s1 = dot(p1 - a, n)
    crosses = (s0 * s1 <= 0.0) & (s0 != s1)
    x = p0 + (s0 / np.where(crosses, s0 - s1, 1.0))[..., None] * (p1 - p0)
    bv, bw, ok = barycentric(x, a, b, c)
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
    corner_dist = point_triangle_distance(corners, a[:, :, None], b[:, :, None], c[:, :, None])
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


def _segment_box_signed_distance(
    p0: np.ndarray, p1: np.ndarray, boxes: Sequence[Box]
) -> np.ndarray:
    """Signed distance between segments p0-p1 (Q, 3) and boxes: (Q, B).

    :func:`_triangle_box_signed_distance` for a segment, at a third of its
    cost. Separated pairs get the exact distance: the minimum over the
    segment's ends to the box and the box's 12 edges to the segment (a
    closest pair has an end of the segment or an edge of the box in it, or
    is tied with one that has). Intersecting pairs get minus the exact
    penetration depth, the smallest overlap over the 6 separating axes of a
    segment and a box (3 box axes, 3 box axes crossed with the segment).
    """
    centers = np.array([box.center for box in boxes])
    rotations = np.array([box.rotation for box in boxes])
    half = np.array([box.half_size for box in boxes])[None]  # (1, B, 3)
    offset = np.einsum("bk,bkj->bj", centers, rotations)[None]
    a = np.einsum("qk,bkj->qbj", p0, rotations) - offset  # box-local: (world - c) @ R
    b = np.einsum("qk,bkj->qbj", p1, rotations) - offset
    dist = np.minimum(
        np.linalg.norm(a - np.clip(a, -half, half), axis=-1),
        np.linalg.norm(b - np.clip(b, -half, half), axis=-1),
    )
    corners = (_BOX_SIGNS[None] * half[0][:, None, :])[None]  # (1, B, 8, 3)
    e0 = corners[:, :, _BOX_EDGES[:, 0]]
    e1 = corners[:, :, _BOX_EDGES[:, 1]]
    edge_dist = _segment_segment_distance(a[:, :, None], b[:, :, None], e0, e1)
    dist = np.minimum(dist, edge_dist.min(axis=-1))
    crosses, crosses_ok = _cross_axis(np.eye(3), (b - a)[:, :, None, :])  # (Q, B, 3, 3)
    lead = dist.shape
    unit = np.concatenate([np.broadcast_to(np.eye(3), (*lead, 3, 3)), crosses], axis=2)
    valid = np.concatenate([np.ones((*lead, 3), dtype=bool), crosses_ok], axis=2)
    box_radius = np.einsum("qbmk,bk->qbm", np.abs(unit), half[0])
    pa = np.einsum("qbk,qbmk->qbm", a, unit)
    pb = np.einsum("qbk,qbmk->qbm", b, unit)
    overlap = _interval_overlap(np.minimum(pa, pb), np.maximum(pa, pb), -box_radius, box_radius)
    depth = np.where(valid, overlap, np.inf).min(axis=-1)
    return np.where(depth >= 0.0, -depth, dist)


def loosen(radius: np.ndarray | float) -> np.ndarray | float:
    """A search radius enlarged past rounding, so that ball queries never miss a boundary item."""
    return radius * (1.0 + QUERY_LOOSEN_RTOL) + QUERY_LOOSEN_RTOL


def flatten_ball_query(lists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn KDTree.query_ball_point's per-query lists into (query index, item index) pairs."""
    counts = np.fromiter((len(items) for items in lists), dtype=np.int64, count=len(lists))
    items = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=counts.sum())
    return np.repeat(np.arange(len(lists)), counts), items


def pairwise_min(
    n_queries: int, qi: np.ndarray, values: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """``out[q] = min values(pairs of q)`` over candidate pairs, evaluated in batches."""
    out = np.full(n_queries, np.inf)
    for start in range(0, len(qi), BATCH_PAIRS):
        sl = slice(start, start + BATCH_PAIRS)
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
    reach = loosen(ub + geom.max_radius)
    qi, fi = flatten_ball_query(geom.centroid_tree.query_ball_point(points, reach))
    tris = geom.triangles
    return pairwise_min(
        len(points),
        qi,
        lambda k: point_triangle_distance(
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
    rows = max(1, 4 * BATCH_PAIRS // len(tris))
    found: list[tuple[np.ndarray, np.ndarray]] = []
    for start in range(0, len(cores), rows):
        chunk = cores[start : start + rows]
        if segments:
            to_centroid = _sphere_segment_distance(chunk[:, 0], chunk[:, 1], geom.centroids)
        else:
            to_centroid = point_triangle_distance(
                geom.centroids[None], chunk[:, None, 0], chunk[:, None, 1], chunk[:, None, 2]
            )
        ub = to_centroid.min(axis=1)
        q, f = np.nonzero(to_centroid - geom.radii[None] <= np.asarray(loosen(ub))[:, None])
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

    return pairwise_min(len(cores), qi, exact)


def _winding_number(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Generalised winding number of a closed mesh at each point (±1 inside, 0 outside).

    Sum of the triangles' solid angles (Van Oosterom and Strackee), robust
    away from the surface.
    """
    out = np.zeros(len(points))
    step = max(1, BATCH_PAIRS // len(triangles))
    for start in range(0, len(points), step):
        rel = triangles[None] - points[start : start + step, None, None, :]
        a, b, c = rel[:, :, 0], rel[:, :, 1], rel[:, :, 2]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = dot(a, np.cross(b, c))
        den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
        out[start : start + step] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def _unit_z_frames(d: np.ndarray) -> np.ndarray:
    """Rotations (M, 3, 3) whose third column is the unit vector of each ``d`` (M, 3).

    Zero vectors get the identity (their capsule is a point).
    """
    length = np.linalg.norm(d, axis=1)
    z = np.where(length[:, None] > 0.0, d / np.where(length > 0.0, length, 1.0)[:, None], 0.0)
    z[length <= 0.0] = (0.0, 0.0, 1.0)
    helper = np.where(np.abs(z[:, [0]]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1)[:, None]
    return np.stack([x, np.cross(z, x), z], axis=2)


def _nearest_triangles(
    a: np.ndarray, b: np.ndarray, mesh: MeshObstacle
) -> tuple[np.ndarray, np.ndarray]:
    """A nearest triangle of a mesh to each segment a-b (M, 3), and the exact distance to it.

    Points where ``a == b``. python-fcl answers the distance between a
    radius-0 capsule (a point when ``a == b``) and the mesh through its BVH,
    with the triangle that attains it (within its GJK tolerance, ~1e-9 mm);
    that triangle is then evaluated with the exact kernels, so the distance
    returned is an exact one to a triangle of the mesh. One query per
    segment, O(log F) each: 50-150 us at 100,000 triangles.
    """
    import fcl  # a compiled extension: loaded only where a large mesh is queried

    model = mesh.bvh.model
    length = np.linalg.norm(b - a, axis=1)
    centre = (a + b) / 2.0
    frames = _unit_z_frames(b - a)
    request = fcl.DistanceRequest()
    nearest = np.empty(len(a), dtype=np.int64)
    # One query object per distinct length (a robot's links share theirs), moved to each link.
    queries: dict[float, Any] = {}
    for i in range(len(a)):
        key = float(length[i])
        query = queries.get(key)
        if query is None:
            shape = fcl.Capsule(0.0, key) if key > 0.0 else fcl.Sphere(0.0)
            query = queries[key] = fcl.CollisionObject(shape, fcl.Transform())
        query.setTransform(fcl.Transform(frames[i], centre[i]))
        result = fcl.DistanceResult()
        fcl.distance(model, query, request, result)
        nearest[i] = result.b1  # the mesh is the first object: b1 is its primitive
    tri = mesh.geometry.triangles[nearest]
    if np.array_equal(a, b):
        return nearest, point_triangle_distance(a, tri[:, 0], tri[:, 1], tri[:, 2])
    return nearest, _segment_triangle_distance(a, b, tri[:, 0], tri[:, 1], tri[:, 2])[0]


def closest_point_on_triangle(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closest points of solid triangles to points (M, 3), and the feature each lies on.

    Ericson's Voronoi-region tests (Real-Time Collision Detection, 5.1.5).
    Features: 0, 1, 2 the corners a, b, c; 3, 4, 5 the edges ab, bc, ca
    (edge k runs from corner k to k + 1); 6 the interior.
    """
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    regions = [
        (d1 <= 0.0) & (d2 <= 0.0),
        (d3 >= 0.0) & (d4 <= d3),
        (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0),
        (d6 >= 0.0) & (d5 <= d6),
        (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0),
        (va <= 0.0) & (d4 - d3 >= 0.0) & (d5 - d6 >= 0.0),
    ]
    # Ericson's order: A, B, AB, C, AC, BC, then the interior.
    codes = np.select(regions, [0, 1, 3, 2, 5, 4], default=6)
    t_ab = safe_div(d1, d1 - d3)
    t_ac = safe_div(d2, d2 - d6)
    t_bc = safe_div(d4 - d3, (d4 - d3) + (d5 - d6))
    den = va + vb + vc
    v, w = safe_div(vb, den), safe_div(vc, den)
    q = np.select(
        [(codes == k)[:, None] for k in range(6)],
        [
            a,
            b,
            c,
            a + t_ab[:, None] * ab,
            b + t_bc[:, None] * (c - b),
            a + t_ac[:, None] * ac,
        ],
        default=a + v[:, None] * ab + w[:, None] * ac,
    )
    return q, codes


def _bvh_inside_and_depth(points: np.ndarray, mesh: MeshObstacle) -> tuple[np.ndarray, np.ndarray]:
    """Whether points (M, 3) are inside a closed mesh, and their distance to its surface.

    The nearest triangle comes from the BVH, the distance from the exact
    point-triangle kernel, and the side from the angle-weighted pseudonormal
    of the closest feature (:attr:`~scdm.scene.obstacles.MeshBVH`). Points
    whose sign the pseudonormal leaves in doubt (nearly tangent to a sharp
    feature, a degenerate triangle) and meshes that are not consistently
    wound get the generalised winding number, as every point did before.
    The pseudonormal sign assumes a mesh that does not intersect itself;
    where one does, the two may disagree inside the overlap (there the
    winding number is 2 or more, or cancels), which neither treats well.
    """
    geom, bvh = mesh.geometry, mesh.bvh
    if not bvh.oriented:
        inside = np.abs(_winding_number(points, geom.triangles)) > 0.5
        return inside, _mesh_point_distance(points, geom)
    idx, depth = _nearest_triangles(points, points, mesh)
    tri = geom.triangles[idx]
    q, feature = closest_point_on_triangle(points, tri[:, 0], tri[:, 1], tri[:, 2])
    rows = np.arange(len(points))
    normals = np.concatenate(
        [bvh.vertex_normals[idx], bvh.edge_normals[idx], bvh.face_normals[idx][:, None]], axis=1
    )[rows, feature]
    away = points - q
    side = dot(away, normals)
    doubt = np.abs(side) <= SIGN_SHARE * np.linalg.norm(away, axis=1) * np.linalg.norm(
        normals, axis=1
    )
    inside = side < 0.0
    if np.any(doubt):
        inside[doubt] = np.abs(_winding_number(points[doubt], geom.triangles)) > 0.5
    return inside, depth


def _mesh_signed_distance(cores: np.ndarray, mesh: MeshObstacle, *, segments: bool) -> np.ndarray:
    """Signed distance between cores and a mesh obstacle.

    Outside (or for a surface-only mesh): the exact distance to the triangles.
    For a watertight mesh, a core with a corner inside the solid gets minus
    the largest depth of its corners below the surface: a lower bound on the
    true penetration depth (any separating translation must move every corner
    out). A core crossing the surface with no corner inside gets 0.
    """
    geom = mesh.geometry
    large = len(geom.triangles) >= BVH_MIN_TRIANGLES
    if segments and large and len(cores):
        a, b = cores[:, 0], cores[:, 1]
        dist = _nearest_triangles(a, b, mesh)[1]
    else:
        dist = _mesh_core_distance(cores, geom, segments=segments)
    if not geom.solid:
        return dist
    corners = cores[:, :2] if segments else cores
    flat = corners.reshape(-1, 3)
    inside = np.zeros(len(flat), dtype=bool)
    depth = np.zeros(len(flat))
    in_box = np.all((flat >= geom.bounds[0]) & (flat <= geom.bounds[1]), axis=1)
    if np.any(in_box) and large:
        inside[in_box], depth[in_box] = _bvh_inside_and_depth(flat[in_box], mesh)
    elif np.any(in_box):
        inside[in_box] = np.abs(_winding_number(flat[in_box], geom.triangles)) > 0.5
        if np.any(inside):
            depth[inside] = _mesh_point_distance(flat[inside], geom)
    if not np.any(inside):
        return dist
    depth = np.where(inside, depth, 0.0).reshape(corners.shape[:2]).max(axis=1)
    return np.where(inside.reshape(corners.shape[:2]).any(axis=1), -depth, dist)


def rowwise(fn: Callable[[slice], np.ndarray], rows: int, cols: int, cost: int) -> np.ndarray:
    """Evaluate ``fn`` on row slices so that each batch holds about ``BATCH_PAIRS`` pairs."""
    step = max(1, BATCH_PAIRS // max(1, cols * cost))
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
    dd = dot(d, d)
    wd = d @ c.T - dot(a, d)[:, None]
    ww = dot(c, c)[None, :] - 2.0 * (a @ c.T) + dot(a, a)[:, None]
    t = np.clip(wd * safe_div(np.ones_like(dd), dd)[:, None], 0.0, 1.0)
    return np.sqrt(np.maximum(ww - 2.0 * t * wd + t * t * dd[:, None], 0.0))


def bounding_balls(obstacles: Sequence[Obstacle]) -> tuple[np.ndarray, np.ndarray]:
    """A ball holding each obstacle: centres (O, 3) and radii (O,).

    Radii are loosened past rounding (except a sphere's, which is its own
    ball), so that a distance to the ball stays below the exact one.
    """
    centres, radii = [], []
    for ob in obstacles:
        if isinstance(ob, Sphere):
            centre, reach = ob.center, ob.radius
        elif isinstance(ob, Capsule):
            centre = (ob.a + ob.b) / 2.0
            reach = float(np.linalg.norm(ob.b - ob.a)) / 2.0 + ob.radius
        elif isinstance(ob, Box):
            centre, reach = ob.center, float(np.linalg.norm(ob.half_size))
        else:
            corners = ob.geometry.triangles.reshape(-1, 3)
            centre = ob.geometry.bounds.mean(axis=0)
            reach = float(np.linalg.norm(corners - centre, axis=1).max())
        if not isinstance(ob, Sphere):
            reach = reach * (1.0 + 1e-12) + 1e-9  # the bound stays below under rounding
        centres.append(np.asarray(centre, dtype=float))
        radii.append(reach)
    return np.array(centres), np.array(radii)


def _slab_separation(a: np.ndarray, b: np.ndarray, obstacle: Obstacle) -> np.ndarray | None:
    """A lower bound on the distance from segments a-b (M, 3) to a box or a mesh, or None.

    The largest gap, over a box's three axes (a mesh's bounding box's), between
    the segment's and the obstacle's projections: projecting is 1-Lipschitz.
    Zero where they overlap on every axis; exact for a wall the link faces
    squarely, where the bounding ball says little.
    """
    if isinstance(obstacle, Box):
        axes, centre, half = obstacle.rotation, obstacle.center, obstacle.half_size
    elif isinstance(obstacle, MeshObstacle):
        low, high = obstacle.geometry.bounds
        axes, centre, half = np.eye(3), (low + high) / 2.0, (high - low) / 2.0
    else:
        return None
    pa = (a - centre) @ axes  # box-local coordinates: columns of the rotation are its axes
    pb = (b - centre) @ axes
    gap = np.maximum(np.minimum(pa, pb) - half, -half - np.maximum(pa, pb))
    return np.maximum(gap, 0.0).max(axis=1) * (1.0 - 1e-12) - 1e-9  # stays below under rounding


def segment_clearances(
    a: np.ndarray,
    b: np.ndarray,
    obstacles: Sequence[Obstacle],
    *,
    radius: float,
    needed: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Clearance of capsules (segments a-b (M, 3) swept by ``radius``) to their nearest obstacle.

    Exact distances only where they can matter: a ball around each obstacle
    bounds a capsule's clearance to it from below (centre distance minus
    ball radius; exact for a sphere, its own ball), and so does, for a box
    or a mesh, the gap along its box's axes. Without ``needed``, a pair
    is evaluated exactly only when its bound is at most the capsule's best
    exact clearance so far (first its most promising obstacle, then every
    obstacle that could still be nearer), so the result equals the minimum
    over all exact distances, with the same nearest obstacle. With
    ``needed`` (M,), pairs are exact where their bound is at most ``needed``
    and the clearance elsewhere is a lower bound above it.

    Returns:
        ``(clearance, nearest)``, both (M,): each capsule's clearance to its
        nearest obstacle (negative: minus the penetration depth) and that
        obstacle's index.
    """
    m, count = len(a), len(obstacles)
    clearance = np.empty((m, count))
    is_sphere = np.array([isinstance(ob, Sphere) for ob in obstacles], dtype=bool)
    spheres = np.flatnonzero(is_sphere)
    if len(spheres):
        # As obstacle_signed_distances computes them (same centring, same rounding).
        balls = [ob for ob in obstacles if isinstance(ob, Sphere)]
        centres = np.array([ob.center for ob in balls])
        radii = np.array([ob.radius for ob in balls])
        dist = rowwise(lambda s: _sphere_segment_distance(a[s], b[s], centres), m, len(spheres), 1)
        clearance[:, spheres] = dist - radii - radius
    others = np.flatnonzero(~is_sphere)
    if len(others):
        centres, radii = bounding_balls([obstacles[int(i)] for i in others])
        clearance[:, others] = (
            rowwise(lambda s: _sphere_segment_distance(a[s], b[s], centres), m, len(others), 1)
            - radii
            - radius
        )
        for o in others:
            gap = _slab_separation(a, b, obstacles[int(o)])
            if gap is not None:  # separated on an axis: the gap bounds the distance too
                clearance[:, o] = np.where(
                    gap > 0.0, np.maximum(clearance[:, o], gap - radius), clearance[:, o]
                )
    exact = np.broadcast_to(is_sphere, (m, count)).copy()

    def evaluate(todo: np.ndarray) -> None:
        for o in np.flatnonzero(todo.any(axis=0)):
            rows = np.flatnonzero(todo[:, o])
            cores = np.stack([a[rows], b[rows], b[rows]], axis=1)
            values = obstacle_signed_distances(cores, [obstacles[int(o)]], segments=True)[:, 0]
            clearance[rows, o] = values - radius
            exact[rows, o] = True

    if needed is not None:
        evaluate(~exact & (clearance <= np.asarray(needed, dtype=float)[:, None]))
    elif len(others):
        # Round 1: each capsule's most promising obstacle (smallest bound), unless a
        # sphere is already nearer than every bound.
        best = np.where(exact, clearance, np.inf).min(axis=1)
        bound = np.where(exact, np.inf, clearance)
        first = bound.argmin(axis=1)
        todo = np.zeros((m, count), dtype=bool)
        rows = np.flatnonzero(bound[np.arange(m), first] <= best)
        todo[rows, first[rows]] = True
        evaluate(todo)
        # Round 2: every obstacle whose bound does not rule it out.
        best = np.where(exact, clearance, np.inf).min(axis=1)
        evaluate(~exact & (clearance <= best[:, None]))
    nearest = clearance.argmin(axis=1)
    return clearance[np.arange(m), nearest], nearest


def obstacle_signed_distances(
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
    spheres = [(i, ob) for i, ob in enumerate(obstacles) if isinstance(ob, Sphere)]
    capsules = [(i, ob) for i, ob in enumerate(obstacles) if isinstance(ob, Capsule)]
    boxes = [(i, ob) for i, ob in enumerate(obstacles) if isinstance(ob, Box)]
    meshes = [(i, ob) for i, ob in enumerate(obstacles) if isinstance(ob, MeshObstacle)]
    q = len(cores)
    if spheres:
        idx = [i for i, _ in spheres]
        centers = np.array([ob.center for _, ob in spheres])
        radii = np.array([ob.radius for _, ob in spheres])
        if segments:
            dist = rowwise(lambda s: _sphere_segment_distance(a[s], b[s], centers), q, len(idx), 1)
        else:
            dist = rowwise(
                lambda s: point_triangle_distance(
                    centers[None], a[s, None], b[s, None], c[s, None]
                ),
                q,
                len(idx),
                8,
            )
        out[:, idx] = dist - radii
    if capsules:
        idx = [i for i, _ in capsules]
        ca = np.array([ob.a for _, ob in capsules])[None]
        cb = np.array([ob.b for _, ob in capsules])[None]
        radii = np.array([ob.radius for _, ob in capsules])
        if segments:
            sd = rowwise(
                lambda s: _segment_segment_distance(a[s, None], b[s, None], ca, cb), q, len(idx), 4
            )
        else:
            sd = rowwise(
                lambda s: _triangle_segment_signed_distance(
                    a[s, None], b[s, None], c[s, None], ca, cb
                ),
                q,
                len(idx),
                40,
            )
        out[:, idx] = sd - radii
    if boxes:
        idx = [i for i, _ in boxes]
        box_list = [ob for _, ob in boxes]
        if segments:
            out[:, idx] = rowwise(
                lambda s: _segment_box_signed_distance(a[s], b[s], box_list), q, len(idx), 120
            )
        else:
            out[:, idx] = rowwise(
                lambda s: _triangle_box_signed_distance(cores[s], box_list), q, len(idx), 400
            )
    for index, mesh in meshes:
        out[:, index] = _mesh_signed_distance(cores, mesh, segments=segments)
    return out


__all__ = [
    "BATCH_PAIRS",
    "BVH_MIN_TRIANGLES",
    "DENSE_BLOCKS",
    "closest_point_on_triangle",
    "barycentric",
    "bounding_balls",
    "segment_clearances",
    "dot",
    "flatten_ball_query",
    "loosen",
    "pairwise_min",
    "point_triangle_distance",
    "rowwise",
    "safe_div",
    "obstacle_signed_distances",
]
