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

from scdm.errors import Problem, ScdmError
from scdm.hardware.cables import cable_lengths_to_joint_angles
from scdm.hardware.errors import ControllerError, ControllerFault
from scdm.hardware.sim import SimController, SimulatedActuators
from scdm.hardware.trajectory import ActuatorTargets, ControllerTrajectory
from scdm.physics.model import RobotModel, build_model
from scdm.physics.params import PhysicsParams, scene_physics
from scdm.physics.simulation import GroundTruth, PhysicsFault, RobotSimulation
from scdm.scene.scene_file import Scene

REALTIME_CATCH_UP = 0.5
"""In real time, more robot time than this (s) due at once means the physics cannot keep up."""
_IDLE_STATES = frozenset({"disconnected", "idle", "finished", "stopped", "fault", "estopped"})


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
        self._owed = 0.0  # controller time not yet stepped (less than one physics step)

    @property
    def robot(self) -> RobotModel:
        """The physical robot's model."""
        return self._robot

    @property
    def simulation(self) -> RobotSimulation:
        """The physical robot (read it; step it only through :meth:`hold_for`)."""
        return self._physics

    def hold_for(self, seconds: float) -> None:
        """Step the physics ``seconds`` with the drives where they stand, outside any run (on a
        virtual clock, where nothing else steps it): what the body does after an e-stop."""
        with self._physics_lock:
            self._physics.step(seconds)

    def use_scene(self, scene: Scene) -> None:
        """Simulate ``scene``'s robot and obstacles from now on (another scene was opened).

        The body starts again at the next load, at rest where the drives are.

        Raises:
            ControllerError: a run is on.
        """
        with self._cond:
            self._require(_IDLE_STATES, "change the simulated scene")
        robot = build_model(scene, scene_physics(scene))
        with self._physics_lock:
            self._robot, self._physics = robot, RobotSimulation(robot)
            self._posed, self._owed = False, 0.0

    def ground_truth(self) -> tuple[GroundTruth, np.ndarray] | None:
        """The body's ground truth now and the plan's joint points (N + 1, 3) it should be at.

        None before a load, and after the physics diverged (until a reset).
        """
        current = self._current_sample()
        if current is None or not self._posed or self._broken is not None:
            return None
        trajectory, index = current
        with self._physics_lock:
            truth = self._physics.state()
        return truth, trajectory.joints[index]

    def actual_shape(self) -> np.ndarray | None:
        """The physical body's joint points (N + 1, 3) now; None before a load or diverged."""
        if not self._posed or self._broken is not None:
            return None
        with self._physics_lock:
            return self._physics.joints()

    # -- hooks -----------------------------------------------------------------------------

    def _prepare(self, trajectory: ControllerTrajectory, targets: ActuatorTargets) -> None:
        if trajectory.n_links != self._robot.n_links:  # before the drives are touched
            raise ControllerError(
                Problem(
                    "trajectory",
                    f"the physical robot has {self._robot.n_links} links, the trajectory "
                    f"{trajectory.n_links}: connect again with this scene",
                )
            )
        fresh = self.actuators is None or self.actuators.n_segments != trajectory.n_links
        super()._prepare(trajectory, targets)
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

    def _advance_drives(self, actuators: SimulatedActuators, step: float) -> None:
        if not self._posed or self._broken is not None:
            actuators.advance(step)
            return
        if self._realtime and step > REALTIME_CATCH_UP:
            self._break(
                f"the physics runs slower than real time ({step:.2f} s of robot time were "
                f"due at once): use a virtual clock, or a shorter robot"
            )
        # Whole physics steps only; the remainder is owed to the next call, so that the body's
        # time stays the controller's whatever the step and the period.
        dt = self._robot.params.timestep
        self._owed += step
        steps = int(self._owed / dt + 1e-9)
        if steps == 0:
            actuators.advance(step)
            return
        self._owed -= steps * dt
        base = self._base_pose()
        failed = None
        with self._physics_lock:
            try:
                actuators.advance(step - steps * dt)
                for _ in range(steps):
                    actuators.advance(dt)
                    side, speed = actuators.joint_side(), actuators.velocities
                    self._physics.command(
                        side[:-1],
                        cable_speeds=speed[:-1],
                        drum_angle=float(side[-1]),
                        drum_speed=float(speed[-1]),
                        base_position=base[0],
                        base_rotation=base[1],
                    )
                    self._physics.step(dt)
                self._physics.check_joint_limits()
            except PhysicsFault as exc:
                failed = str(exc)
            except ScdmError as exc:  # never a worker thread killed by the physics
                failed = f"internal error: {exc}"
        if failed is not None:  # outside the physics lock: a fault takes the controller's
            self._break(failed)

    def _break(self, reason: str) -> None:
        """The physics cannot go on: a fault of the run, whichever thread found it."""
        self._broken = reason
        self._fault(f"physics: {reason}")
        raise ControllerFault(f"physics: {reason}")

    def _log_measured(
        self,
        index: int,
        measured: np.ndarray,
        target: np.ndarray,
        *,
        trajectory: ControllerTrajectory | None = None,
    ) -> None:
        super()._log_measured(index, measured, target, trajectory=trajectory)
        recorder, current = self._recorder, self._current_sample()
        if recorder is None or current is None or not self._posed:
            return
        with self._physics_lock:
            truth = self._physics.state()
        trajectory, sample = current
        if not self._streaming:  # a played run: the sample measured (a stream: the latest)
            sample = min(index, trajectory.n_samples - 1)
        message = {"index": index, "planned_joints": trajectory.joints[sample].tolist()}
        recorder.write("/scdm/ground_truth", self._now(), message | truth.to_json())

    def _clear(self) -> None:
        super()._clear()
        if self._broken is not None:  # a reset starts the physics again, at rest where it was
            with self._physics_lock:
                self._posed = False
            self._broken = None

    def _base_pose(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """A feeder's base frame at the sample being played (a drum's rides on its hinge)."""
        current = self._current_sample()
        if current is None or self._robot.has_drum:
            return None, None
        trajectory, index = current
        return trajectory.base_position[index], trajectory.base_rotation[index]

    def _current_sample(self) -> tuple[ControllerTrajectory, int] | None:
        """The plan's sample the robot is at: the last target played, or the latest streamed."""
        with self._cond:
            trajectory, sent = self._trajectory, self._next_index
            last = self._stream_last if self._streaming else None
        if last is not None:
            return last[0], 0
        if trajectory is None:
            return None
        return trajectory, min(max(sent - 1, 0), trajectory.n_samples - 1)


__all__ = ["PhysicsController"]
