"""scdm: follow-the-leader motion for snake-like, cable-driven manipulators (R-SCP).

The public API. Data flows one way: a :class:`Scene` (file) gives the robot
and the control points; :class:`SlidingControlPoints` turns head sliding
lengths into joint points (Algorithm 2), with diagnostics in
:class:`SCPSolution`.
"""

from __future__ import annotations

from scdm._baselines import GeometricSegmentation, GradientSearch
from scdm._cables import (
    CableGeometry,
    cable_lengths_to_joint_angles,
    check_actuator_limits,
    check_joint_limits,
    joint_angles_to_cable_lengths,
    parse_cable_geometry,
)
from scdm._cli import demo_scene_path
from scdm._control_points import (
    control_angles,
    cos_control_angles,
    dtau_next,
    dtau_zero,
    split_path,
    tau_next,
    tau_prev,
)
from scdm._controller import (
    Controller,
    ControllerError,
    ControllerState,
    ControllerStatus,
    ControllerTrajectory,
    Telemetry,
    TrackingSummary,
    trajectory_from_angles,
)
from scdm._device_sim import DeviceEmulator
from scdm._errors import Problem, ScdmError, SceneError, SolverError
from scdm._headspec import parse_head_spec
from scdm._kinematics import forward_kinematics, inverse_kinematics
from scdm._metrics import FollowingMetrics, following_metrics, trajectory_metrics
from scdm._obstacles import (
    Box,
    Capsule,
    MeshObstacle,
    Obstacle,
    Sphere,
    load_sphere_list,
    obstacle_to_json,
    parse_obstacles,
)
from scdm._planning_angle import (
    auxiliary_angle,
    planning_angle,
    planning_angle_jet,
    planning_angle_rates,
    planning_angles_from_joints,
)
from scdm._protocol import PROTOCOL_VERSION, crc16_ccitt
from scdm._robot import DrumBase, PointsBase, Robot
from scdm._rscp import motion_restriction, plan, planning_angle_slopes, rscp
from scdm._safety import (
    BodyReport,
    ControlRegion,
    RegionExitReport,
    RegionReport,
    check_body,
    check_body_in_region,
    check_region,
    safety_report,
)
from scdm._scene import Limits, Scene
from scdm._scp import Windows
from scdm._sequences import HeadSequence, coil_sequence, head_sequence, uncoil_sequence
from scdm._serial_controller import LinkStats, SerialController
from scdm._sim_controller import SimController, SimulatedActuators
from scdm._sliding_control_points import SCPSolution, SlidingControlPoints, Violation
from scdm._trajectory import (
    MotionIssue,
    MotionLimits,
    Step,
    Trajectory,
    finite_differences,
    plan_for_controller,
)

__all__ = [
    "BodyReport",
    "Box",
    "CableGeometry",
    "Capsule",
    "ControlRegion",
    "Controller",
    "ControllerError",
    "ControllerState",
    "ControllerStatus",
    "ControllerTrajectory",
    "DeviceEmulator",
    "DrumBase",
    "FollowingMetrics",
    "GeometricSegmentation",
    "GradientSearch",
    "HeadSequence",
    "Limits",
    "LinkStats",
    "MeshObstacle",
    "MotionIssue",
    "MotionLimits",
    "Obstacle",
    "PROTOCOL_VERSION",
    "PointsBase",
    "Problem",
    "RegionExitReport",
    "RegionReport",
    "Robot",
    "SCPSolution",
    "ScdmError",
    "Scene",
    "SceneError",
    "SerialController",
    "SimController",
    "SimulatedActuators",
    "SlidingControlPoints",
    "SolverError",
    "Sphere",
    "Step",
    "Telemetry",
    "TrackingSummary",
    "Trajectory",
    "Violation",
    "Windows",
    "auxiliary_angle",
    "cable_lengths_to_joint_angles",
    "check_actuator_limits",
    "check_body",
    "check_body_in_region",
    "check_joint_limits",
    "check_region",
    "coil_sequence",
    "control_angles",
    "cos_control_angles",
    "crc16_ccitt",
    "demo_scene_path",
    "dtau_next",
    "dtau_zero",
    "finite_differences",
    "following_metrics",
    "forward_kinematics",
    "head_sequence",
    "inverse_kinematics",
    "joint_angles_to_cable_lengths",
    "load_sphere_list",
    "motion_restriction",
    "obstacle_to_json",
    "parse_cable_geometry",
    "parse_head_spec",
    "parse_obstacles",
    "plan",
    "plan_for_controller",
    "planning_angle",
    "planning_angle_jet",
    "planning_angle_rates",
    "planning_angle_slopes",
    "planning_angles_from_joints",
    "rscp",
    "safety_report",
    "split_path",
    "tau_next",
    "tau_prev",
    "trajectory_from_angles",
    "trajectory_metrics",
    "uncoil_sequence",
]
