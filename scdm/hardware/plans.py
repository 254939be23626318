"""R-SCP plans turned into what the controllers play (:class:`ControllerTrajectory`)."""

from __future__ import annotations

import math

import numpy as np

from scdm.hardware.trajectory import ControllerTrajectory
from scdm.motion.follower_model import FollowerModel
from scdm.motion.online import Sample, plan_from_state
from scdm.motion.plan import plan
from scdm.motion.trajectory import Trajectory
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
        A :class:`~scdm.hardware.trajectory.ControllerTrajectory`: the R-SCP samples'
        joint angles, drum angle, joint points and per-sample tail frame
        (the base of forward kinematics), with the drum's centre and axis.
        Limits the plan could not hold are left for the controller's own
        check (:func:`~scdm.hardware.trajectory.check_trajectory`), which refuses it.

    Raises:
        InputError: unusable input (lengths off the path, bad limits).
    """
    return controller_trajectory(plan(scene, start=start, stop=stop), scene)


def controller_trajectory(traj: Trajectory, scene: Scene) -> ControllerTrajectory:
    """An R-SCP trajectory of ``scene`` as a controller plays it (and checks it)."""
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
        cables=robot.cable_geometry(),
        drum_center=None if drum is None else drum.center,
        drum_axis=None if drum is None else drum.axis,
    )


def sample_for_controller(
    sample: Sample, scene: Scene, model: FollowerModel
) -> ControllerTrajectory:
    """One follower sample as the one-sample trajectory :meth:`StreamingController.stream` takes."""
    robot = scene.robot
    drum = robot.base if isinstance(robot.base, DrumBase) else None
    return ControllerTrajectory(
        t=np.array([sample.t]),
        joint_angles=sample.joint_angles[None],
        drum_angle=np.array([0.0 if math.isnan(sample.drum_angle) else sample.drum_angle]),
        joints=sample.joints[None],
        period=model.limits.period,
        link_length=robot.link_length,
        base_position=sample.joints[0],
        base_rotation=model.tail_frame(sample.drum_angle),
        cables=robot.cable_geometry(),
        drum_center=None if drum is None else drum.center,
        drum_axis=None if drum is None else drum.axis,
    )


def plan_from_current(
    scene: Scene, *, head_length: float, stop: float | None, head_speed: float = 0.0
) -> ControllerTrajectory:
    """:func:`plan_for_controller` from the robot's current state (send from anywhere).

    Uses :func:`scdm.motion.plan_from_state`: at rest, the time-optimal plan
    from ``head_length`` to ``stop`` (either way); moving, the online
    follower's way there within the limits.
    """
    traj = plan_from_state(scene, head_length=head_length, stop=stop, head_speed=head_speed)
    return controller_trajectory(traj, scene)


__all__ = [
    "controller_trajectory",
    "plan_for_controller",
    "plan_from_current",
    "sample_for_controller",
]
