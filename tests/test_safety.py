"""The control region (Section II-B) and the clearance checks, against known answers."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
import trimesh
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from scdm.errors import SceneError
from scdm.safety import ControlRegion, check_body, check_body_in_region, check_region, safety_report
from scdm.safety.kernels import (
    _segment_segment_distance,
    _segment_triangle_distance,
    _triangle_box_signed_distance,
    point_triangle_distance,
)
from scdm.scene import demo_scene_path
from scdm.scene.obstacles import Box, Capsule, Sphere, parse_obstacles

ROOT = pathlib.Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "ccdhrm_reference_outputs.json"
DEMO_SCENE = demo_scene_path()

# An L-shaped bend in the z = 0 plane: block 0 is the triangle (0,0)-(100,0)-(100,100),
# block 1 is (100,0)-(100,100)-(200,100). Diameter 40, so r = 20.
BEND = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [100.0, 100.0, 0.0], [200.0, 100.0, 0.0]])


@pytest.fixture(scope="module")
def bend() -> ControlRegion:
    return ControlRegion.from_points(BEND, diameter=40.0)


def _brute_core_distance(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Distance to a union of triangles with trimesh's own closest-point code."""
    best = np.full(len(points), np.inf)
    for tri in triangles:
        closest = trimesh.triangles.closest_point(np.repeat(tri[None], len(points), 0), points)
        best = np.minimum(best, np.linalg.norm(points - closest, axis=1))
    return best


def _sampled(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    return a[..., None, :] + t[:, None] * (b - a)[..., None, :]


# ----------------------------------------------------------------------------- primitives


def test_point_triangle_distance_matches_trimesh() -> None:
    rng = np.random.default_rng(0)
    tri = rng.normal(size=(500, 3, 3))
    p = rng.normal(size=(500, 3)) * 2
    expected = np.linalg.norm(p - trimesh.triangles.closest_point(tri, p), axis=1)
    got = point_triangle_distance(p, tri[:, 0], tri[:, 1], tri[:, 2])
    np.testing.assert_allclose(got, expected, atol=1e-12)
    # Degenerate triangles behave as segments and points.
    seg = point_triangle_distance(
        np.array([0.0, 3.0, 0.0]), *np.array([[0, 0, 0], [1, 0, 0.0]])[[0, 1, 1]]
    )
    assert seg == pytest.approx(3.0)
    assert point_triangle_distance(
        np.ones(3), np.zeros(3), np.zeros(3), np.zeros(3)
    ) == pytest.approx(np.sqrt(3))


def test_segment_distances_match_sampling() -> None:
    rng = np.random.default_rng(1)
    p0, p1, q0, q1 = rng.normal(size=(4, 300, 3))
    got = _segment_segment_distance(p0, p1, q0, q1)
    samples = _sampled(p0, p1, 3001)
    brute = np.array(
        [
            np.linalg.norm(
                s
                - (
                    q0[i]
                    + np.clip((s - q0[i]) @ (q1[i] - q0[i]) / np.sum((q1[i] - q0[i]) ** 2), 0, 1)[
                        :, None
                    ]
                    * (q1[i] - q0[i])
                ),
                axis=1,
            ).min()
            for i, s in enumerate(samples)
        ]
    )
    assert np.all(got <= brute + 1e-12) and np.all(got >= brute - 2e-3)
    tri = rng.normal(size=(300, 3, 3))
    dist, _ = _segment_triangle_distance(p0, p1, tri[:, 0], tri[:, 1], tri[:, 2])
    brute = np.array([point_triangle_distance(s, *tri[i]).min() for i, s in enumerate(samples)])
    assert np.all(dist <= brute + 1e-12) and np.all(dist >= brute - 2e-3)
    # Parallel and zero-length segments.
    z = np.zeros(3)
    assert _segment_segment_distance(
        z, np.array([1.0, 0, 0]), np.array([0.5, 2, 0]), np.array([3.0, 2, 0])
    ) == pytest.approx(2.0)
    assert _segment_segment_distance(
        z, z, np.array([1.0, 1, 0]), np.array([1.0, -1, 0])
    ) == pytest.approx(1.0)


def test_triangle_box_signed_distance() -> None:
    box = Box([0, 0, 0], [2, 2, 2])
    # A large triangle in the plane z = 0.5 cuts the box: leaving by +z needs 0.5.
    cut = np.array([[[-5, -5, 0.5], [5, -5, 0.5], [0, 5, 0.5]]])
    assert _triangle_box_signed_distance(cut, [box])[0, 0] == pytest.approx(-0.5)
    # Edge-edge closest pair: a segment above and across the box's top edge.
    over = np.array([[[-1.0, 2.0, 3.0], [3.0, -2.0, 3.0], [3.0, -2.0, 3.0]]])
    assert _triangle_box_signed_distance(over, [box])[0, 0] == pytest.approx(2.0)
    rng = np.random.default_rng(2)
    for _ in range(40):
        rot = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        box = Box(rng.normal(size=3) * 0.5, rng.uniform(0.3, 1.5, 3), rot)
        tri = rng.normal(size=(3, 3)) * 1.5
        sd = _triangle_box_signed_distance(tri[None], [box])[0, 0]
        u, v = np.meshgrid(np.linspace(0, 1, 120), np.linspace(0, 1, 120))
        keep = u + v <= 1
        pts = tri[0] + u[keep][:, None] * (tri[1] - tri[0]) + v[keep][:, None] * (tri[2] - tri[0])
        local = (pts - box.center) @ box.rotation
        outside = np.linalg.norm(local - np.clip(local, -box.half_size, box.half_size), axis=1)
        brute = outside.min()
        if brute > 1e-9:
            assert brute - 0.05 <= sd <= brute + 1e-12
        else:
            assert sd <= 1e-12


# ----------------------------------------------------------------------------- the region


def test_region_rejects_bad_input() -> None:
    with pytest.raises(SceneError) as info:
        ControlRegion.from_points([[0, 0, 0], [1, 0, np.nan], [2, 0, 0]], diameter=1.0)
    assert info.value.problems[0].location == "control_points[1]"
    with pytest.raises(SceneError) as info:
        ControlRegion.from_points(BEND, diameter=-1.0)
    assert info.value.problems[0].location == "diameter"
    with pytest.raises(SceneError):
        ControlRegion.from_points([[0, 0, 0]], diameter=1.0)


def test_signed_distance_matches_brute_force(bend: ControlRegion) -> None:
    rng = np.random.default_rng(3)
    cps = np.cumsum(rng.normal(size=(30, 3)) * 50, axis=0)
    region = ControlRegion.from_points(cps, diameter=30.0)
    points = cps[rng.integers(0, len(cps), 3000)] + rng.normal(size=(3000, 3)) * 40
    expected = _brute_core_distance(points, region.blocks) - 15.0
    got = region.signed_distance(points)
    np.testing.assert_allclose(got, expected, atol=1e-9)
    assert 0.05 < np.mean(got < 0) < 0.95
    assert region.signed_distance(points.reshape(30, 100, 3)).shape == (30, 100)
    # Known values on the bend: above the plate, beside the first control line.
    known = bend.signed_distance(np.array([[50.0, 10.0, 30.0], [50.0, -30.0, 0.0], [100, 50, 0]]))
    np.testing.assert_allclose(known, [10.0, 10.0, -20.0])


def test_two_points_make_a_capsule() -> None:
    region = ControlRegion.from_points([[0, 0, 0], [10, 0, 0]], diameter=2.0)
    np.testing.assert_allclose(
        region.signed_distance(np.array([[5.0, 3.0, 0.0], [13.0, 0.0, 0.0], [5, 0, 0]])),
        [2.0, 2.0, -1.0],
    )
    assert region.contains_capsules(np.array([1.0, 0, 0]), np.array([9.0, 0, 0]), 1.0)
    assert region.n_blocks == 1 and region.mesh().is_watertight


def test_sphere_crossing_a_control_line_is_found_with_its_depth(bend: ControlRegion) -> None:
    # Centre 10 below control line 0, radius 15: it enters the region by 20 + 15 - 10.
    crossing = Sphere([50.0, -10.0, 0.0], 15.0, "crossing")
    above = Sphere([100.0, 50.0, 30.0], 15.0, "above")  # 30 above the shared line 1
    report = check_region(bend, [crossing, above])
    assert not report.clear
    depths = {(c.obstacle, c.block): c for c in report.contacts}
    assert depths["crossing", 0].depth == pytest.approx(25.0)
    assert depths["crossing", 0].control_line == 0
    assert depths["above", 0].depth == pytest.approx(5.0)
    assert depths["above", 1].depth == pytest.approx(5.0)
    assert {depths["above", j].control_line for j in (0, 1)} == {1}
    assert report.min_clearance == pytest.approx(-25.0)
    assert report.nearest_obstacle == "crossing"


def test_sphere_just_outside_is_not_a_contact(bend: ControlRegion) -> None:
    outside = Sphere([50.0, -40.0, 0.0], 19.99, "outside")
    report = check_region(bend, [outside])
    assert report.clear and report.contacts == ()
    assert report.min_clearance == pytest.approx(0.01)
    assert (report.nearest_block, report.nearest_control_line) == (0, 0)
    assert json.loads(json.dumps(report.to_json()))["clear"] is True


def test_capsule_and_box_depths(bend: ControlRegion) -> None:
    # A vertical rod through block 1 at (150, 80): the shortest way out of the
    # triangle is 20 along +y, so it enters the piece by 20 + r + its radius.
    rod = Capsule([150.0, 80.0, -50.0], [150.0, 80.0, 50.0], 5.0, "rod")
    beside = Capsule([50.0, -35.0, -50.0], [50.0, -35.0, 50.0], 5.0, "beside")  # 10 clear
    slab = Box([100.0, 50.0, 27.0], [400.0, 400.0, 30.0], name="slab")  # bottom face at z = 12
    report = check_region(bend, [rod, beside, slab])
    got = {(c.obstacle, c.block): (c.depth, c.control_line) for c in report.contacts}
    assert set(got) == {("rod", 1), ("slab", 0), ("slab", 1)}
    assert got["rod", 1] == (pytest.approx(45.0), 2)
    assert got["slab", 0][0] == pytest.approx(8.0)
    assert got["slab", 1][0] == pytest.approx(8.0)
    assert report.min_clearance == pytest.approx(-45.0)
    assert check_region(bend, [beside]).min_clearance == pytest.approx(10.0)


def test_mesh_obstacle_gives_the_same_answers_as_the_box(tmp_path: pathlib.Path) -> None:
    rotation = Rotation.from_euler("xyz", [20, -35, 50], degrees=True).as_matrix()
    box = Box([120.0, 40.0, 45.0], [60.0, 40.0, 30.0], rotation, "box")
    mesh = trimesh.creation.box(extents=box.size)
    mesh.apply_transform(
        np.block([[rotation, box.center[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
    )
    mesh.export(tmp_path / "box.stl")
    (from_file,), problems = parse_obstacles(
        [{"type": "mesh", "file": "box.stl", "name": "box"}], base_dir=tmp_path
    )
    assert problems == [] and from_file.geometry.solid
    region = ControlRegion.from_points(BEND, diameter=40.0)
    as_box = check_region(region, [box])
    as_mesh = check_region(region, [from_file])
    assert as_box.min_clearance == pytest.approx(as_mesh.min_clearance, abs=1e-4)
    assert [(c.block, c.control_line) for c in as_box.contacts] == [
        (c.block, c.control_line) for c in as_mesh.contacts
    ]
    for got, want in zip(as_mesh.contacts, as_box.contacts, strict=True):
        assert got.depth == pytest.approx(want.depth, abs=1e-4)
    # Links around the box, none reaching its inside: identical clearances.
    rng = np.random.default_rng(4)
    joints = box.center + rng.normal(size=(50, 5, 3)) * 60
    core_hits = check_body(joints, [box], diameter=1e-9).clearance < 0
    body_box = check_body(joints, [box], diameter=10.0).clearance
    body_mesh = check_body(joints, [from_file], diameter=10.0).clearance
    # (STL stores float32 vertices, hence the tolerance.)
    np.testing.assert_allclose(body_mesh[~core_hits], body_box[~core_hits], atol=1e-4)
    # Links through the solid are collisions either way (the mesh depth is a lower bound).
    assert np.all(body_mesh[core_hits] < 0) and np.all(
        body_mesh[core_hits] >= body_box[core_hits] - 1e-4
    )
    inside = np.array([[box.center, box.center + rotation[:, 0] * 5]])
    assert check_body(inside, [from_file], diameter=2.0).clearance[0, 0] < -5.0


def test_check_body_known_answers() -> None:
    joints = np.array(
        [
            [[0.0, 0, 0], [100, 0, 0], [200, 0, 0]],
            [[0.0, 30, 0], [100, 30, 0], [200, 30, 0]],
            [[0.0, 60, 0], [100, 60, 0], [200, 60, 0]],
        ]
    )
    ball = Sphere([150.0, 60.0, 20.0], 5.0, "ball")
    rod = Capsule([50.0, -100.0, 40.0], [50.0, 100.0, 40.0], 10.0, "rod")
    report = check_body(joints, [ball, rod], diameter=20.0)
    rod_gap = np.hypot(50.0, 40.0) - 20.0  # from the far link's axis to the rod's
    np.testing.assert_allclose(report.clearance[:, 1], [rod_gap, np.hypot(30.0, 20.0) - 15.0, 5.0])

    np.testing.assert_allclose(report.clearance[:, 0], [20.0, 20.0, 20.0])
    assert report.collision.sum() == 0
    deeper = check_body(joints, [Sphere([150.0, 60.0, 10.0], 5.0, "ball")], diameter=20.0)
    first = deeper.first_contact
    assert (first.cycle, first.link, first.obstacle) == (2, 1, "ball")
    assert first.depth == pytest.approx(5.0)
    assert deeper.collision_rate == pytest.approx(1 / 3)
    assert json.loads(json.dumps(deeper.to_json()))["first_contact"]["link"] == 1
    empty = check_body(joints, [], diameter=20.0)
    assert empty.min_clearance == np.inf and empty.to_json()["min_clearance"] is None


def test_check_body_matches_sampling() -> None:
    rng = np.random.default_rng(5)
    joints = rng.normal(size=(40, 7, 3)) * 100
    obstacles = [
        Sphere(rng.normal(size=3) * 80, 30.0, "s"),
        Capsule(rng.normal(size=3) * 80, rng.normal(size=3) * 80, 15.0, "c"),
        Box(
            rng.normal(size=3) * 80,
            [50.0, 30.0, 70.0],
            Rotation.random(random_state=7).as_matrix(),
            "b",
        ),
    ]
    report = check_body(joints, obstacles, diameter=8.0)
    points = _sampled(joints[:, :-1], joints[:, 1:], 400).reshape(-1, 3)
    box = obstacles[2]
    local = (points - box.center) @ box.rotation
    rod = obstacles[1]
    along = np.clip((points - rod.a) @ (rod.b - rod.a) / np.sum((rod.b - rod.a) ** 2), 0, 1)
    dist = (
        np.stack(
            [
                np.linalg.norm(points - obstacles[0].center, axis=1) - 30.0,
                np.linalg.norm(points - rod.a - along[:, None] * (rod.b - rod.a), axis=1) - 15.0,
                np.linalg.norm(local - np.clip(local, -box.half_size, box.half_size), axis=1),
            ]
        )
        .min(axis=0)
        .reshape(40, 6, 400)
        .min(axis=2)
        - 4.0
    )
    clear = dist > 1.0
    assert np.all(report.clearance[clear] <= dist[clear] + 1e-9)
    assert np.all(report.clearance[clear] >= dist[clear] - 1.0)
    assert np.all(report.collision == (report.clearance < 0))


# ----------------------------------------------------------------------------- containment


@st.composite
def chains(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, float]:
    """A control polyline of equal units and one point on each control line (Eq. 4)."""
    k = draw(st.integers(3, 9))
    length = draw(st.floats(1.0, 300.0))
    # A direction needs a length to be normalised: (-1e-3, 0, 0) once made a NaN point.
    direction = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-2)
    dirs = np.array(draw(st.lists(direction, min_size=k - 1, max_size=k - 1)))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    start = np.array(draw(st.tuples(*[st.floats(-1e3, 1e3)] * 3)))
    cps = np.vstack([start, start + np.cumsum(dirs * length, axis=0)])
    tau = np.array(draw(st.lists(st.floats(0, 1), min_size=k - 1, max_size=k - 1)))
    joints = cps[:-1] + tau[:, None] * (cps[1:] - cps[:-1])
    diameter = draw(st.floats(0.01, 2.0)) * length
    return cps, joints, diameter


@settings(max_examples=60, deadline=None)
@given(chains())
def test_links_on_the_control_lines_stay_inside(
    chain: tuple[np.ndarray, np.ndarray, float],
) -> None:
    cps, joints, diameter = chain
    region = ControlRegion.from_points(cps, diameter=diameter)
    assert region.contains_capsules(joints[:-1], joints[1:], diameter / 2).all()
    assert region.contains_capsules(cps[:-1], cps[1:], diameter / 2).all()
    report = check_body_in_region(joints[None], region, diameter=diameter)
    assert report.all_inside and report.exits() == []
    assert np.all(region.signed_distance(joints) <= 1e-9 * (1 + np.abs(joints).max()))


@settings(max_examples=40, deadline=None)
@given(chains(), st.floats(0.05, 3.0))
@example(  # collinear corners: the prism of a block with a zero normal took in every line
    (
        np.array([[255.0, 0.0, 0.0], [256.9, 0.0, 0.0], [258.8, 0.0, 0.0]]),
        np.array([[255.0, 0.0, 0.0], [256.9, 0.0, 0.0]]),
        1.9,
    ),
    1.0,
)
@example(  # collinear along (0, 1, 1): the fallback direction across the line was zero
    (
        np.array([[0.0, 0.0, 0.0], [0.0, 0.5**0.5, 0.5**0.5], [0.0, 2**0.5, 2**0.5]]),
        np.array([[0.0, 0.0, 0.0], [0.0, 0.5**0.5, 0.5**0.5]]),
        1.0,
    ),
    1.0,
)
def test_a_link_pushed_out_is_reported_with_its_excess(
    chain: tuple[np.ndarray, np.ndarray, float], push: float
) -> None:
    cps, joints, diameter = chain
    region = ControlRegion.from_points(cps, diameter=diameter)
    a, b = cps[0], cps[1]
    away = np.cross(b - a, cps[2] - a)
    if np.linalg.norm(away) < 1e-6 * np.linalg.norm(b - a) ** 2:
        # Across the line, from the axis it leans on least (two crosses summed cancelled
        # for a line along (0, 1, 1)).
        away = np.cross(b - a, np.eye(3)[np.argmin(np.abs(b - a))])
    away /= np.linalg.norm(away)
    shift = away * diameter * push
    moved = np.array([[a + shift, (a + b) / 2 + shift]])
    truth = region.signed_distance(_sampled(moved[0, 0], moved[0, 1], 2001)).max() + diameter / 2
    report = check_body_in_region(moved, region, diameter=diameter)
    if truth > 1e-6 * diameter:
        assert not report.all_inside
        assert report.excess[0, 0] == pytest.approx(truth, rel=1e-3, abs=1e-6 * diameter)


def test_containment_is_conservative_against_sampling() -> None:
    rng = np.random.default_rng(6)
    wrong = certified = 0
    for trial in range(40):
        steps = rng.normal(size=(5, 3))
        if trial % 2:
            steps[:, 2] = 0.0
        cps = np.vstack(
            [np.zeros(3), np.cumsum(10 * steps / np.linalg.norm(steps, axis=1)[:, None], axis=0)]
        )
        region = ControlRegion.from_points(cps, diameter=4.0)
        on = rng.integers(0, 5, 60)
        a = cps[on] + rng.random((60, 1)) * (cps[on + 1] - cps[on]) + rng.normal(size=(60, 3))
        b = a + rng.normal(size=(60, 3)) * 4
        got = region.contains_capsules(a, b, 1.0, tol=1e-9)
        worst = region.signed_distance(_sampled(a, b, 401)).max(axis=1) + 1.0
        wrong += np.sum(got & (worst > 1e-9))
        certified += np.sum(got)
    assert wrong == 0 and certified > 50


def test_a_link_across_two_blocks_is_certified() -> None:
    # Chord from block 0 to block 1 of a planar bend, within neither triangle alone.
    region = ControlRegion.from_points(BEND, diameter=40.0)
    a = np.array([60.0, 20.0, 0.0])  # inside block 0 only
    b = np.array([140.0, 80.0, 0.0])  # inside block 1 only
    assert region.contains_capsules(a, b, 20.0)
    assert not region.contains_capsules(a, b + [0.0, 0.0, 1e-3], 20.0)


# ----------------------------------------------------------------------------- meshes


def test_mesh_is_watertight_and_covers_the_region(bend: ControlRegion) -> None:
    mesh = bend.mesh()
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert len(mesh.split(only_watertight=True)) == bend.n_blocks
    # Each outer shell contains its piece B_j + ball(r): points of the piece's
    # boundary lie behind every face plane of the (convex) shell.
    rng = np.random.default_rng(7)
    for j, shell in enumerate(mesh.split(only_watertight=True)):
        tri = bend.blocks[j]
        probe = tri.mean(axis=0) + rng.normal(size=(2000, 3)) * 80
        foot = trimesh.triangles.closest_point(np.repeat(tri[None], len(probe), 0), probe)
        away = (probe - foot) / np.linalg.norm(probe - foot, axis=1, keepdims=True)
        boundary = foot + bend.radius * away
        normals = np.asarray(shell.face_normals)
        offsets = np.einsum("fk,fk->f", normals, shell.vertices[shell.faces[:, 0]])
        assert (boundary @ normals.T - offsets).max() <= 1e-9
        dist = _brute_core_distance(np.asarray(shell.vertices), tri[None]) - bend.radius
        assert dist.max() <= 0.02 * bend.radius
    # An inner shell lies inside its piece (all its corners do, and the piece is convex).
    inner = bend.block_mesh(1, fit="inner", subdivisions=1)
    dist = _brute_core_distance(np.asarray(inner.vertices), bend.blocks[[1]]) - bend.radius
    assert dist.max() <= 1e-9


def test_with_point_reuses_unchanged_blocks() -> None:
    rng = np.random.default_rng(8)
    cps = np.cumsum(rng.normal(size=(12, 3)) * 100, axis=0)
    region = ControlRegion.from_points(cps, diameter=20.0)
    region.mesh(subdivisions=1)
    moved = region.with_point(6, cps[6] + [0.0, 0.0, 50.0])
    shared = [
        j
        for j in range(region.n_blocks)
        if moved.block_mesh(j, subdivisions=1) is region.block_mesh(j, subdivisions=1)
    ]
    assert shared == [j for j in range(10) if j not in (4, 5, 6)]
    fresh = ControlRegion.from_points(moved.control_points, diameter=20.0).mesh(subdivisions=1)
    np.testing.assert_allclose(moved.mesh(subdivisions=1).vertices, fresh.vertices)
    assert region.control_points[6, 2] == cps[6, 2]


# ----------------------------------------------------------------------------- the demo


@pytest.fixture(scope="module")
def demo() -> tuple[np.ndarray, list[Sphere], np.ndarray, np.ndarray]:
    reference = json.loads(REFERENCE.read_text())
    cps = np.vstack([reference["base_points"], reference["path_points"]])
    spheres, problems = parse_obstacles(json.loads(DEMO_SCENE.read_text())["obstacles"])
    assert problems == []
    ok = [row for row in reference["scp"] if row["ok"]]
    return (
        cps,
        spheres,
        np.array([row["joints"] for row in ok]),
        np.array([row["head_length"] for row in ok]),
    )


def test_demo_region_meets_six_spheres(demo: tuple) -> None:
    cps, spheres, _, _ = demo
    region = ControlRegion.from_points(cps, diameter=40.0)
    report = check_region(region, spheres)
    centers = np.array([s.center for s in spheres])
    radii = np.array([s.radius for s in spheres])
    brute = np.stack(
        [_brute_core_distance(centers, region.blocks[j : j + 1]) for j in range(region.n_blocks)],
        axis=1,
    )
    brute = brute - radii[:, None] - 20.0
    assert {c.obstacle_index for c in report.contacts} == set(np.flatnonzero(brute.min(axis=1) < 0))
    assert {c.obstacle for c in report.contacts} == {
        f"obstacle[{i}]" for i in (3, 4, 23, 53, 59, 66)
    }
    assert report.min_clearance == pytest.approx(brute.min(), abs=1e-9)
    assert report.contacts[0].obstacle == "obstacle[23]" and report.contacts[0].block == 17


def test_safety_report_is_json(demo: tuple) -> None:
    cps, spheres, joints, heads = demo
    report = safety_report(
        control_points=cps, diameter=40.0, obstacles=spheres, joints=joints, head_lengths=heads
    )
    text = json.dumps(report, allow_nan=False)
    assert set(json.loads(text)) == {
        "region_collisions",
        "body_collisions",
        "body_outside_region",
        "min_clearance",
        "clear",
    }
    assert report["clear"] is False
    assert {"obstacle", "control_line", "depth"} == set(report["region_collisions"][0])
    first = report["body_collisions"][0]
    assert (
        set(first) == {"head_length", "link", "obstacle", "depth"} and first["head_length"] in heads
    )
    assert report["min_clearance"] <= -57.0
    plain = safety_report(
        control_points=cps[:3], diameter=1.0, obstacles=[], joints=None, head_lengths=None
    )
    assert plain == {
        "region_collisions": [],
        "body_collisions": [],
        "body_outside_region": [],
        "min_clearance": None,
        "clear": True,
    }
    with pytest.raises(SceneError):
        safety_report(
            control_points=cps, diameter=40.0, obstacles=[], joints=joints, head_lengths=heads[:3]
        )


def test_a_denormal_slope_clips_an_interval_to_its_bound_without_a_warning() -> None:
    """alpha + beta t >= 0 with |beta| denormal: t >= +-inf, an empty interval or none."""
    from scdm.safety.region import _clip_halfspace

    lo, hi = np.zeros(4), np.ones(4)
    alpha = np.array([-0.2, 0.2, -0.2, 0.2])
    beta = np.array([5e-324, 5e-324, -5e-324, -5e-324])
    with np.errstate(all="raise"):
        new_lo, new_hi = _clip_halfspace(lo, hi, alpha, beta)
    assert new_lo[0] == np.inf and new_lo[0] > new_hi[0]  # t >= huge: nothing in [0, 1]
    assert (new_lo[1], new_hi[1]) == (0.0, 1.0)  # t >= -huge: no constraint
    assert new_hi[2] == -np.inf and new_lo[2] > new_hi[2]  # t <= -huge: nothing
    assert (new_lo[3], new_hi[3]) == (0.0, 1.0)
