"""The physical robot (MuJoCo): its geometry is the project's, it tracks plans, its statics are
the chain's closed form, its faults are faults, its contacts are the safety kernels' and its
runs are deterministic."""

from __future__ import annotations

import dataclasses
import json
import math

import mujoco
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from scdm import Scene
from scdm.errors import InputError, SceneError
from scdm.hardware import (
    SimController,
    SteppedClock,
    joint_angles_to_cable_lengths,
    plan_for_controller,
)
from scdm.hardware.trajectory import ControllerTrajectory, trajectory_targets
from scdm.model.kinematics import forward_kinematics
from scdm.physics import (
    MM,
    PhysicsController,
    PhysicsFault,
    PhysicsParams,
    RobotSimulation,
    build_model,
    parse_physics,
    simulate_plan,
)
from scdm.rotations import axis_angle_matrix, frame_from_direction
from scdm.safety import check_body, first_contact
from scdm.scene import (
    CableGeometry,
    Capsule,
    DrumBase,
    MeshObstacle,
    PointsBase,
    Robot,
    bundled_scene_names,
)
from scdm.scene.bundled import bundled_scene_path
from tests._helpers import play_to_end, wait_for

ZERO_G = (0.0, 0.0, 0.0)


def _scene(name: str) -> Scene:
    return Scene.load(bundled_scene_path(name))


def _robot_scene(
    *,
    n: int,
    link: float,
    drum: bool,
    offset: float,
    stagger: float,
    tilt: float,
) -> Scene:
    """A robot of another size than the demo's, on a drum or a tilted straight feeder."""
    diameter = link / 5.0
    cables = CableGeometry(
        radius=0.35 * diameter,
        h_before=0.05 * link,
        h_after=0.05 * link,
        offset_deg=offset,
        stagger_deg=stagger,
    )
    direction = np.array([math.cos(tilt), 0.3 * math.sin(tilt), math.sin(tilt)])
    direction /= np.linalg.norm(direction)
    if drum:
        axis = np.array([math.sin(tilt), 1.0, 0.2])
        axis /= np.linalg.norm(axis)
        base = DrumBase(center=np.array([0.0, 0.0, 3 * link]), radius=2.5 * link, axis=axis)
        exit_point = base.center + base.radius * frame_from_direction(axis, direction)[:, 1]
        start = exit_point
    else:
        points = np.arange(n + 1)[:, None] * link * direction
        base = PointsBase(points=points, up=np.array([0.0, 0.0, 1.0]))
        start = points[-1]
    robot = Robot(n_links=n, link_length=link, link_diameter=diameter, base=base, cables=cables)
    path = start + np.arange(3)[:, None] * link * direction
    return Scene(robot=robot, path=path, name="generated")


def _pose(sim: RobotSimulation, angles: np.ndarray, drum: float) -> tuple[np.ndarray, np.ndarray]:
    """Tendon lengths less their straight runs (mm) and joint points (mm) of a pose."""
    sim.set_pose(angles, drum_angle=drum)
    d = sim.data
    return d.ten_length / MM - sim.robot.straight_runs, sim.joints()


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(2, 12),
    link=st.floats(40.0, 400.0),
    drum=st.booleans(),
    offset=st.floats(-180.0, 180.0),
    stagger=st.sampled_from([0.0, 7.5, -40.0]),
    tilt=st.floats(-1.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    at_limit=st.booleans(),
    drum_angle=st.floats(-3.0, 3.0),
)
def test_tendons_are_the_cable_model_and_bodies_the_kinematics(
    n, link, drum, offset, stagger, tilt, seed, at_limit, drum_angle
) -> None:
    scene = _robot_scene(n=n, link=link, drum=drum, offset=offset, stagger=stagger, tilt=tilt)
    robot = build_model(scene, PhysicsParams(gravity=ZERO_G))
    limit = scene.robot.joint_limit
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-limit, limit, (n, 2))
    if at_limit:
        angles = np.sign(angles) * limit  # every hinge at its stop
    drum_angle = drum_angle if drum else 0.0
    lengths, joints = _pose(RobotSimulation(robot), angles, drum_angle)
    geometry = scene.robot.cable_geometry()
    expected = joint_angles_to_cable_lengths(angles, geometry=geometry)
    np.testing.assert_allclose(lengths, expected, rtol=0.0, atol=1e-8)
    # The tail frame rides on the drum: turned about its axis by the drum angle.
    turn = axis_angle_matrix(scene.robot.base.axis, drum_angle) if drum else np.eye(3)
    center = scene.robot.base.center if drum else np.zeros(3)
    position = center + turn @ (robot.base_offset - center)
    fk = forward_kinematics(
        angles,
        base_position=position,
        base_rotation=turn @ robot.base_rotation,
        link_length=link,
    )
    np.testing.assert_allclose(joints, fk, rtol=0.0, atol=1e-8)


def test_a_hundred_links_with_offset_and_stagger() -> None:
    scene = _robot_scene(n=100, link=100.0, drum=True, offset=17.0, stagger=3.0, tilt=0.4)
    robot = build_model(scene, PhysicsParams(gravity=ZERO_G))
    angles = np.random.default_rng(3).uniform(-0.5, 0.5, (100, 2))
    lengths, _ = _pose(RobotSimulation(robot), angles, 1.3)
    expected = joint_angles_to_cable_lengths(angles, geometry=scene.robot.cable_geometry())
    np.testing.assert_allclose(lengths, expected, rtol=0.0, atol=1e-8)


def test_moment_arms_are_the_cable_models_derivatives() -> None:
    scene = _robot_scene(n=6, link=200.0, drum=False, offset=10.0, stagger=5.0, tilt=0.2)
    robot = build_model(scene, PhysicsParams(gravity=ZERO_G))
    sim = RobotSimulation(robot)
    angles = np.random.default_rng(5).uniform(-0.4, 0.4, (6, 2))
    sim.set_pose(angles)
    geometry = scene.robot.cable_geometry()
    m, d = sim.model, sim.data
    jacobian = np.zeros((m.ntendon, m.nv))  # MuJoCo keeps ten_J sparse
    mujoco.mju_sparse2dense(jacobian, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    h = 1e-6
    for j in range(6):
        for axis, dofs in ((0, robot.alpha_dof), (1, robot.beta_dof)):
            up, down = angles.copy(), angles.copy()
            up[j, axis] += h
            down[j, axis] -= h
            numeric = (
                joint_angles_to_cable_lengths(up, geometry=geometry)
                - joint_angles_to_cable_lengths(down, geometry=geometry)
            ) / (2 * h)
            arm = jacobian[:, dofs[j]] / MM  # mm per rad
            np.testing.assert_allclose(arm, numeric, rtol=0.0, atol=1e-6)


@pytest.mark.parametrize("name", bundled_scene_names())
def test_the_body_tracks_every_bundled_plan(name: str) -> None:
    """Inextensible cables and no contact: within 1 mm without gravity, and within the
    README's budget (1.5 mm) with it. The demo's plan touches its obstacles, so obstacles
    are left out here (contact has its own test)."""
    scene = dataclasses.replace(_scene(name), obstacles=())
    trajectory = plan_for_controller(scene, start=None, stop=None)
    for gravity, budget in ((ZERO_G, 1.0), ((0.0, 0.0, -9810.0), 1.5)):
        report = simulate_plan(
            build_model(scene, PhysicsParams(gravity=gravity)), trajectory, sample_every=10
        )
        assert report.fault is None
        assert len(report.t) == (trajectory.n_samples - 1) // 10 + 1 + (
            (trajectory.n_samples - 1) % 10 != 0
        )
        assert report.joint_errors.max() <= budget, (gravity, report.joint_errors.max())
        assert not report.buckled and not report.contacts


def _gravity_torques(scene: Scene, angles: np.ndarray, mass: float, gravity: np.ndarray):
    """Generalised gravity force of every hinge (N m), from the link centres' kinematics."""
    robot = scene.robot
    base = robot.base_points(scene.path[0])
    frame = robot.initial_tail_frame(base)

    def potential(q: np.ndarray) -> float:
        joints = forward_kinematics(
            q, base_position=base[0], base_rotation=frame, link_length=robot.link_length
        )
        centres = 0.5 * (joints[:-1] + joints[1:]) * MM
        return float(-mass * np.sum(centres @ (gravity * MM)))

    h = 1e-6
    torques = np.zeros(angles.shape)
    for index in np.ndindex(angles.shape):
        up, down = angles.copy(), angles.copy()
        up[index] += h
        down[index] -= h
        torques[index] = -(potential(up) - potential(down)) / (2 * h)
    return torques


def _statics(scene: Scene, angles: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """Cable tensions (N) that hold the chain: from the head back, at each joint the two taut
    cables of its segment balance what the links beyond and the later segments' cables leave."""
    geometry = scene.robot.cable_geometry()
    n, h = len(angles), 1e-6
    arms = np.zeros((3 * n, n, 2))  # d length / d angle (m per rad)
    for index in np.ndindex(angles.shape):
        up, down = angles.copy(), angles.copy()
        up[index] += h
        down[index] -= h
        diff = joint_angles_to_cable_lengths(up, geometry=geometry) - joint_angles_to_cable_lengths(
            down, geometry=geometry
        )
        arms[(slice(None), *index)] = diff / (2 * h) * MM
    tension = np.zeros(3 * n)
    for j in range(n - 1, -1, -1):
        # A cable pulls: its force on the hinges is -arm x tension, which balances gravity.
        rest = torques[j] - arms[3 * (j + 1) :, j].T @ tension[3 * (j + 1) :]
        own = arms[3 * j : 3 * j + 3, j]  # (3, 2)
        for slack in range(3):
            taut = [k for k in range(3) if k != slack]
            t = np.linalg.solve(own[taut].T, rest)
            if np.all(t >= -1e-9):
                tension[[3 * j + k for k in taut]] = t
                break
        else:
            raise AssertionError(f"no pair of cables holds joint {j}")
    return tension


def test_statics_tensions_are_the_chains_closed_form() -> None:
    scene = _robot_scene(n=6, link=200.0, drum=False, offset=0.0, stagger=0.0, tilt=0.0)
    gravity = np.array([0.0, 0.0, -9810.0])
    params = PhysicsParams(gravity=tuple(gravity), pretension=0.0, link_mass=0.3)
    sim = RobotSimulation(build_model(scene, params))
    angles = np.array(
        [[0.1, -0.05], [-0.05, 0.1], [0.08, 0.0], [0.0, -0.1], [-0.1, 0.05], [0.05, 0.05]]
    )
    sim.set_pose(angles)
    sim.step(2.0)  # settle under gravity, the cables holding their commanded lengths
    assert np.abs(sim.data.qvel).max() < 1e-6
    settled = sim.joint_angles()
    expected = _statics(scene, settled, _gravity_torques(scene, settled, 0.3, gravity))
    found = sim.tensions()
    taut = expected > 1.0
    np.testing.assert_allclose(found[taut], expected[taut], rtol=0.05)
    assert np.all(found[~taut] < 0.05 * expected.max())
    assert np.abs(settled - angles).max() < math.radians(0.05)  # inextensible: no sag to speak of


def test_a_divergence_is_a_fault_never_a_silent_reset() -> None:
    scene = _scene("first_reach")
    trajectory = plan_for_controller(scene, start=None, stop=300.0)
    sim = RobotSimulation(build_model(scene, PhysicsParams()))
    sim.set_pose(trajectory.joint_angles[0], drum_angle=0.0)
    for _ in range(2):  # the second divergence too (MuJoCo's counts restart at each reset)
        sim.data.qvel[:] = 1e12  # an impulse no model survives
        with pytest.raises(PhysicsFault, match="diverged"):
            sim.step(0.01)
    with PhysicsController(scene=scene) as controller:
        controller.connect()
        controller.load(trajectory)
        controller.simulation.data.qvel[:] = 1e12
        controller.start()
        status = controller.wait(30.0)
        assert status.state == "fault" and "physics" in (status.reason or "")
        assert "diverged" in status.reason


def test_an_emergency_stop_holds_the_pose_under_gravity() -> None:
    scene = _scene("first_reach")
    trajectory = plan_for_controller(scene, start=None, stop=1200.0)
    clock = SteppedClock()
    with PhysicsController(scene=scene, clock=clock) as controller:
        controller.connect()
        controller.load(trajectory)
        controller.start()
        assert wait_for(lambda: clock.waiting() > 0, 20.0)
        clock.advance(10.0)
        assert controller.status().next_index >= 450  # 10 s of the plan's 20 ms periods
        controller.emergency_stop("test")
        clock.advance(0.04)
        assert controller.wait(5.0).state == "estopped"
        held = controller.actual_shape()
        assert held is not None
        controller.hold_for(2.0)  # the drives stand; the body hangs on its cables
        moved = np.linalg.norm(controller.simulation.joints() - held, axis=1).max()
        assert moved < 0.5, moved


def test_the_first_contact_is_where_the_safety_kernels_put_it() -> None:
    scene = _scene("ccdhrm_demo")
    full = plan_for_controller(scene, start=None, stop=None)
    predicted = first_contact(full.joints, scene.obstacles, diameter=scene.robot.link_diameter)
    assert predicted is not None
    keep = slice(0, predicted.row + 20)
    trajectory = _head(full, keep)
    report = simulate_plan(build_model(scene, PhysicsParams(gravity=ZERO_G)), trajectory)
    assert report.contacts
    first = report.contacts[0]
    assert abs(first.sample - predicted.row) <= 2
    assert first.contact.obstacle == predicted.obstacle
    assert first.contact.link == predicted.link


@pytest.mark.parametrize("name", ["first_reach", "external_maintenance", "feeder_cavity"])
def test_clearances_are_the_safety_kernels(name: str) -> None:
    scene = _scene(name)
    trajectory = _head(plan_for_controller(scene, start=None, stop=None), slice(0, None, 97))
    report = simulate_plan(build_model(scene, PhysicsParams()), trajectory)
    kernels = check_body(report.joints, scene.obstacles, diameter=scene.robot.link_diameter)
    np.testing.assert_allclose(report.clearance, kernels.clearance.min(axis=1), atol=1e-6)


def test_the_same_plan_gives_bit_identical_truth() -> None:
    scene = _scene("first_reach")
    trajectory = plan_for_controller(scene, start=None, stop=400.0)
    runs = [simulate_plan(build_model(scene, PhysicsParams()), trajectory) for _ in range(2)]
    for field in ("joints", "joint_angles", "tensions", "drum_torque", "clearance"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))


def test_physics_sections_are_checked_field_by_field() -> None:
    assert parse_physics(None) == PhysicsParams()
    params = parse_physics({"link_mass": 0.5, "cables": "elastic", "gravity": [0, 0, -1000]})
    assert params.link_mass == 0.5 and params.cables == "elastic"
    with pytest.raises(SceneError) as caught:
        parse_physics(
            {"link_mass": -1, "cables": "rubber", "timestep": 0.1, "gravity": [0, "x"], "mass": 1}
        )
    text = str(caught.value)
    for where in ("physics.link_mass", "physics.cables", "physics.timestep", "physics.gravity"):
        assert where in text
    assert "physics.mass: unknown field" in text
    data = json.loads(bundled_scene_path("first_reach").read_text())
    data["physics"] = {"timestep": "fast"}
    with pytest.raises(SceneError, match="physics.timestep: expected a finite number"):
        Scene.from_dict(data)  # checked when the scene loads, not first when it is simulated


def test_mujoco_limits_are_soft_so_an_overrun_is_checked() -> None:
    scene = _robot_scene(n=3, link=200.0, drum=False, offset=0.0, stagger=0.0, tilt=0.0)
    sim = RobotSimulation(build_model(scene, PhysicsParams(gravity=ZERO_G)))
    sim.set_pose(np.zeros((3, 2)))
    sim.data.qpos[sim.robot.beta_qpos[1]] = scene.robot.joint_limit + math.radians(3.0)
    mujoco.mj_forward(sim.model, sim.data)
    with pytest.raises(PhysicsFault, match="joint 1 beta overran its limit by 3.00 deg"):
        sim.check_joint_limits()


def _head(trajectory: ControllerTrajectory, rows: slice) -> ControllerTrajectory:
    """Some samples of a trajectory, as a trajectory (times re-spaced at the period)."""
    count = len(trajectory.t[rows])
    step = rows.step or 1
    return dataclasses.replace(
        trajectory,
        t=trajectory.t[0] + trajectory.period * step * np.arange(count),
        joint_angles=trajectory.joint_angles[rows],
        drum_angle=trajectory.drum_angle[rows],
        joints=trajectory.joints[rows],
        base_position=trajectory.base_position[rows],
        base_rotation=trajectory.base_rotation[rows],
        period=trajectory.period * step,
    )


def test_a_stuck_drive_that_should_pay_out_leaves_its_joint_loose_within_its_cables() -> None:
    """A drive stuck while the plan shortens its cable leaves that cable longer than the body
    needs: it goes slack and its joint is loose, free within what the three lengths allow.
    The body before that joint stays on plan, no cable is longer than its drive holds, and
    the kinematic model, which takes every cable as taut, finds no bend that fits."""
    scene = _scene("first_reach")
    trajectory = plan_for_controller(scene, start=None, stop=400.0)
    lengths = trajectory_targets(trajectory).cable_lengths
    shortening = np.all(np.diff(lengths, axis=0) <= 1e-12, axis=0)
    drop = np.where(shortening, lengths[0] - lengths[-1], -np.inf)
    stuck = int(np.argmax(drop))
    assert drop[stuck] > 1.0  # it should have been hauled in by over a millimetre
    options = {"stuck": (stuck,), "max_following_error": 1e6, "time_constant": 0.001}
    params = PhysicsParams(gravity=ZERO_G)
    with PhysicsController(scene=scene, params=params, **options) as controller:
        play_to_end(controller, trajectory)
        found = controller.ground_truth()
    with SimController(**options) as kinematic:
        play_to_end(kinematic, trajectory)
        with pytest.raises(InputError, match="inconsistent"):
            kinematic.actual_shape()
    assert found is not None
    truth, planned = found
    assert truth.slack[stuck]
    assert np.all(truth.cable_lengths <= truth.commanded + 0.05)  # inextensible
    loose = stuck // 3  # the joint the stuck cable's segment bends
    errors = np.linalg.norm(truth.joints - planned, axis=1)
    assert errors[: loose + 1].max() < 1.0


def test_obstacles_mujoco_cannot_build_are_made_or_refused_by_name() -> None:
    """A capsule of one point is a ball; a closed mesh collides as its convex hull (clearances
    as the kernels' for a convex one, to MuJoCo's single-precision mesh vertices); a flat mesh
    has no hull and is refused by name."""
    scene = _scene("first_reach")
    pose = plan_for_controller(scene, start=None, stop=300.0)
    head = pose.joints[-1, -1]
    dot = Capsule(a=head + [0, 0, 300.0], b=head + [0, 0, 300.0], radius=40.0, name="dot")
    moved = trimesh.transformations.translation_matrix(head + [0, 400.0, 0])
    cube = MeshObstacle(mesh=trimesh.creation.box((200.0, 200.0, 200.0), moved), name="cube")
    for obstacles in ((dot,), (cube,)):
        sim = RobotSimulation(
            build_model(dataclasses.replace(scene, obstacles=obstacles), PhysicsParams())
        )
        sim.set_pose(pose.joint_angles[-1])
        kernels = check_body(sim.joints(), obstacles, diameter=scene.robot.link_diameter)
        clearance, nearest = sim.clearance()
        assert clearance == pytest.approx(kernels.clearance.min(), abs=1e-3)
        assert nearest == obstacles[0].name
    square = [[0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 0]]
    sheet = MeshObstacle(mesh=trimesh.Trimesh(square, [[0, 1, 2], [1, 3, 2]]), name="sheet")
    with pytest.raises(InputError, match=r"obstacles\[1\] \(sheet\): a flat mesh"):
        build_model(dataclasses.replace(scene, obstacles=(dot, sheet)), PhysicsParams())
