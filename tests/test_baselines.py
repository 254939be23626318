"""The baselines of Table I: GS (search-based) and SEG (geometry-based)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.reproduction.baselines import GeometricSegmentation, GradientSearch, run_timed
from benchmarks.reproduction.metrics import following_metrics, path_errors
from scdm import Scene, SlidingControlPoints
from scdm.model.kinematics import forward_kinematics
from tests._strategies import scp_problems


def _dist_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    d = b - a
    t = np.clip(np.einsum("kij,ij->ki", points[:, None] - a, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    foot = a + t[..., None] * d
    return np.linalg.norm(points[:, None] - foot, axis=-1).min(axis=1)


@settings(max_examples=20)
@given(scp_problems())
def test_seg_links_are_exact_and_joints_on_the_polyline(scp):
    h = np.linspace(0.0, scp.path_length, 25)
    joints = GeometricSegmentation(scp).follow(h)
    links = np.linalg.norm(np.diff(joints, axis=1), axis=-1)
    np.testing.assert_allclose(links, scp.link_length, rtol=1e-9)
    assert _dist_to_polyline(joints.reshape(-1, 3), scp.control_points).max() < 1e-6
    np.testing.assert_allclose(joints[:, -1], scp.follow(h)[:, -1], atol=1e-9)


def test_seg_equals_scp_on_a_straight_path() -> None:
    base = np.column_stack([np.arange(-4, 1) * 100.0, np.zeros(5), np.zeros(5)])
    scp = SlidingControlPoints(base, np.array([[0.0, 0, 0], [700.0, 0, 0]]), 100.0)
    h = np.linspace(0, 700, 29)
    np.testing.assert_allclose(GeometricSegmentation(scp).follow(h), scp.follow(h), atol=1e-9)
    one = GeometricSegmentation(scp).step(350.0)
    np.testing.assert_allclose(one, scp.follow(350.0), atol=1e-9)


def _feeder(path: np.ndarray, *, n: int = 4, link: float = 100.0) -> SlidingControlPoints:
    base = np.column_stack([np.arange(-n, 1) * link, np.zeros(n + 1), np.zeros(n + 1)])
    return SlidingControlPoints(base, path, link)


def _head_target(scp: SlidingControlPoints, h: float) -> np.ndarray:
    """The control polyline's point at base length + h, computed here, not by the baseline."""
    pts = scp.control_points
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = seg[: scp.n_links].sum() + h
    for a, b, length in zip(pts[:-1], pts[1:], seg, strict=True):
        if s <= length:
            return a + (b - a) * (s / length)
        s -= length
    return pts[-1]


def test_gs_converges_on_a_straight_path() -> None:
    scp = _feeder(np.array([[0.0, 0, 0], [700.0, 0, 0]]))
    h = np.arange(0.0, 700.0, 5.0)
    gs = GradientSearch(scp, iterations=10)
    gs.step(350.0)  # a cold start far along, then the whole run warm-started
    gs.reset()
    joints = gs.follow(h)
    np.testing.assert_allclose(joints, scp.follow(h), atol=1e-6)
    assert gs.cost < 1e-12
    np.testing.assert_allclose(gs.angles, 0.0, atol=1e-8)


@settings(max_examples=25)
@given(scp_problems(), st.integers(1, 12), st.floats(0.05, 0.6))
def test_gs_is_forward_kinematics_of_angles_within_the_limits(scp, iterations, limit) -> None:
    gs = GradientSearch(scp, iterations=iterations, joint_limit=limit)
    for h in np.linspace(0.0, scp.path_length, 7):
        joints = gs.step(float(h))
        assert np.abs(gs.angles).max() <= limit + 1e-12
        fk = forward_kinematics(
            gs.angles,
            base_position=gs.targets(float(h))[0],
            base_rotation=gs.tail_frame(float(h)),
            link_length=scp.link_length,
        )
        np.testing.assert_allclose(joints, fk, atol=1e-9 * scp.link_length)
        # The head is free: its error is what the metric reports, never hidden.
        te = path_errors(joints[None], np.array([h]), solver=scp)[2][0]
        assert te == pytest.approx(
            np.linalg.norm(joints[-1] - _head_target(scp, float(h))), abs=1e-9 * scp.link_length
        )


@settings(max_examples=25)
@given(scp_problems(), st.floats(0.0, 1.0), st.integers(1, 8))
def test_gs_cost_never_rises_with_a_larger_budget(scp, where, iterations) -> None:
    h = where * scp.path_length
    costs = []
    for budget in (iterations, iterations + 5):
        gs = GradientSearch(scp, iterations=budget)
        gs.step(float(h))
        costs.append(gs.cost)
    assert costs[1] <= costs[0] + 1e-15


@settings(max_examples=25)
@given(scp_problems(), st.floats(0.0, 1.0), st.integers(0, 2**31))
def test_gs_jacobian_matches_central_differences(scp, where, seed) -> None:
    gs = GradientSearch(scp)
    h = float(where * scp.path_length)
    q = np.random.default_rng(seed).uniform(-0.5, 0.5, (scp.n_links, 2))
    tail, frame = gs.targets(h)[0], gs.tail_frame(h)
    pts, axes = gs._forward(q, tail, frame)
    jac = gs._jacobian(pts, axes)
    eps = 1e-6
    for v in range(2 * scp.n_links):
        dq = np.zeros(2 * scp.n_links)
        dq[v] = eps
        hi, _ = gs._forward(q + dq.reshape(-1, 2), tail, frame)
        lo, _ = gs._forward(q - dq.reshape(-1, 2), tail, frame)
        num = (hi[1:] - lo[1:]).ravel() / (2 * eps * scp.link_length)
        np.testing.assert_allclose(jac[:, v], num, atol=1e-6)


def test_gs_bends_no_further_than_its_limits_and_misses_a_sharp_corner() -> None:
    # A 90-degree corner: a 10-degree joint limit cannot take it, so the head misses.
    scp = _feeder(np.array([[0.0, 0, 0], [300.0, 0, 0], [300.0, 400.0, 0]]))
    limit = np.radians(10.0)
    gs = GradientSearch(scp, iterations=20, joint_limit=limit)
    h = np.arange(0.0, 600.0, 5.0)
    joints = gs.follow(h)
    assert np.abs(gs.angles).max() <= limit + 1e-12
    assert np.isclose(np.abs(gs.angles).max(), limit)  # pressed against a limit
    m = following_metrics(joints, h, solver=scp, diameter=20.0)
    assert m.tip_error.max > 50.0 and m.tip_error.mean > 1.0
    # With the limit out of the way the same search follows the corner far better.
    loose = GradientSearch(scp, iterations=20, joint_limit=np.radians(89.0))
    m_loose = following_metrics(loose.follow(h), h, solver=scp, diameter=20.0)
    assert m_loose.tip_error.max < m.tip_error.max / 2


def test_gs_refuses_an_empty_budget_or_a_bad_limit() -> None:
    scp = _feeder(np.array([[0.0, 0, 0], [700.0, 0, 0]]))
    with pytest.raises(ValueError, match="iterations must be a positive integer"):
        GradientSearch(scp, iterations=0)
    with pytest.raises(ValueError, match="joint_limit must be in"):
        GradientSearch(scp, joint_limit=-0.1)


def test_gs_on_the_demo_misses_the_path_a_little(demo_path) -> None:
    scene = Scene.load(demo_path)
    scp = SlidingControlPoints.from_scene(scene)
    h = np.arange(0.0, scp.path_length, 4.0)
    joints, seconds = run_timed(GradientSearch(scp).step, h)
    assert joints.shape == (h.size, scp.n_links + 1, 3) and seconds > 0.0
    links = np.linalg.norm(np.diff(joints, axis=1), axis=-1)
    np.testing.assert_allclose(links, scp.link_length, rtol=1e-9)  # a rigid body, always
    m = following_metrics(joints, h, solver=scp, diameter=scene.robot.link_diameter)
    assert 0.1 < m.tip_error.mean < m.tip_error.max < scp.link_length
    # Warm-started: consecutive cycles stay close (4 mm of head motion per cycle).
    assert m.velocity.max < 0.2 * scp.link_length


def test_run_timed_is_the_steps_in_order(demo_path) -> None:
    scp = SlidingControlPoints.from_scene(Scene.load(demo_path))
    h = np.linspace(0.0, scp.path_length, 11)
    joints, seconds = run_timed(scp.follow, h)
    # One length at a time takes the solver's scalar path: equal to rounding.
    np.testing.assert_allclose(joints, scp.follow(h), atol=1e-9)
    assert seconds > 0.0
