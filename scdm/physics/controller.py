"""The simulated controller with physics behind its drives (``--controller mujoco``).

:class:`PhysicsController` is a :class:`~scdm.hardware.SimController`: the same
drives, limits, lag and faults. Every simulation step the drives' joint-side
cable lengths (after their slack) and the drum angle are handed to the
physical robot, which steps at its own timestep. The encoders still read the
drives; the body is wherever the physics puts it, and :meth:`ground_truth`
says where, with the tracking error against the plan that the encoders hide.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from scdm.hardware.cables import cable_lengths_to_joint_angles
from scdm.hardware.errors import ControllerFault
from scdm.hardware.sim import SimController
from scdm.hardware.trajectory import ActuatorTargets, ControllerTrajectory
from scdm.physics.model import RobotModel, build_model
from scdm.physics.params import PhysicsParams, scene_physics
from scdm.physics.simulation import GroundTruth, PhysicsFault, RobotSimulation
from scdm.scene.scene_file import Scene


class PhysicsController(SimController):
    """A :class:`~scdm.hardware.SimController` whose drives move a MuJoCo robot.

    Args:
        scene: the scene whose robot and obstacles are simulated.
        params: the physics; the scene's ``physics`` section (or its defaults) if None.
        **options: everything :class:`~scdm.hardware.SimController` takes (``clock``,
            ``realtime``, ``stuck``, ``slack``, ...).
    """

    def __init__(
        self, *, scene: Scene, params: PhysicsParams | None = None, **options: Any
    ) -> None:
        super().__init__(**options)
        self._robot: RobotModel = build_model(
            scene, scene_physics(scene) if params is None else params
        )
        self._physics = RobotSimulation(self._robot)
        self._physics_lock = threading.Lock()
        self._posed = False
        self._broken: str | None = None

    @property
    def robot(self) -> RobotModel:
        """The physical robot's model."""
        return self._robot

    @property
    def simulation(self) -> RobotSimulation:
        """The physical robot. Its time moves with the controller's clock; a caller may step
        it by hand while the controller stands (what the body does after an e-stop)."""
        return self._physics

    def ground_truth(self) -> tuple[GroundTruth, np.ndarray] | None:
        """The body's ground truth now and the plan's joint points (N + 1, 3) it should be at.

        None before a load.
        """
        with self._cond:
            trajectory, sent = self._trajectory, self._next_index
        if trajectory is None or not self._posed:
            return None
        index = min(max(sent - 1, 0), trajectory.n_samples - 1)
        with self._physics_lock:
            truth = self._physics.state()
        return truth, trajectory.joints[index]

    def actual_shape(self) -> np.ndarray | None:
        """The physical body's joint points (N + 1, 3) now; None before a load."""
        if not self._posed:
            return None
        with self._physics_lock:
            return self._physics.joints()

    # -- hooks -----------------------------------------------------------------------------

    def _prepare(self, trajectory: ControllerTrajectory, targets: ActuatorTargets) -> None:
        fresh = self.actuators is None or self.actuators.n_segments != trajectory.n_links
        super()._prepare(trajectory, targets)
        if trajectory.n_links != self._robot.n_links:
            raise ControllerFault(
                f"the physical robot has {self._robot.n_links} links, the trajectory "
                f"{trajectory.n_links}"
            )
        if fresh or not self._posed:
            angles, drum = trajectory.joint_angles[0], float(trajectory.drum_angle[0])
            if not fresh and self.actuators is not None:  # started again where the drives are
                side = self.actuators.joint_side()
                angles = cable_lengths_to_joint_angles(
                    side[None, :-1], geometry=trajectory.cables, initial=angles[None]
                )[0]
                drum = float(side[-1])
            with self._physics_lock:
                self._physics.set_pose(
                    angles,
                    drum_angle=drum,
                    base_position=trajectory.base_position[0],
                    base_rotation=trajectory.base_rotation[0],
                )
            self._posed, self._broken = True, None

    def _advance_to(self, when: float) -> None:
        with self._clock_lock:
            step = when - self._sim_time
            if step <= 0:
                return
            self._sim_time = when
        actuators = self.actuators
        if actuators is None:
            return
        if not self._posed or self._broken is not None:
            actuators.advance(step)
            return
        dt = self._robot.params.timestep
        steps = max(1, round(step / dt))
        base = self._base_pose()
        with self._physics_lock:
            try:
                for _ in range(steps):
                    actuators.advance(step / steps)
                    side, speed = actuators.joint_side(), actuators.velocities
                    self._physics.command(
                        side[:-1],
                        cable_speeds=speed[:-1],
                        drum_angle=float(side[-1]),
                        drum_speed=float(speed[-1]),
                        base_position=base[0],
                        base_rotation=base[1],
                    )
                    self._physics.step(step / steps)
                self._physics.check_joint_limits()
            except PhysicsFault as exc:
                self._broken = str(exc)
                raise ControllerFault(f"physics: {exc}") from exc

    def _log_measured(self, index: int, measured: np.ndarray, target: np.ndarray) -> None:
        super()._log_measured(index, measured, target)
        recorder, trajectory = self._recorder, self._trajectory
        if recorder is None or trajectory is None or not self._posed:
            return
        with self._physics_lock:
            truth = self._physics.state()
        index = min(index, trajectory.n_samples - 1)
        message = {"index": index, "planned_joints": trajectory.joints[index].tolist()}
        recorder.write("/scdm/ground_truth", self._now(), message | truth.to_json())

    def _clear(self) -> None:
        super()._clear()
        if self._broken is not None:  # a reset starts the physics again, at rest where it was
            with self._physics_lock:
                self._posed = False
            self._broken = None

    def _base_pose(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """A feeder's base frame at the sample being played (a drum's rides on its hinge)."""
        with self._cond:
            trajectory, sent = self._trajectory, self._next_index
        if trajectory is None or self._robot.has_drum:
            return None, None
        index = min(max(sent - 1, 0), trajectory.n_samples - 1)
        return trajectory.base_position[index], trajectory.base_rotation[index]


__all__ = ["PhysicsController"]
