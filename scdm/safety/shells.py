"""Closed convex meshes of grown triangles (T ⊕ ball(R)), many at once, without a hull.

The boundary of a triangle grown by a ball is, by its outward normal: the two
faces of the triangle lifted by ±R, a half cylinder along each edge and a
spherical lune at each corner. Walking around the triangle in its plane, the
outward direction turns through each corner's exterior angle (and stays
fixed along an edge), so the whole boundary is a latitude-longitude grid:
one ring of directions per latitude, each corner's arc cut into the same
number of steps. Every shell therefore has the same vertex count and the
same faces, and the vertices of thousands of shells are one numpy
expression; a convex hull (qhull) per shell cost about 1 ms, this about 4 us.

Each face of the grid is planar (lat-long trapezoids, edge parallelograms)
and its normal does not depend on the radius ``rho`` the grid is drawn at,
so the face's clearance from the triangle grows linearly with ``rho``; the
outer fit takes the smallest ``rho`` at which every face clears the
triangle by R, so the mesh contains T ⊕ ball(R). The inner fit draws the
grid at R itself: its vertices lie on the boundary, so the (convex) mesh
lies inside. Triangles too thin for a plane (collinear or repeated corners)
are reported, and the caller builds those shells by a hull.
"""

from __future__ import annotations

import functools
import math
from typing import Literal

import numpy as np

THIN = 1e-6
"""A triangle is too thin for the grid below this ratio of twice its area to its longest
edge squared (collinear or repeated corners): its plane and edge normals are noise."""


def steps(subdivisions: int) -> tuple[int, int]:
    """(steps per corner arc, latitude steps from the equator to a pole) for ``subdivisions``.

    0: 3 arc steps and 45 degrees of latitude (at most 22.7 % outer overshoot, like
    an icosahedron); 1: 6 and 30 degrees (6.9 %); 2: 12 and 15 degrees (1.7 %).
    Each further level halves both.
    """
    if subdivisions < 0:
        raise ValueError(f"subdivisions must be >= 0, got {subdivisions}")
    arc = 3 * 2**subdivisions
    return arc, max(2, arc // 2)


@functools.lru_cache(maxsize=8)
def template(subdivisions: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The grid shared by every shell of ``subdivisions``.

    Returns:
        ``(corner, turn, latitude, faces)``: for each vertex its corner (0..2), its
        share of the corner's exterior angle (0..1), its latitude (rad; ±pi/2 at the
        lifted faces), and the (F, 3) faces, counter-clockwise seen from outside.
    """
    arc, lat = steps(subdivisions)
    per_ring = 3 * (arc + 1)
    ring_corner = np.repeat(np.arange(3), arc + 1)
    ring_turn = np.tile(np.arange(arc + 1) / arc, 3)
    latitudes = np.arange(-(lat - 1), lat) * (0.5 * math.pi / lat)
    n_rings = len(latitudes)
    corner = np.concatenate([np.tile(ring_corner, n_rings), [0, 1, 2, 0, 1, 2]])
    turn = np.concatenate([np.tile(ring_turn, n_rings), np.zeros(6)])
    latitude = np.concatenate(
        [np.repeat(latitudes, per_ring), np.full(3, 0.5 * math.pi), np.full(3, -0.5 * math.pi)]
    )
    top, bottom = n_rings * per_ring, n_rings * per_ring + 3
    s = np.arange(per_ring)
    t = (s + 1) % per_ring
    same = ring_corner[s] == ring_corner[t]
    faces: list[np.ndarray] = []
    for j in range(n_rings - 1):  # trapezoids between rings j and j + 1
        lo, up = j * per_ring, (j + 1) * per_ring
        faces.append(np.stack([lo + s, lo + t, up + t], axis=1))
        faces.append(np.stack([lo + s, up + t, up + s], axis=1))
    lo, up = (n_rings - 1) * per_ring, 0  # the top ring and the first (lowest) ring
    pole_s, pole_t = top + ring_corner[s], top + ring_corner[t]
    faces.append(np.stack([lo + s, lo + t, pole_t], axis=1))
    faces.append(np.stack([lo + s, pole_t, pole_s], axis=1)[~same])
    base_s, base_t = bottom + ring_corner[s], bottom + ring_corner[t]
    faces.append(np.stack([base_s, up + t, up + s], axis=1))
    faces.append(np.stack([base_s, base_t, up + t], axis=1)[~same])
    faces.append(np.array([[top, top + 1, top + 2], [bottom, bottom + 2, bottom + 1]]))
    return corner, turn, latitude, np.concatenate(faces).astype(np.int64)


def grown_triangle_shells(
    triangles: np.ndarray,
    radii: np.ndarray,
    *,
    subdivisions: int,
    fit: Literal["outer", "inner"],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed convex meshes of ``triangles`` (S, 3, 3) grown by ``radii`` (S,).

    Returns:
        ``(vertices, faces, ok)``: (S, V, 3) vertices, the (F, 3) faces every shell
        shares, and (S,) whether a shell is valid; a triangle too thin for a plane
        (:data:`THIN`) is not, and its vertices are NaN.
    """
    triangles = np.asarray(triangles, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    corner, turn, latitude, faces = template(subdivisions)
    p0, p1, p2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    normal = np.cross(p1 - p0, p2 - p0)
    edges = np.stack([p1 - p0, p2 - p1, p0 - p2], axis=1)  # edge i leaves corner i
    longest = np.max(np.einsum("sek,sek->se", edges, edges), axis=1)
    area2 = np.linalg.norm(normal, axis=1)
    ok = area2 > THIN * longest
    # A thin triangle's plane is 0 / 0 (or x / 0): its NaNs and infinities run through
    # every step below, it is flagged not ok, and its vertices are set to NaN at the end.
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        n = normal / area2[:, None]
        out = np.cross(edges, n[:, None, :])  # outward normals of the edges, in the plane
        out /= np.linalg.norm(out, axis=2, keepdims=True)
        arriving = np.roll(out, 1, axis=1)  # corner i is entered along edge i - 1
        across = np.cross(n[:, None, :], arriving)
        exterior = np.arctan2(
            np.einsum("sck,sck->sc", across, out), np.einsum("sck,sck->sc", arriving, out)
        )
        angle = exterior[:, corner] * turn  # (S, V)
        start, side = arriving[:, corner], across[:, corner]
        plane = np.cos(angle)[..., None] * start + np.sin(angle)[..., None] * side
        direction = (
            np.cos(latitude)[None, :, None] * plane + np.sin(latitude)[None, :, None] * n[:, None]
        )
    centres = triangles[:, corner]
    if fit == "inner":
        rho = radii
    else:
        arc, _ = steps(subdivisions)
        rho = radii / _outer_scale(np.max(exterior, axis=1) / (2 * arc), subdivisions)
    ok &= np.isfinite(rho)
    vertices = centres + rho[:, None, None] * direction
    vertices[~ok] = np.nan
    return vertices, faces, ok


def _outer_scale(widest: np.ndarray, subdivisions: int) -> np.ndarray:
    """The least distance of a face plane from its centre, per unit of grid radius.

    A corner's trapezoid between latitudes phi1 < phi2, spanning longitudes
    ±h, has its normal at longitude 0 and latitude alpha with tan(alpha) =
    cos(h) (cos(phi1) - cos(phi2)) / (sin(phi2) - sin(phi1)), at the distance
    cos(alpha) cos(phi1) cos(h) + sin(alpha) sin(phi1); that normal lies inside the
    corner's lune, so the corner is the triangle's farthest point along it. An
    edge's parallelograms are chords of a circle, at cos(band / 2), the value at
    h = 0; the lifted faces are at the full radius. The least is at the widest
    corner step (h largest, passed as ``widest``) and is found over the bands.
    """
    _, lat = steps(subdivisions)
    band = 0.5 * math.pi / lat
    edges = np.arange(-lat, lat + 1) * band
    phi1, phi2 = edges[:-1], edges[1:]
    h = np.asarray(widest, dtype=np.float64)[:, None]
    alpha = np.arctan2(np.cos(h) * (np.cos(phi1) - np.cos(phi2)), np.sin(phi2) - np.sin(phi1))
    distance = np.cos(alpha) * np.cos(phi1) * np.cos(h) + np.sin(alpha) * np.sin(phi1)
    return np.min(distance, axis=1)


__all__ = ["grown_triangle_shells", "steps", "template"]
