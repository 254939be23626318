"""Table I's metrics: path and tip error, velocity, angle, collision, time."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.reproduction.metrics import following_metrics, obstacles_outside_region, path_errors
from scdm import Scene, SlidingControlPoints
from scdm.scene.obstacles import Sphere


def _straight() -> SlidingControlPoints:
    base = np.column_stack([np.arange(-4, 1) * 100.0, np.zeros(5), np.zeros(5)])
    path = np.array([[0.0, 0, 0], [250.0, 0, 0], [600.0, 0, 0]])
    return SlidingControlPoints(base, path, 100.0)


def test_a_body_on_a_straight_path_has_no_error() -> None:
    scp = _straight()
    h = np.linspace(0.0, 600.0, 61)
    m = following_metrics(scp.follow(h), h, solver=scp, diameter=20.0)
    assert m.path_error.max < 1e-9 and m.tip_error.max < 1e-9
    assert m.velocity.max == pytest.approx(10.0)  # 10 mm per cycle, every joint
    assert m.angle.max < 1e-6
    assert m.collision_rate == 0.0 and m.time_ms is None and m.cycles == 61


def test_an_offset_body_has_that_error_everywhere() -> None:
    scp = _straight()
    h = np.linspace(0.0, 600.0, 13)
    joints = scp.follow(h) + np.array([0.0, 3.0, 4.0])
    pe, pe_max, te = path_errors(joints, h, solver=scp, element=7.0)
    np.testing.assert_allclose(pe, 5.0)
    np.testing.assert_allclose(te, 5.0)
    assert pe_max == pytest.approx(5.0)


def test_error_is_measured_at_the_same_arc_length_behind_the_head() -> None:
    scp = _straight()
    joints = scp.follow(np.array([300.0]))
    # The same body, asked for at a head length 10 mm further: every element is 10 mm off.
    pe, _, te = path_errors(joints, np.array([310.0]), solver=scp)
    assert pe[0] == pytest.approx(10.0) and te[0] == pytest.approx(10.0)


def test_velocity_angle_and_time() -> None:
    scp = _straight()
    joints = scp.follow(np.array([0.0, 10.0, 40.0]))
    joints[2, -1] += [0.0, 0.0, 5.0]  # bend the head link
    m = following_metrics(
        joints,
        np.array([0.0, 10.0, 40.0]),
        solver=scp,
        diameter=20.0,
        cycle_seconds=np.array([1e-3, 2e-3, 3e-3]),
    )
    assert m.velocity.max == pytest.approx(np.hypot(30.0, 5.0))
    assert m.velocity.mean == pytest.approx((10.0 + np.hypot(30.0, 5.0)) / 2)
    assert m.angle.max == pytest.approx(np.degrees(np.arctan2(5.0, 100.0)), rel=1e-6)
    assert m.time_ms is not None
    assert (m.time_ms.mean, m.time_ms.max) == pytest.approx((2.0, 3.0))


def test_collisions_count_only_obstacles_outside_the_control_region() -> None:
    scp = _straight()
    h = np.array([300.0, 310.0, 320.0, 330.0])
    joints = scp.follow(h)
    joints[2:, 1:-1] += [0.0, 40.0, 0.0]  # two cycles leave the region sideways
    outside = Sphere(np.array([150.0, 45.0, 0.0]), 10.0, name="beside")
    inside = Sphere(np.array([400.0, 0.0, 0.0]), 5.0, name="on the path")
    assert obstacles_outside_region(scp, [outside, inside], diameter=20.0) == [outside]
    m = following_metrics(joints, h, solver=scp, obstacles=[outside, inside], diameter=20.0)
    assert (m.collision_cycles, m.collision_rate) == (2, 0.5)


def test_demo_scp_metrics_are_plausible(demo_path) -> None:
    scene = Scene.load(demo_path)
    scp = SlidingControlPoints.from_scene(scene)
    h = np.linspace(0.0, scp.path_length, 300)
    m = following_metrics(
        scp.follow(h), h, solver=scp, obstacles=scene.obstacles, diameter=scene.robot.link_diameter
    )
    assert m.tip_error.max < 1e-9  # SCP's head is on the path
    assert 0.0 < m.path_error.mean < m.path_error.max < 100.0  # the body cuts corners
    assert 25.0 < m.angle.max < 40.0
    assert m.collision_rate == 0.0
