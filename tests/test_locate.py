"""Where the robot is: the head length that fits measured actuators, and ``--from current``.

A pose measured at any head length of a drum scene is located back to that
length; a pose off the path, or one that fits several lengths (a straight
feeder body), is refused with the figures; ``scdm send --from current`` over a
real pty continues from where the last run left the emulated device.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scdm import Scene, SlidingControlPoints
from scdm.errors import InputError
from scdm.hardware import joint_angles_to_cable_lengths
from scdm.hardware.locate import LOCATE_MAX_ERROR, locate_head, planned_positions
from scdm.hardware.plans import plan_for_controller, sample_for_controller
from scdm.hardware.trajectory import trajectory_targets
from scdm.motion.commands import Stop
from scdm.motion.follower_model import FollowerModel
from scdm.motion.online import OnlineFollower
from scdm.scene.bundled import bundled_scene_path
from scdm.scene.cable_geometry import CableGeometry
from tests.test_teleop import _device_sim

DRUM_SCENES = ("ccdhrm_demo", "first_reach", "external_maintenance")
SOLVERS = {
    name: SlidingControlPoints.from_scene(Scene.load(bundled_scene_path(name)))
    for name in (*DRUM_SCENES, "feeder_cavity")
}


def measured(solver: SlidingControlPoints, head: float, *, noise: np.ndarray | None = None):
    """Actuator positions (3N cables, drum) of the planned body at ``head``, as a device reads."""
    positions = planned_positions(solver, head)
    if noise is not None:
        positions[:-1] += noise
    return positions


@given(name=st.sampled_from(DRUM_SCENES), share=st.floats(0.0, 1.0))
def test_a_pose_on_a_drum_path_is_located_at_its_head_length(name: str, share: float) -> None:
    solver = SOLVERS[name]
    head = share * solver.path_length
    estimate = locate_head(solver, measured(solver, head))
    assert abs(estimate.head_length - head) <= 1e-3
    assert estimate.error <= 1e-3


@given(
    name=st.sampled_from(DRUM_SCENES),
    share=st.floats(0.05, 0.95),
    seed=st.integers(0, 2**31),
)
def test_cable_noise_moves_the_estimate_by_little(name: str, share: float, seed: int) -> None:
    """Cables read up to 0.01 mm off (ten counts of the protocol's 1 um): within 0.1 L.

    The joint angles come from the cables and the body from forward
    kinematics from the tail, so cable noise grows along the body: 0.01 mm
    puts the 12-link bodies' joints up to about 1.2 mm off (measured over
    1500 poses), well inside the 5 mm a fit may be.
    """
    solver = SOLVERS[name]
    head = share * solver.path_length
    noise = np.random.default_rng(seed).uniform(-0.01, 0.01, 3 * solver.n_links)
    estimate = locate_head(solver, measured(solver, head, noise=noise))
    assert abs(estimate.head_length - head) <= 0.1 * solver.link_length
    assert estimate.error <= LOCATE_MAX_ERROR


@given(
    name=st.sampled_from(DRUM_SCENES),
    share=st.floats(0.05, 0.95),
    seed=st.integers(0, 2**31),
)
def test_under_coarse_noise_a_pose_is_located_or_refused_never_misplaced(
    name: str, share: float, seed: int
) -> None:
    """0.05 mm of cable noise can put the far joints over 5 mm off: then it is refused."""
    solver = SOLVERS[name]
    head = share * solver.path_length
    noise = np.random.default_rng(seed).uniform(-0.05, 0.05, 3 * solver.n_links)
    try:
        estimate = locate_head(solver, measured(solver, head, noise=noise))
    except InputError as exc:
        assert "fits no head length" in str(exc)
        return
    assert abs(estimate.head_length - head) <= 0.1 * solver.link_length
    assert estimate.error <= LOCATE_MAX_ERROR


def test_a_pose_off_the_path_is_refused_with_its_distance() -> None:
    solver = SOLVERS["first_reach"]
    zero = np.zeros((1, solver.n_links, 2))
    lengths = joint_angles_to_cable_lengths(zero, geometry=CableGeometry())[0]
    straight = np.append(lengths, 0.0)  # a fresh emulator lies straight, its drum at 0
    with pytest.raises(InputError, match="fits no head length") as info:
        locate_head(solver, straight)
    assert "mm away" in str(info.value)


def test_a_pose_that_fits_far_apart_lengths_is_refused() -> None:
    """The feeder's body is straight over its first lengths: the pose does not tell where."""
    solver = SOLVERS["feeder_cavity"]
    with pytest.raises(InputError, match="alike"):
        locate_head(solver, measured(solver, 0.0))


def test_positions_of_another_robot_are_refused() -> None:
    solver = SOLVERS["first_reach"]
    with pytest.raises(InputError, match=f"needs {3 * solver.n_links + 1} finite"):
        locate_head(solver, np.zeros(7))


def _send(scene: str, port: str, *extra: str) -> tuple[int, dict]:
    done = subprocess.run(
        [sys.executable, "-m", "scdm", "send", scene, "--controller", "serial", "--port", port,
         "--baud", "1000000", "--json", *extra],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    return done.returncode, json.loads(done.stdout)


def test_send_and_teleop_from_current_continue_where_the_last_run_left_the_device() -> None:
    """Out to 300 mm, back from 'current' to 100 mm, then teleop from 'current' to 120 mm.

    The emulated robot starts coiled, where the first plan starts (a fresh straight one is
    beyond the start tolerance of it, and refused)."""
    scene = str(bundled_scene_path("first_reach"))
    device, port = _device_sim(0, "--scene", scene, "--head", "0")
    try:
        code, report = _send(scene, port, "--to", "300")
        assert code == 0, report
        assert report["from"] == {"head_length": 0.0, "located_error_mm": None}
        code, report = _send(scene, port, "--from", "current", "--to", "100")
        assert code == 0, report
        assert abs(report["from"]["head_length"] - 300.0) <= 0.05
        assert report["from"]["located_error_mm"] <= 0.5
        assert report["tracking_mm"]["final_tip"] <= 0.5
        done = subprocess.run(
            [sys.executable, "-m", "scdm", "teleop", scene, "--controller", "serial",
             "--port", port, "--baud", "1000000", "--from", "current"],
            input="target 120\n", capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        records = [json.loads(line) for line in done.stdout.splitlines()]
        assert abs(records[0]["head_length"] - 100.0) <= 2.0  # one period from 100 mm
        assert records[-1]["head_length"] == 120.0
    finally:
        device.kill()
        device.wait()


def test_send_from_current_refuses_a_device_that_is_off_the_path() -> None:
    """A fresh emulator lies straight: 'current' fits no length, so nothing moves (exit 2)."""
    scene = str(bundled_scene_path("first_reach"))
    device, port = _device_sim(SOLVERS["first_reach"].n_links)
    try:
        code, report = _send(scene, port, "--from", "current")
        assert code == 2 and "fits no head length" in report["errors"][0], report
    finally:
        device.kill()
        device.wait()


def test_from_must_be_a_length_or_current(capsys: pytest.CaptureFixture[str]) -> None:
    from scdm.cli.main import main

    code = main(["send", str(bundled_scene_path("first_reach")), "--from", "somewhere"])
    assert code == 2 and "--from" in capsys.readouterr().err


def test_the_scenes_cable_section_is_what_plans_streams_and_locating_use() -> None:
    """A robot whose ``robot.cables`` differ from the defaults is driven, and found, by them."""
    base = Scene.load(bundled_scene_path("first_reach"))
    cables = dataclasses.replace(
        base.robot.cables, radius=12.0, stagger_deg=20.0, max_cable_speed=80.0
    )
    scene = dataclasses.replace(base, robot=dataclasses.replace(base.robot, cables=cables))
    planned = plan_for_controller(scene, start=0.0, stop=300.0)
    model = FollowerModel.from_scene(scene)
    streamed = sample_for_controller(
        OnlineFollower(model, head_length=300.0).step(Stop()), scene, model
    )
    for traj in (planned, streamed):
        assert dataclasses.replace(traj.cables, joint_limit_deg=0.0) == dataclasses.replace(
            cables, joint_limit_deg=0.0
        )
        assert traj.cables.joint_limit == pytest.approx(scene.robot.joint_limit, abs=1e-15)
        lengths = trajectory_targets(traj).positions[:, :-1]
        np.testing.assert_allclose(
            lengths, joint_angles_to_cable_lengths(traj.joint_angles, geometry=cables), atol=1e-9
        )
        default = joint_angles_to_cable_lengths(traj.joint_angles, geometry=CableGeometry())
        assert np.abs(lengths - default).max() > 0.1, "the section changes what is sent"
    solver = SlidingControlPoints.from_scene(scene)
    sol = solver.solve(np.array([300.0]))
    lengths = joint_angles_to_cable_lengths(sol.joint_angles, geometry=cables)[0]
    estimate = locate_head(scene, np.append(lengths, np.nan_to_num(sol.drum_rotation[0])))
    assert abs(estimate.head_length - 300.0) <= 1e-3


def test_the_emulator_emulates_a_scenes_robot_from_where_it_starts(tmp_path) -> None:
    """`device-sim --scene F --head 300`: its cables and pose; a send from 'current' goes on."""
    data = json.loads(bundled_scene_path("first_reach").read_text())
    data["robot"]["cables"] = {"h_before": 16.0, "h_after": 16.0, "stagger_deg": 15.0}
    file = tmp_path / "own_cables.json"
    file.write_text(json.dumps(data))
    device, port = _device_sim(0, "--scene", str(file), "--head", "300")
    try:
        code, report = _send(str(file), port, "--from", "current", "--to", "350")
        assert code == 0, report
        assert report["from"]["head_length"] == pytest.approx(300.0, abs=0.05)  # um encoders
        assert report["from"]["located_error_mm"] < 0.5
    finally:
        device.kill()
        device.wait()
    from scdm.cli.main import main

    assert main(["device-sim", "--scene", str(file), "--links", "4"]) == 2
    assert main(["device-sim", "--scene", str(file), "--head", "99999"]) == 2
