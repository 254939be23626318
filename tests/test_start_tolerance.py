"""The approach move checked like a plan: bounded by a start tolerance, and clear of obstacles.

A robot farther from a plan's first body than the start tolerance is not moved straight
there: a played run (``start()``) and a streamed one (``stream()``) are refused before
anything is sent, the state says why, and ``scdm send`` exits 2 with what to do. Within
it, the approach runs. An approach whose bodies meet an obstacle (the caller's check) is
refused naming the obstacle.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scdm import Scene, SlidingControlPoints
from scdm.cli.main import main
from scdm.hardware.approach import ADVICE, START_TOLERANCE, approach_targets, checked_approach
from scdm.hardware.cables import joint_angles_to_cable_lengths
from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.errors import ApproachRefused, ControllerError
from scdm.hardware.locate import planned_positions
from scdm.hardware.sim import SimController
from scdm.hardware.telemetry import telemetry_from_measurements
from scdm.hardware.trajectory import (
    ControllerTrajectory,
    trajectory_from_angles,
    trajectory_targets,
)
from scdm.safety import contact_check, first_contact
from scdm.scene import Sphere
from scdm.scene.bundled import bundled_scene_path
from tests.test_approach import Recording
from tests.test_controllers import wave

LINKS = 3


def bent(degrees: float, *, joint: int = 0) -> np.ndarray:
    """Actuator positions (3N cables, drum) of a straight chain with one joint bent in alpha."""
    angles = np.zeros((1, LINKS, 2))
    angles[0, joint, 0] = math.radians(degrees)
    lengths = joint_angles_to_cable_lengths(angles, geometry=wave(samples=2, links=LINKS).cables)
    return np.append(lengths[0], 0.0)


def body_of(positions: np.ndarray, trajectory: ControllerTrajectory) -> np.ndarray:
    """Joint points of actuator positions at the trajectory's start (as telemetry does)."""
    (telemetry,) = telemetry_from_measurements(
        trajectory, index=np.array([0]), positions=positions[None]
    )
    return telemetry.joints


# -- checked_approach on its own ------------------------------------------------------------


def points_of(positions: np.ndarray) -> np.ndarray:
    """A stand-in for the cable model: 6 actuator values are 2 joint points."""
    return np.asarray(positions, dtype=float).reshape(-1, 2, 3)


def approach(measured: np.ndarray, first: np.ndarray, **kwargs: object):  # type: ignore[no-untyped-def]
    options: dict[str, object] = {
        "first_body": points_of(first)[0],
        "bodies": points_of,
        "speed_limits": np.full(6, 10.0),
        "acceleration_limits": np.full(6, 100.0),
        "period": 0.02,
    }
    options.update(kwargs)
    return checked_approach(measured, first, **options)  # type: ignore[arg-type]


vectors = st.lists(st.floats(-50.0, 50.0), min_size=6, max_size=6).map(np.array)


@given(measured=vectors, first=vectors, tolerance=st.floats(0.1, 100.0))
def test_an_approach_is_refused_exactly_beyond_the_start_tolerance(
    measured: np.ndarray, first: np.ndarray, tolerance: float
) -> None:
    targets, refusal = approach(measured, first, start_tolerance=tolerance)
    gaps = np.linalg.norm(points_of(measured)[0] - points_of(first)[0], axis=-1)
    if gaps.max() <= tolerance:
        assert refusal is None
        expected = approach_targets(
            measured,
            first,
            speed_limits=np.full(6, 10.0),
            acceleration_limits=np.full(6, 100.0),
            period=0.02,
        )
        np.testing.assert_array_equal(targets, expected)
    else:
        assert targets.shape == (0, 6)
        assert refusal is not None
        assert f"the robot is {gaps.max():.1f} mm from the plan's start" in refusal
        assert f"(joint {int(np.argmax(gaps))})" in refusal
        assert f"start tolerance of {tolerance:g} mm" in refusal and refusal.endswith(ADVICE)


def test_the_check_sees_every_body_of_the_approach_measured_first() -> None:
    measured, first = np.zeros(6), np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    seen: list[np.ndarray] = []

    def check(joints: np.ndarray) -> str | None:
        seen.append(joints)
        return "meets an obstacle: the test's"

    targets, refusal = approach(measured, first, check=check)
    (joints,) = seen
    expected = approach_targets(
        measured,
        first,
        speed_limits=np.full(6, 10.0),
        acceleration_limits=np.full(6, 100.0),
        period=0.02,
    )
    assert joints.shape == (len(expected) + 1, 2, 3)
    np.testing.assert_array_equal(joints[0], points_of(measured)[0])
    np.testing.assert_array_equal(joints[-1], points_of(first)[0])
    assert targets.shape == (0, 6)
    assert refusal is not None and "meets an obstacle: the test's" in refusal
    assert refusal.endswith(ADVICE)
    # Beyond the tolerance the check is never asked.
    seen.clear()
    _, refusal = approach(measured, first * 20.0, check=check)
    assert seen == [] and refusal is not None and "start tolerance" in refusal


def test_a_body_that_cannot_be_computed_is_refused() -> None:
    _, refusal = approach(
        np.zeros(6), np.zeros(6), bodies=lambda p: np.full((len(p), 2, 3), np.nan)
    )
    assert refusal is not None and "nan mm from the plan's start" in refusal


def test_the_start_tolerance_must_be_positive() -> None:
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ControllerError) as info:
            SimController(start_tolerance=bad)
        assert info.value.problems[0].location == "start_tolerance"
    SimController(start_tolerance=math.inf)  # no bound


# -- in the controller ----------------------------------------------------------------------


def far_and_near(traj: ControllerTrajectory) -> tuple[np.ndarray, np.ndarray]:
    """A pose far beyond the default start tolerance of ``traj``'s first body, and one within."""
    far, near = bent(10.0), bent(1.0, joint=LINKS - 1)
    start = trajectory_targets(traj).positions[0]
    assert np.allclose(start, bent(0.0))  # the wave starts straight
    far_gap = np.linalg.norm(body_of(far, traj) - traj.joints[0], axis=-1).max()
    near_gap = np.linalg.norm(body_of(near, traj) - traj.joints[0], axis=-1).max()
    assert far_gap > 5 * START_TOLERANCE and 0.5 < near_gap < START_TOLERANCE
    return far, near


def test_a_played_run_far_from_its_start_is_refused_before_anything_moves() -> None:
    traj = wave(samples=40, links=LINKS)
    far, near = far_and_near(traj)
    with Recording(initial=far) as controller:
        controller.connect()
        controller.load(traj)
        controller.start()
        status = controller.wait(30.0)
        assert controller.sent == [], "nothing was sent"
        assert status.state == "stopped" and status.reason is not None
        assert f"mm from the plan's start (joint {LINKS})" in status.reason  # the head
        assert f"start tolerance of {START_TOLERANCE:g} mm" in status.reason
        assert status.reason.endswith("plan from where it is: scdm send --from current")
        assert controller.approach_refusal == status.reason
        assert status.targets_acked == 0 and status.not_sent == traj.n_samples
        assert controller.actuators is not None
        np.testing.assert_array_equal(controller.actuators.positions, far)
    with Recording(initial=near) as controller:
        controller.connect()
        controller.load(traj)
        controller.start()
        status = controller.wait(30.0)
        assert status.state == "finished", status.reason
        assert controller.approach_refusal is None
        assert len([i for i, _, _ in controller.sent if i == 0]) > 1, "it was approached"


def first_sample(traj: ControllerTrajectory) -> ControllerTrajectory:
    return trajectory_from_angles(
        traj.joint_angles[:1],
        period=traj.period,
        link_length=traj.link_length,
        base_position=traj.base_position[0],
        base_rotation=traj.base_rotation[0],
    )


def test_a_streamed_run_far_from_its_start_is_refused_before_anything_moves() -> None:
    traj = wave(samples=40, links=LINKS)
    far, near = far_and_near(traj)
    sample = first_sample(traj)
    with Recording(initial=far) as controller:
        controller.connect()
        controller.load(traj)  # the simulated drives exist, at ``far``
        with pytest.raises(ApproachRefused) as info:
            controller.stream(sample)
        assert "mm from the plan's start" in str(info.value)
        assert controller.sent == []
        status = controller.status()
        assert status.state == "stopped" and status.reason == controller.approach_refusal
        assert status.reason is not None and "start tolerance" in status.reason
        # Refused is not latched: from where it is (within the tolerance) it streams.
        controller.actuators.set_targets(near, 0.0)  # type: ignore[union-attr]
        controller.actuators.advance(2.0)  # type: ignore[union-attr]
        controller.stream(sample)
        assert controller.status().state == "running" and controller.approach_refusal is None
        controller.stop()


BALL_RADIUS = 5.0


def ball_in_the_way(traj: ControllerTrajectory, start: np.ndarray) -> Sphere:
    """A small ball at the head of the body halfway from ``start`` to ``traj``'s first body."""
    halfway = body_of(0.5 * (start + trajectory_targets(traj).positions[0]), traj)
    ball = Sphere(halfway[-1], BALL_RADIUS, "in_the_way")
    for end in (body_of(start, traj), traj.joints[0]):
        assert first_contact(end[None], [ball], diameter=40.0) is None, "both ends are clear"
    return ball


def test_an_approach_through_an_obstacle_is_refused_naming_it_played_and_streamed() -> None:
    traj = wave(samples=40, links=LINKS)
    start = bent(20.0)
    check = contact_check([ball_in_the_way(traj, start)], diameter=40.0)
    with Recording(initial=start, start_tolerance=math.inf, approach_check=check) as controller:
        controller.connect()
        controller.load(traj)
        controller.start()
        status = controller.wait(30.0)
        assert controller.sent == []
        assert status.state == "stopped" and status.reason is not None
        assert "the approach from where the robot is to the plan's start" in status.reason
        assert "meets obstacle 0 (in_the_way) at step " in status.reason
        with pytest.raises(ApproachRefused, match=r"meets obstacle 0 \(in_the_way\)"):
            controller.stream(first_sample(traj))
        assert controller.sent == [] and controller.status().state == "stopped"
    # Without the ball the same approach runs.
    clear = contact_check([], diameter=40.0)
    with Recording(initial=start, start_tolerance=math.inf, approach_check=clear) as controller:
        controller.connect()
        controller.load(traj)
        controller.start()
        assert controller.wait(30.0).state == "finished"


# -- scdm send ------------------------------------------------------------------------------


def send(port: str, *extra: str) -> int:
    scene = str(bundled_scene_path("first_reach"))
    return main(
        ["send", scene, "--controller", "serial", "--port", port, "--baud", "1000000",
         "--to", "40", *extra]
    )  # fmt: skip


PATIENT_WATCHDOG = 30.0
"""The emulated device's watchdog (s) where the start tolerance is tested, not the watchdog:
on a loaded machine the host locates the robot for longer than the default 0.5 s between
two frames, and the device would stop on its own first."""


def test_send_refuses_a_robot_far_from_the_start_and_runs_one_within_it(
    capsys: pytest.CaptureFixture[str],
) -> None:
    solver = SlidingControlPoints.from_scene(Scene.load(bundled_scene_path("first_reach")))
    with DeviceEmulator(n_links=solver.n_links, initial=planned_positions(solver, 300.0),
                        watchdog_timeout=PATIENT_WATCHDOG) as dev:  # fmt: skip
        assert send(dev.port) == 2  # planned from 0 mm: the robot is at 300 mm
        err = capsys.readouterr().err
        assert "error: refused before moving: the robot is " in err
        assert f"the start tolerance of {START_TOLERANCE:g} mm" in err
        assert err.rstrip().endswith("plan from where it is: scdm send --from current")
        assert send(dev.port, "--start-tolerance", "0") == 2
        assert "--start-tolerance: must be a positive distance" in capsys.readouterr().err
    near = planned_positions(solver, 0.0)
    near[:-1] += 0.3  # a little off: measurement and encoder rounding
    with DeviceEmulator(
        n_links=solver.n_links, initial=near, watchdog_timeout=PATIENT_WATCHDOG
    ) as dev:
        assert send(dev.port) == 0, capsys.readouterr().err
        assert "state: finished" in capsys.readouterr().out


def test_teleop_refuses_a_robot_far_from_the_start(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import argparse
    import io

    from scdm.cli.teleop import cmd_teleop

    scene = bundled_scene_path("first_reach")
    solver = SlidingControlPoints.from_scene(Scene.load(scene))
    with DeviceEmulator(n_links=solver.n_links, initial=planned_positions(solver, 300.0),
                        watchdog_timeout=PATIENT_WATCHDOG) as dev:  # fmt: skip
        args = argparse.Namespace(
            scene=str(scene), controller="serial", port=dev.port, baud=1_000_000, start="0",
            fast=False, start_tolerance=START_TOLERANCE,
        )  # fmt: skip
        assert cmd_teleop(args, stdin=io.StringIO("target 20\n")) == 2
    err = capsys.readouterr().err
    assert "refused before moving: the robot is " in err and "start tolerance" in err
