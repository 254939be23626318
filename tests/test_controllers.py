"""Controller interface, trajectory checks and the simulated controller."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scdm.hardware.cables import CableGeometry, joint_angles_to_cable_lengths
from scdm.hardware.clock import SteppedClock
from scdm.hardware.controller import ControllerStatus
from scdm.hardware.errors import ControllerError
from scdm.hardware.sim import SimController, SimulatedActuators
from scdm.hardware.telemetry import actual_joints, telemetry_from_measurements
from scdm.hardware.trajectory import (
    ControllerTrajectory,
    check_trajectory,
    trajectory_from_angles,
    trajectory_targets,
)
from scdm.model.kinematics import axis_angle_matrix, forward_kinematics
from tests._helpers import run_until, wait_for


def wave(
    *, samples: int = 150, links: int = 4, period: float = 0.02, amp_deg: float = 15.0
) -> ControllerTrajectory:
    """A smooth bend out and back (zero speed at both ends), within every limit."""
    t = np.arange(samples) * period
    envelope = 0.5 * (1.0 - np.cos(2.0 * np.pi * t / t[-1]))
    phase = np.arange(links)
    angles = np.zeros((samples, links, 2))
    angles[:, :, 0] = math.radians(amp_deg) * envelope[:, None] * np.cos(phase)
    angles[:, :, 1] = math.radians(amp_deg) * envelope[:, None] * np.sin(phase)
    return trajectory_from_angles(
        angles, period=period, link_length=200.0, base_position=np.zeros(3), base_rotation=np.eye(3)
    )


def accounted(status: ControllerStatus) -> bool:
    total = status.targets_acked + len(status.not_delivered) + status.not_sent
    return total == status.n_targets


def test_trajectory_validation_names_the_field() -> None:
    good = wave(samples=10)
    with pytest.raises(ControllerError) as info:
        ControllerTrajectory(
            t=good.t,
            joint_angles=good.joint_angles,
            drum_angle=good.drum_angle,
            joints=good.joints[:, :-1],
            period=good.period,
            link_length=200.0,
            base_position=np.zeros(3),
            base_rotation=np.eye(3),
        )
    assert [p.location for p in info.value.problems] == ["trajectory.joints"]
    with pytest.raises(ControllerError, match="not 0.05 s apart"):
        ControllerTrajectory(**{**good.__dict__, "period": 0.05})
    with pytest.raises(ControllerError, match="drum_center and drum_axis"):
        ControllerTrajectory(**{**good.__dict__, "drum_center": np.zeros(3)})


def test_base_frame_is_broadcast_per_sample() -> None:
    traj = wave(samples=5)
    assert traj.base_position.shape == (5, 3)
    assert traj.base_rotation.shape == (5, 3, 3)
    assert (traj.n_samples, traj.n_links, traj.n_cables) == (5, 4, 12)


def test_targets_follow_the_cable_model() -> None:
    traj = wave(samples=100)
    targets = trajectory_targets(traj)
    assert targets.positions.shape == (100, 13)
    expected = joint_angles_to_cable_lengths(traj.joint_angles, geometry=traj.cables)
    np.testing.assert_allclose(targets.cable_lengths, expected)
    np.testing.assert_allclose(targets.drum_angle, 0.0)
    assert check_trajectory(traj) == []


def test_load_refuses_a_trajectory_over_the_speed_limit() -> None:
    traj = wave(samples=30, amp_deg=28.0)  # a 28 deg bend out and back in 0.6 s
    with SimController() as controller:
        controller.connect()
        with pytest.raises(ControllerError) as info:
            controller.load(traj)
        messages = [p.message for p in info.value.problems]
        assert any("cable" in m and "speed" in m and "mm/s exceeds 50 mm/s" in m for m in messages)
        assert controller.status().state == "idle"


def test_load_refuses_joint_limit() -> None:
    traj = wave(samples=400, links=2, amp_deg=35.0)
    with SimController() as controller:
        controller.connect()
        with pytest.raises(ControllerError, match="joint 0 alpha: joint angle 35 deg exceeds 30"):
            controller.load(traj)


def test_virtual_clock_runs_faster_than_real_time_and_tracks() -> None:
    traj = wave(samples=500, links=6)  # 10 s of motion
    with SimController(realtime=False, telemetry_every=1) as controller:
        controller.connect()
        wall = time.monotonic()
        status = controller.run(traj, timeout=20.0)
        wall = time.monotonic() - wall
        assert status.state == "finished", status.reason
        assert status.targets_acked == 500 and status.not_delivered == () and accounted(status)
        assert wall < 2.5
        tracking = controller.tracking()
        assert tracking is not None and tracking.samples == 500
        assert tracking.max_error < 15.0  # lag of the drives, at a tip speed of ~0.2 m/s
        final = controller.telemetry()
        assert final is not None and final.index == 499
        assert final.joints.shape == (7, 3)
        np.testing.assert_allclose(final.planned_joints, traj.joints[-1])
        assert final.tip_error < 1.0  # at rest at the end


def test_telemetry_reconstructs_the_planned_shape() -> None:
    traj = wave(samples=50, links=5)
    positions = trajectory_targets(traj).positions
    items = telemetry_from_measurements(traj, index=np.arange(50), positions=positions)
    assert max(item.tracking_error for item in items) < 1e-6
    np.testing.assert_allclose(items[30].joint_angles, traj.joint_angles[30], atol=1e-9)


def test_telemetry_of_inconsistent_cables_is_the_best_fit_not_an_error() -> None:
    """A cable read 3 mm long (slack, lag, a stuck drive): the best-fit bend, its misfit shown."""
    traj = wave(samples=50, links=5)
    positions = trajectory_targets(traj).positions[[30]].copy()
    positions[0, 4] += 3.0  # one cable of segment 1: no bend gives these three lengths
    (item,) = telemetry_from_measurements(traj, index=np.array([30]), positions=positions)
    assert np.isfinite(item.joints).all()
    assert 0.1 < item.tracking_error < 200.0  # the misfit shows as a tracking error
    np.testing.assert_allclose(item.joint_angles[0], traj.joint_angles[30, 0], atol=1e-9)


def test_telemetry_is_the_same_whatever_the_warm_start() -> None:
    """The cable model starts from the planned angles at ``index`` by default, or from
    ``initial``: only the time it takes depends on the start, never the telemetry."""
    traj = wave(samples=50, links=5)
    index = np.array([10, 30, 31])
    positions = trajectory_targets(traj).positions[index].copy()
    positions[:, :-1] += np.random.default_rng(3).normal(0.0, 5e-4, positions[:, :-1].shape)
    positions[1, 4] += 3.0  # and one cable far off, as in a stuck drive
    default = telemetry_from_measurements(traj, index=index, positions=positions)
    starts = [traj.joint_angles[index], np.zeros((3, 5, 2)), np.full((3, 5, 2), 0.5)]
    for initial in starts:
        items = telemetry_from_measurements(traj, index=index, positions=positions, initial=initial)
        for item, reference in zip(items, default, strict=True):
            np.testing.assert_allclose(
                item.joint_angles, reference.joint_angles, rtol=0.0, atol=1e-12
            )
            np.testing.assert_allclose(item.joints, reference.joints, rtol=0.0, atol=1e-9)
    one = telemetry_from_measurements(traj, index=index[:1], positions=positions[:1])[0]
    np.testing.assert_allclose(one.joint_angles, default[0].joint_angles, rtol=0.0, atol=1e-12)


def _started(controller: SimController, clock: SteppedClock, traj) -> None:
    """Connect, load and start, once the worker waits on the clock for its first period."""
    controller.connect()
    controller.load(traj)
    controller.start()
    assert wait_for(lambda: clock.waiting() > 0, 20.0)


def test_emergency_stop_is_immediate_and_latched() -> None:
    traj = wave(samples=150, links=3)
    clock = SteppedClock()
    with SimController(clock=clock) as controller:
        _started(controller, clock, traj)
        clock.advance(1.0)  # 50 periods of the robot's time, on any machine
        assert controller.actuators is not None and controller.actuators.moving
        sent = controller.status().next_index
        controller.emergency_stop("test e-stop")
        velocities = controller.actuators.velocities
        assert np.all(velocities == 0.0)  # at once, not at the next period
        held = controller.actuators.positions
        clock.advance(0.02)  # the worker's next period sees the stop and ends the run
        status = controller.wait(2.0)
        assert status.state == "estopped" and status.reason == "test e-stop"
        assert status.not_sent > 0 and accounted(status)
        assert status.next_index == sent  # nothing sent after the stop
        clock.advance(0.1)
        np.testing.assert_array_equal(controller.actuators.positions, held)
        with pytest.raises(ControllerError, match="estopped"):
            controller.start()
        assert controller.status().state == "estopped"
        controller.reset()
        assert controller.status().state == "idle"
        assert controller.actuators.enabled


def test_pause_holds_and_resume_finishes() -> None:
    traj = wave(samples=75, links=3)
    clock = SteppedClock()
    with SimController(clock=clock) as controller:
        _started(controller, clock, traj)
        clock.advance(0.6)
        controller.pause()
        assert controller.status().state == "paused"
        clock.advance(0.02)  # the worker sees the pause at its next period and waits
        assert controller.actuators is not None
        before, index = controller.actuators.positions, controller.status().next_index
        clock.advance(0.2)
        assert controller.status().state == "paused"
        assert controller.status().next_index == index  # no target sent while paused
        np.testing.assert_allclose(controller.actuators.positions, before, atol=1e-6)
        assert 0 < index < 75
        controller.resume()
        assert wait_for(lambda: clock.waiting() > 0, 20.0)
        assert run_until(clock, lambda: controller.status().state == "finished", limit=5.0)
        status = controller.wait(2.0)
        assert status.state == "finished", status.reason
        assert accounted(status)


def test_stop_reports_targets_not_sent() -> None:
    traj = wave(samples=150, links=3)
    clock = SteppedClock()
    with SimController(clock=clock) as controller:
        _started(controller, clock, traj)
        clock.advance(0.6)
        controller.stop()
        clock.advance(0.02)
        status = controller.wait(2.0)
        assert status.state == "stopped"
        assert status.not_sent > 0 and accounted(status)


def test_stuck_actuator_is_a_fault_with_reason() -> None:
    traj = wave(samples=300, links=3, amp_deg=20.0)
    with SimController(stuck=(6,)) as controller:
        controller.connect()
        status = controller.run(traj, timeout=10.0)
        assert status.state == "fault"
        assert status.reason is not None
        assert "cable 6 (segment 2, hole 0)" in status.reason and "stuck" in status.reason
        assert accounted(status) and status.not_sent > 0


def test_dropped_updates_are_covered_by_the_next_target() -> None:
    traj = wave(samples=300, links=3)
    with SimController(drop_fraction=0.3, seed=1) as controller:
        controller.connect()
        status = controller.run(traj, timeout=10.0)
        assert status.state == "finished", status.reason
        assert controller.actuators is not None and controller.actuators.dropped_updates > 50


def test_noise_and_slack_show_in_the_actual_shape() -> None:
    traj = wave(samples=200, links=4)
    with SimController(noise=0.01, slack=1.0, seed=2) as controller:
        controller.connect()
        assert controller.actual_shape() is None
        status = controller.run(traj, timeout=10.0)
        assert status.state == "finished", status.reason
        shape = controller.actual_shape()
        assert shape is not None and shape.shape == (5, 3)
        assert 0.0 < np.linalg.norm(shape - traj.joints[-1], axis=1).max() < 50.0


def test_drum_deviation_turns_the_base() -> None:
    traj = wave(samples=3, links=2)
    axis, center = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, -400.0])
    with_drum = ControllerTrajectory(**{**traj.__dict__, "drum_center": center, "drum_axis": axis})
    angles = traj.joint_angles[[1]]
    moved = actual_joints(with_drum, index=np.array([1]), joint_angles=angles, drum_angle=[0.1])
    turn = axis_angle_matrix(axis, np.array(0.1))
    expected = center + (traj.joints[1] - center) @ turn.T
    np.testing.assert_allclose(moved[0], expected, atol=1e-9)
    same = actual_joints(traj, index=np.array([1]), joint_angles=angles, drum_angle=[0.1])
    np.testing.assert_allclose(same[0], traj.joints[1], atol=1e-9)


def test_simulated_actuators_respect_limits() -> None:
    geometry = CableGeometry(max_cable_speed=10.0, max_cable_acceleration=100.0)
    drives = SimulatedActuators(n_segments=1, geometry=geometry)
    goal = drives.positions + np.array([5.0, -5.0, 0.0, 0.0])
    drives.set_targets(goal, 0.01)  # asks for 500 mm/s
    peak = 0.0
    for _ in range(200):
        drives.advance(0.005)
        peak = max(peak, float(np.abs(drives.velocities[:3]).max()))
    assert peak <= 10.0 + 1e-9
    np.testing.assert_allclose(drives.positions, goal, atol=1e-3)
    assert not drives.moving or np.abs(drives.velocities).max() < 1e-3


def test_forward_kinematics_helper_agrees() -> None:
    traj = wave(samples=4, links=3)
    direct = forward_kinematics(
        traj.joint_angles, base_position=np.zeros(3), base_rotation=np.eye(3), link_length=200.0
    )
    np.testing.assert_allclose(traj.joints, direct)


def _with_cables(traj: ControllerTrajectory, cables: CableGeometry) -> ControllerTrajectory:
    return ControllerTrajectory(**{**traj.__dict__, "cables": cables})


def test_a_later_trajectory_drives_with_its_own_cable_limits() -> None:
    """A scene with faster drives, loaded after a first run, is driven as a fresh controller
    would drive it, not held to the first scene's limits (and the reverse for slower ones)."""
    fast = CableGeometry(max_cable_speed=200.0, max_cable_acceleration=3000.0, max_drum_speed=2.0)
    quick = _with_cables(wave(samples=30, amp_deg=28.0), fast)  # 75 mm/s: over the default 50
    with SimController(realtime=False) as fresh:
        fresh.connect()
        alone = fresh.run(quick, timeout=20.0)
        alone_error = fresh.tracking()
    with SimController(realtime=False) as controller:
        controller.connect()
        assert controller.run(wave(samples=60, amp_deg=20.0), timeout=20.0).state == "finished"
        drives = controller.actuators
        assert drives is not None
        before = drives.positions
        controller.load(quick)
        assert controller.actuators is drives  # the same drives, not moved by the load
        np.testing.assert_array_equal(drives.positions, before)
        np.testing.assert_array_equal(drives.speed_limits, fast.actuator_speed_limits(4))
        np.testing.assert_array_equal(
            drives.acceleration_limits, fast.actuator_acceleration_limits(4)
        )
        controller.start()
        status = controller.wait(20.0)
        assert status.state == alone.state == "finished", status.reason
        tracking, reference = controller.tracking(), alone_error
        assert tracking is not None and reference is not None
        assert tracking.max_error == pytest.approx(reference.max_error, abs=0.05)
        slow = CableGeometry(max_cable_speed=30.0, max_cable_acceleration=200.0)
        controller.load(_with_cables(wave(samples=60, amp_deg=20.0), slow))
        np.testing.assert_array_equal(drives.speed_limits, slow.actuator_speed_limits(4))


LIMIT = st.floats(5.0, 1000.0)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(LIMIT, LIMIT, LIMIT, LIMIT), min_size=1, max_size=4))
def test_the_simulated_drives_take_each_loaded_trajectorys_limits(
    limits: list[tuple[float, float, float, float]],
) -> None:
    """Whatever scenes follow one another, the drives move within the loaded one's limits."""
    small = wave(samples=50, amp_deg=1.0)  # slow enough for every drawn limit
    with SimController(realtime=False) as controller:
        controller.connect()
        controller.run(small, timeout=20.0)
        for speed, accel, drum_speed, drum_accel in limits:
            cables = CableGeometry(
                max_cable_speed=speed,
                max_cable_acceleration=accel * 10.0,
                max_drum_speed=drum_speed / 100.0,
                max_drum_acceleration=drum_accel / 100.0,
            )
            controller.load(_with_cables(small, cables))
            drives = controller.actuators
            assert drives is not None
            np.testing.assert_array_equal(drives.speed_limits, cables.actuator_speed_limits(4))
            np.testing.assert_array_equal(
                drives.acceleration_limits, cables.actuator_acceleration_limits(4)
            )
