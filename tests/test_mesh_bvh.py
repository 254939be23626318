"""Mesh obstacles through a bounding-volume hierarchy, and ball pruning inside check_body.

The BVH path (python-fcl finds each link's nearest triangle, the exact kernels
evaluate it; pseudonormals tell inside from outside) must give what the
all-centroids path gives: the same contacts, depths and clearances within
1e-6 mm. Pruning by bounding balls must give what evaluating every pair gives.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import scdm.safety.kernels as kernels
from scdm.safety import check_body, first_contact
from scdm.safety.kernels import (
    BVH_MIN_TRIANGLES,
    closest_point_on_triangle,
    obstacle_signed_distances,
    point_triangle_distance,
)
from scdm.scene.obstacles import Box, Capsule, MeshObstacle, Obstacle, Sphere

TOL = 1e-6


def _without_bvh(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(kernels, "BVH_MIN_TRIANGLES", 10**12)


@st.composite
def meshes(draw: st.DrawFn) -> MeshObstacle:
    """Icospheres and subdivided boxes, scaled, rotated and moved; some with holes (surfaces)."""
    kind = draw(st.sampled_from(["ico", "box"]))
    if kind == "ico":
        mesh = trimesh.creation.icosphere(subdivisions=draw(st.integers(3, 4)))
    else:
        mesh = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
        for _ in range(draw(st.integers(3, 4))):
            mesh = mesh.subdivide()
    seed = draw(st.integers(0, 2**31))
    rng = np.random.default_rng(seed)
    transform = trimesh.transformations.random_rotation_matrix(rng.random(3))
    transform[:3, :3] *= rng.uniform(40.0, 150.0, size=3)  # anisotropic: not convex-nice
    transform[:3, 3] = rng.normal(scale=30.0, size=3)
    mesh.apply_transform(transform)
    if draw(st.booleans()):
        # A dent makes it non-convex; radially towards the centre, so that the (star-shaped)
        # surface stays embedded: the pseudonormal sign assumes no self-intersection.
        dent = rng.integers(len(mesh.vertices))
        centre = transform[:3, 3]
        mesh.vertices[dent] = centre + draw(st.floats(0.2, 0.9)) * (mesh.vertices[dent] - centre)
    if draw(st.integers(0, 3)) == 0:  # a surface, not a solid
        keep = np.ones(len(mesh.faces), dtype=bool)
        keep[rng.choice(len(mesh.faces), size=len(mesh.faces) // 10, replace=False)] = False
        mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)
    assert len(mesh.faces) >= BVH_MIN_TRIANGLES
    return MeshObstacle(mesh, "mesh")


@st.composite
def bodies(draw: st.DrawFn) -> np.ndarray:
    """(T, N + 1, 3) random chains of 2-12 links, some through the mesh, some far away."""
    cycles = draw(st.integers(1, 6))
    links = draw(st.integers(1, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    scale = draw(st.sampled_from([30.0, 100.0, 400.0]))
    start = rng.normal(scale=scale, size=(cycles, 1, 3))
    steps = rng.normal(size=(cycles, links, 3))
    steps *= draw(st.floats(1.0, 40.0)) / np.linalg.norm(steps, axis=2, keepdims=True)
    if draw(st.booleans()):
        steps[:, rng.integers(links)] = 0.0  # a zero-length link
    return np.concatenate([start, start + np.cumsum(steps, axis=1)], axis=1)


@settings(max_examples=40, deadline=None)
@given(meshes(), bodies(), st.floats(0.5, 20.0))
def test_the_bvh_gives_the_all_centroids_answers(
    mesh: MeshObstacle, joints: np.ndarray, diameter: float
) -> None:
    fast = check_body(joints, [mesh], diameter=diameter)
    with pytest.MonkeyPatch.context() as patch:
        _without_bvh(patch)
        slow = check_body(joints, [mesh], diameter=diameter)
    np.testing.assert_allclose(fast.clearance, slow.clearance, rtol=0.0, atol=TOL)
    clear_cut = np.abs(slow.clearance) > TOL
    np.testing.assert_array_equal(fast.collision[clear_cut], slow.collision[clear_cut])


@settings(max_examples=30, deadline=None)
@given(meshes(), st.integers(0, 2**31))
def test_points_inside_agree_with_the_winding_number(mesh: MeshObstacle, seed: int) -> None:
    geom = mesh.geometry
    rng = np.random.default_rng(seed)
    low, high = geom.bounds
    points = rng.uniform(low - 5.0, high + 5.0, size=(300, 3))
    points = np.concatenate([points, geom.centroids[:50] + rng.normal(scale=0.5, size=(50, 3))])
    segments = np.stack([points, points, points], axis=1)
    fast = obstacle_signed_distances(segments, [mesh], segments=True)[:, 0]
    with pytest.MonkeyPatch.context() as patch:
        _without_bvh(patch)
        slow = obstacle_signed_distances(segments, [mesh], segments=True)[:, 0]
    np.testing.assert_allclose(fast, slow, rtol=0.0, atol=TOL)


def test_a_body_deep_inside_a_large_solid_mesh_gets_its_depth() -> None:
    ball = MeshObstacle(trimesh.creation.icosphere(subdivisions=4, radius=100.0), "ball")
    joints = np.array(
        [[[0.0, 0.0, -10.0], [0.0, 0.0, 10.0]], [[0.0, 0.0, 150.0], [0.0, 0.0, 170.0]]]
    )
    report = check_body(joints, [ball], diameter=2.0)
    # The link's deepest corner is ~90 mm below the surface (the icosphere's faces lie
    # slightly inside the sphere); the second cycle is 50 mm out, less the radius.
    assert report.collision.tolist() == [[True], [False]]
    assert 89.0 < -report.clearance[0, 0] - 1.0 < 90.0
    assert 49.0 - 1.0 < report.clearance[1, 0] < 50.0 - 1.0 + 1e-9


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31))
def test_closest_point_on_triangle_attains_the_distance(seed: int) -> None:
    rng = np.random.default_rng(seed)
    tri = rng.normal(size=(400, 3, 3))
    if seed % 3 == 0:
        tri[:, 2] = tri[:, 1]  # degenerate: a segment
    p = rng.normal(scale=2.0, size=(400, 3))
    q, feature = closest_point_on_triangle(p, tri[:, 0], tri[:, 1], tri[:, 2])
    expected = point_triangle_distance(p, tri[:, 0], tri[:, 1], tri[:, 2])
    np.testing.assert_allclose(np.linalg.norm(p - q, axis=1), expected, rtol=0, atol=1e-9)
    assert set(np.unique(feature)) <= set(range(7))
    # q lies on the triangle: within rounding of its own closest point.
    again = point_triangle_distance(q, tri[:, 0], tri[:, 1], tri[:, 2])
    assert again.max() < 1e-9


def _brute(
    joints: np.ndarray, obstacles: list[Obstacle], radius: float
) -> tuple[np.ndarray, np.ndarray]:
    a = joints[:, :-1].reshape(-1, 3)
    b = joints[:, 1:].reshape(-1, 3)
    full = obstacle_signed_distances(np.stack([a, b, b], axis=1), obstacles, segments=True) - radius
    return full.min(axis=1), full.argmin(axis=1)


@st.composite
def scenes(draw: st.DrawFn) -> list[Obstacle]:
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    out: list[Obstacle] = []
    for i in range(draw(st.integers(1, 12))):
        kind = draw(st.sampled_from(["sphere", "capsule", "box", "mesh"]))
        c = rng.normal(scale=150.0, size=3)
        r = float(rng.uniform(5.0, 60.0))
        if kind == "sphere":
            out.append(Sphere(c, r, f"s{i}"))
        elif kind == "capsule":
            out.append(Capsule(c, c + rng.normal(scale=50.0, size=3), r, f"c{i}"))
        elif kind == "box":
            rot = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
            out.append(Box(c, rng.uniform(5.0, 80.0, size=3), rot, f"b{i}"))
        else:
            blob = trimesh.creation.icosphere(subdivisions=int(rng.integers(1, 4)), radius=r)
            blob.apply_translation(c)
            out.append(MeshObstacle(blob, f"m{i}"))
    return out


@settings(max_examples=40, deadline=None)
@given(scenes(), bodies(), st.floats(0.5, 30.0))
def test_pruning_gives_the_every_pair_answer(
    obstacles: list[Obstacle], joints: np.ndarray, diameter: float
) -> None:
    report = check_body(joints, obstacles, diameter=diameter)
    best, _ = _brute(joints, obstacles, diameter / 2.0)
    np.testing.assert_allclose(report.clearance.ravel(), best, rtol=0.0, atol=1e-9)
    # The obstacle named nearest attains the minimum (ties may name either).
    named = _brute_at(joints, obstacles, diameter / 2.0, report.nearest.ravel())
    np.testing.assert_allclose(named, best, rtol=0.0, atol=1e-9)


def _brute_at(
    joints: np.ndarray, obstacles: list[Obstacle], radius: float, which: np.ndarray
) -> np.ndarray:
    a = joints[:, :-1].reshape(-1, 3)
    b = joints[:, 1:].reshape(-1, 3)
    full = obstacle_signed_distances(np.stack([a, b, b], axis=1), obstacles, segments=True) - radius
    return full[np.arange(len(full)), which]


def test_check_body_skips_the_pairs_its_balls_rule_out(monkeypatch: pytest.MonkeyPatch) -> None:
    near = Box(np.array([0.0, 0.0, 30.0]), np.array([20.0, 20.0, 20.0]), np.eye(3), "near")
    far = [
        Box(
            np.array([1000.0 + 100 * i, 0.0, 0.0]),
            np.array([20.0, 20.0, 20.0]),
            np.eye(3),
            f"far{i}",
        )
        for i in range(5)
    ]
    joints = np.stack([np.linspace([-50.0, 0.0, 0.0], [50.0, 0.0, 0.0], 11)] * 4)
    evaluated: list[int] = []
    real = kernels.obstacle_signed_distances

    def counting(cores: np.ndarray, obstacles: list[Obstacle], *, segments: bool) -> np.ndarray:
        evaluated.append(len(cores) * len(obstacles))
        return real(cores, obstacles, segments=segments)

    monkeypatch.setattr(kernels, "obstacle_signed_distances", counting)
    report = check_body(joints, [*far, near], diameter=4.0)
    assert sum(evaluated) == 40  # each of the 40 links against the near box only
    assert set(report.nearest.ravel()) == {5}
    assert report.min_clearance == pytest.approx(30.0 - 10.0 - 2.0)  # size 20: half 10


def test_first_contact_still_finds_the_first_contact_with_a_large_mesh() -> None:
    ball = MeshObstacle(trimesh.creation.icosphere(subdivisions=4, radius=50.0), "ball")
    heights = np.linspace(200.0, 0.0, 9)
    joints = np.stack([[[-30.0, 0.0, h], [30.0, 0.0, h]] for h in heights])
    contact = first_contact(joints, [ball], diameter=10.0)
    assert contact is not None
    assert contact.row == int(np.argmax(heights < 55.0))  # 50 mm ball, 5 mm link radius
    assert contact.obstacle == "ball"


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.floats(5.0, 200.0))
def test_the_segment_box_kernel_matches_the_triangle_box_kernel(seed: int, size: float) -> None:
    from scipy.spatial.transform import Rotation

    from scdm.safety.kernels import _segment_box_signed_distance, _triangle_box_signed_distance

    rng = np.random.default_rng(seed)
    boxes = [
        Box(
            rng.normal(scale=30.0, size=3),
            rng.uniform(1.0, size, size=3),
            Rotation.random(random_state=seed + i).as_matrix(),
            f"b{i}",
        )
        for i in range(4)
    ]
    p0 = rng.normal(scale=60.0, size=(300, 3))
    p1 = p0 + rng.normal(scale=rng.uniform(0.0, 80.0), size=(300, 3))
    p1[:20] = p0[:20]  # points
    p1[20:40] = p0[20:40] + boxes[0].rotation[:, 0] * 10.0  # parallel to a box axis
    fast = _segment_box_signed_distance(p0, p1, boxes)
    slow = _triangle_box_signed_distance(np.stack([p0, p1, p1], axis=1), boxes)
    np.testing.assert_allclose(fast, slow, rtol=0.0, atol=1e-9)
