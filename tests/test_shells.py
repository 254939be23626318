"""The grid shells of grown triangles (:mod:`scdm.safety.shells`): closed, convex, and
outside (outer fit) or inside (inner fit) the exact T ⊕ ball(R), on any triangle."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from scdm.safety import ControlRegion
from scdm.safety.kernels import point_triangle_distance
from scdm.safety.shells import grown_triangle_shells, steps

OVERSHOOT = {0: 0.227, 1: 0.070, 2: 0.0172}
"""The outer fit's worst overshoot (share of R) at each subdivision: a corner arc of
nearly 180 degrees cut into 3, 6, 12 steps, latitudes 45, 30, 15 degrees apart."""

coordinates = st.floats(-300.0, 300.0, allow_nan=False, width=64)
corners = st.lists(st.tuples(coordinates, coordinates, coordinates), min_size=3, max_size=3)


def _planes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit outward normals and offsets of the faces (right-hand rule)."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return normal, np.einsum("fk,fk->f", normal, a)


def _thick(tri: np.ndarray) -> bool:
    area2 = np.linalg.norm(np.cross(tri[1] - tri[0], tri[2] - tri[0]))
    longest = max(np.sum((tri[i] - tri[i - 1]) ** 2) for i in range(3))
    return area2 > 1e-3 * longest and longest > 1e-2


@settings(max_examples=80)
@given(
    corners,
    st.floats(0.5, 80.0),
    st.sampled_from([0, 1, 2]),
    st.sampled_from(["outer", "inner"]),
)
def test_a_shell_is_closed_convex_and_outside_or_inside_the_grown_triangle(
    points, radius, subdivisions, fit
) -> None:
    tri = np.array(points)
    if not _thick(tri):
        return
    vertices, faces, ok = grown_triangle_shells(
        tri[None], np.array([radius]), subdivisions=subdivisions, fit=fit
    )
    assert ok[0]
    shell = trimesh.Trimesh(vertices[0], faces, process=False)
    assert shell.is_watertight and shell.is_winding_consistent and shell.volume > 0.0
    normal, offset = _planes(vertices[0], faces)
    scale = radius + np.abs(tri).max()
    # Convex: every vertex lies behind every face's plane (so the mesh is its own hull).
    assert (vertices[0] @ normal.T - offset).max() <= 1e-9 * scale
    reach = np.abs(
        point_triangle_distance(vertices[0], *(np.broadcast_to(c, vertices[0].shape) for c in tri))
    )
    if fit == "outer":
        # Every face plane clears the triangle by R: T ⊕ ball(R) is inside the shell.
        support = np.max(normal @ tri.T, axis=1) + radius
        assert (support - offset).max() <= 1e-9 * scale
        assert reach.max() <= radius * (1.0 + OVERSHOOT[subdivisions])
    else:
        # Every vertex on the boundary of T ⊕ ball(R): the convex shell is inside it.
        np.testing.assert_allclose(reach, radius, rtol=1e-9)


def test_a_shell_of_a_right_triangle_meets_the_grown_triangle_where_the_grid_is_exact() -> None:
    """Known points: the lifted faces at ±R, and the outer fit's corner rings beyond R."""
    tri = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 100.0, 0.0]])
    arc, lat = steps(1)
    inner, _, _ = grown_triangle_shells(tri[None], np.array([10.0]), subdivisions=1, fit="inner")
    outer, _, _ = grown_triangle_shells(tri[None], np.array([10.0]), subdivisions=1, fit="outer")
    assert inner[0][:, 2].max() == pytest.approx(10.0) and inner[0][:, 2].min() == pytest.approx(
        -10
    )
    assert len(inner[0]) == (2 * lat - 1) * 3 * (arc + 1) + 6
    assert 10.0 < outer[0][:, 2].max() <= 10.0 * (1.0 + OVERSHOOT[1])
    # The equator's ring at the right angle's corner spans the exterior angle of 90 degrees.
    ring = inner[0][(lat - 1) * 3 * (arc + 1) : lat * 3 * (arc + 1)]
    at_origin = ring[np.linalg.norm(ring, axis=1) <= 10.0 + 1e-9]
    angles = np.degrees(np.arctan2(at_origin[:, 1], at_origin[:, 0]))
    assert np.ptp(np.round(np.mod(angles, 360.0), 9)) == pytest.approx(90.0)


@pytest.mark.parametrize(
    "tri",
    [
        [[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [100.0, 0.0, 0.0]],  # a straight path's block
        [[0.0, 0.0, 0.0], [10.0, 5.0, 1.0], [10.0, 5.0, 1.0]],  # K = 2: (C_0, C_1, C_1)
        [[3.0, 3.0, 3.0]] * 3,
    ],
)
def test_a_thin_triangle_is_reported_and_its_region_shell_is_a_hull(tri) -> None:
    tri = np.array(tri)
    _, _, ok = grown_triangle_shells(tri[None], np.array([5.0]), subdivisions=1, fit="outer")
    assert not ok[0]
    points = np.unique(tri, axis=0) if len(np.unique(tri, axis=0)) > 1 else tri[:2]
    region = ControlRegion.from_points(points, diameter=10.0)
    shell = region.block_mesh(0, subdivisions=1)
    assert shell.is_watertight and shell.is_winding_consistent
    reach = np.abs(point_triangle_distance(shell.vertices, *(c for c in region.cores[0])))
    assert reach.min() >= 5.0 - 1e-9  # its vertices are outside the capsule


def test_many_shells_at_once_equal_one_at_a_time() -> None:
    rng = np.random.default_rng(3)
    tris = rng.normal(size=(40, 3, 3)) * 100.0
    radii = rng.uniform(1.0, 30.0, size=40)
    together, faces, ok = grown_triangle_shells(tris, radii, subdivisions=2, fit="outer")
    assert ok.all()
    for tri, r, shell in zip(tris, radii, together, strict=True):
        alone, same_faces, _ = grown_triangle_shells(
            tri[None], np.array([r]), subdivisions=2, fit="outer"
        )
        np.testing.assert_array_equal(alone[0], shell)
        np.testing.assert_array_equal(same_faces, faces)
    assert math.isclose(len(faces), 2 * len(together[0]) - 4)  # a closed genus-0 triangulation
