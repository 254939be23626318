"""The robot model: kinematics, control points, the planning angle (Eqs. 1-21) and the cables.

Pure functions on numpy arrays. May import :mod:`scdm.errors`,
:mod:`scdm.tolerances` and :mod:`scdm.scene`.
"""

from __future__ import annotations

from scdm.model.cables import cable_lengths_to_joint_angles, joint_angles_to_cable_lengths
from scdm.model.control_points import (
    WORKING_RANGE_HALF_WIDTH,
    control_angles,
    cos_control_angles,
    dtau_next,
    dtau_zero,
    split_path,
    tau_next,
    tau_prev,
)
from scdm.model.kinematics import (
    axis_angle_matrix,
    forward_kinematics,
    frame_from_direction,
    inverse_kinematics,
    rot_y,
    rot_z,
)
from scdm.model.planning_angle import (
    Jet,
    auxiliary_angle,
    planning_angle,
    planning_angle_jet,
    planning_angle_rates,
    planning_angles_from_joints,
)

__all__ = [
    "cable_lengths_to_joint_angles",
    "joint_angles_to_cable_lengths",
    "Jet",
    "WORKING_RANGE_HALF_WIDTH",
    "auxiliary_angle",
    "axis_angle_matrix",
    "control_angles",
    "cos_control_angles",
    "dtau_next",
    "dtau_zero",
    "forward_kinematics",
    "frame_from_direction",
    "inverse_kinematics",
    "planning_angle",
    "planning_angle_jet",
    "planning_angle_rates",
    "planning_angles_from_joints",
    "rot_y",
    "rot_z",
    "split_path",
    "tau_next",
    "tau_prev",
]
