"""The baselines of Table I: GS (search-based) and SEG (geometry-based)."""

from __future__ import annotations

import numpy as np
from _strategies import scp_problems
from hypothesis import given, settings

from benchmarks.reproduction.baselines import (
    GeometricSegmentation,
    GradientSearch,
    scp_follow_timed,
)
from scdm import Scene, SlidingControlPoints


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


def test_gs_fits_the_polyline_warm_started(scenes_dir) -> None:
    scp = SlidingControlPoints.from_scene(Scene.load(scenes_dir / "external_maintenance.json"))
    h = np.arange(0.0, 400.0, 2.0)
    gs = GradientSearch(scp)
    joints, seconds = gs.follow_timed(h)
    assert joints.shape == (h.size, scp.n_links + 1, 3) and (seconds > 0).all()
    links = np.linalg.norm(np.diff(joints, axis=1), axis=-1)
    np.testing.assert_allclose(links, scp.link_length, rtol=0.02)
    assert (
        _dist_to_polyline(joints.reshape(-1, 3), scp.control_points).max() < 0.05 * scp.link_length
    )
    np.testing.assert_allclose(joints[:, -1], scp.follow(h)[:, -1], atol=1e-9)
    # Warm-started: consecutive cycles stay close (2 mm of head motion per cycle).
    assert np.linalg.norm(np.diff(joints, axis=0), axis=-1).max() < 0.1 * scp.link_length
    gs.reset()
    np.testing.assert_allclose(gs.step(0.0), joints[0], atol=1e-3 * scp.link_length)


def test_scp_timed_is_follow(demo_path) -> None:
    scp = SlidingControlPoints.from_scene(Scene.load(demo_path))
    h = np.linspace(0.0, scp.path_length, 11)
    joints, seconds = scp_follow_timed(scp, h)
    # One length at a time takes the solver's scalar path: equal to rounding.
    np.testing.assert_allclose(joints, scp.follow(h), atol=1e-9)
    assert seconds.shape == (11,)
