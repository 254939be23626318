"""R-SCP plans turned into what the controllers play (:class:`ControllerTrajectory`)."""

from __future__ import annotations

import math

import numpy as np

from scdm.hardware.controller import ControllerTrajectory
from scdm.motion.plan import plan
from scdm.scene.cable_geometry import CableGeometry
from scdm.scene.robot import DrumBase
from scdm.scene.scene_file import Scene


def plan_for_controller(
    scene: Scene, *, start: float | None, stop: float | None
) -> ControllerTrajectory:
    """Plan the scene's motion from ``start`` to ``stop`` with R-SCP, as a controller needs it.

    Args:
        scene: a :class:`~scdm.Scene`; its ``limits`` bound the motion.
        start: first head sliding length (mm); None for 0 (coiled).
        stop: last head sliding length (mm); None for the path's end.

    Returns:
        A :class:`~scdm.hardware.controller.ControllerTrajectory`: the R-SCP samples'
        joint angles, drum angle, joint points and per-sample tail frame
        (the base of forward kinematics), with the drum's centre and axis.
        Limits the plan could not hold are left for the controller's own
        check (:func:`~scdm.hardware.controller.check_trajectory`), which refuses it.

    Raises:
        InputError: unusable input (lengths off the path, bad limits).
    """
    traj = plan(scene, start=start, stop=stop)
    robot = scene.robot
    drum = robot.base if isinstance(robot.base, DrumBase) else None
    return ControllerTrajectory(
        t=traj.t,
        joint_angles=traj.joint_angles,
        drum_angle=np.nan_to_num(traj.drum_rotation),
        joints=traj.joints,
        period=traj.period,
        link_length=robot.link_length,
        base_position=traj.joints[:, 0],
        base_rotation=traj.tail_frames,
        cables=CableGeometry(joint_limit_deg=math.degrees(robot.joint_limit)),
        drum_center=None if drum is None else drum.center,
        drum_axis=None if drum is None else drum.axis,
    )


__all__ = ["plan_for_controller"]
