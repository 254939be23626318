"""Simulated actuators and a controller that drives them, in real time or on a virtual clock.

:class:`SimulatedActuators` models the 3N cable drives and the drum: each
follows a reference that moves linearly to its target over the commanded
time, through a first-order lag, with speed and acceleration limits. Faults
can be injected (stuck actuators, dropped updates), measurements can carry
noise, and cables can have slack (backlash between the drive and the joint).
The device emulator drives the same model.

:class:`SimController` plays a trajectory on them: ``realtime=False`` steps a
virtual clock as fast as the machine allows, ``realtime=True`` follows the
wall clock scaled by ``time_scale``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence

import numpy as np

from scdm.errors import Problem
from scdm.hardware.approach import START_TOLERANCE, ApproachCheck
from scdm.hardware.cables import CableGeometry, cable_lengths_to_joint_angles
from scdm.hardware.clock import SteppedClock
from scdm.hardware.controller import ControllerState
from scdm.hardware.errors import ControllerError
from scdm.hardware.streaming import StreamingController
from scdm.hardware.telemetry import actual_joints
from scdm.hardware.trajectory import ActuatorTargets, ControllerTrajectory


class SimulatedActuators:
    """The cable drives and the drum of one robot, vectorised over actuators.

    Positions are cable lengths (mm) for actuators ``0 .. 3N-1`` and the drum
    angle (rad) for actuator ``3N``. Thread-safe: every method takes the lock.

    Args:
        n_segments: N; there are 3N cables and one drum.
        geometry: speed and acceleration limits.
        initial: (3N + 1,) starting positions; a straight chain and drum at 0 if None.
        time_constant: first-order lag between reference and position (s).
        noise: standard deviation of the measured cable lengths (mm).
        drum_noise: standard deviation of the measured drum angle (rad).
        slack: cable slack (mm): the joint-side length follows the drive
            only once the drive has moved this far back the other way.
        stuck: actuators that do not move whatever they are told.
        drop_fraction: fraction of target updates silently lost.
        seed: random seed for noise and dropped updates.
        max_step: the longest integration step (s).
    """

    def __init__(
        self,
        *,
        n_segments: int,
        geometry: CableGeometry,
        initial: np.ndarray | None = None,
        time_constant: float = 0.02,
        noise: float = 0.0,
        drum_noise: float = 0.0,
        slack: float = 0.0,
        stuck: Sequence[int] = (),
        drop_fraction: float = 0.0,
        seed: int | None = None,
        max_step: float = 0.002,
    ) -> None:
        n = 3 * n_segments + 1
        problems = _actuator_problems(n, time_constant, noise, slack, stuck, drop_fraction)
        if problems:
            raise ControllerError(problems)
        self.n_segments = n_segments
        self._max_speed = geometry.actuator_speed_limits(n_segments)
        self._max_accel = geometry.actuator_acceleration_limits(n_segments)
        start = (
            np.append(geometry.straight_lengths(n_segments), 0.0)
            if initial is None
            else np.array(initial, dtype=float)
        )
        if start.shape != (n,):
            raise ControllerError(Problem("initial", f"expected shape ({n},), got {start.shape}"))
        self._x = start.copy()
        self._v = np.zeros(n)
        self._ref = start.copy()
        self._goal = start.copy()
        self._ref_speed = np.zeros(n)
        self._joint_side = start[:-1].copy()
        self._tau = time_constant
        self._noise = np.append(np.full(n - 1, noise), drum_noise)
        self._slack = slack
        self._free = np.ones(n, dtype=bool)
        self._free[list(stuck)] = False
        self._drop = drop_fraction
        self._rng = np.random.default_rng(seed)
        self._max_step = max_step
        self._enabled = True
        self._lock = threading.Lock()
        self.dropped_updates = 0

    def set_targets(self, positions: np.ndarray, duration: float) -> bool:
        """Move to ``positions`` (3N + 1,) over ``duration`` s; False if the update was dropped."""
        with self._lock:
            if self._drop and self._rng.random() < self._drop:
                self.dropped_updates += 1
                return False
            if not self._enabled:
                return False
            goal = np.asarray(positions, dtype=float)
            self._goal = goal.copy()
            speed = np.abs(goal - self._ref) / max(duration, 1e-9)
            self._ref_speed = np.minimum(speed, self._max_speed)
            return True

    def set_limits(self, geometry: CableGeometry) -> None:
        """Take the speed and acceleration limits of ``geometry`` from now on.

        A new trajectory may come from a scene whose ``robot.cables`` give other
        actuator limits; the drives keep where they are, how they move and
        whether they are enabled, so the new limits apply from the pose reached.
        """
        with self._lock:
            self._max_speed = geometry.actuator_speed_limits(self.n_segments)
            self._max_accel = geometry.actuator_acceleration_limits(self.n_segments)
            self._ref_speed = np.minimum(self._ref_speed, self._max_speed)

    @property
    def speed_limits(self) -> np.ndarray:
        """Speed limits now (3N + 1,): mm/s for cables, rad/s for the drum."""
        with self._lock:
            return self._max_speed.copy()

    @property
    def acceleration_limits(self) -> np.ndarray:
        """Acceleration limits now (3N + 1,): mm/s^2 for cables, rad/s^2 for the drum."""
        with self._lock:
            return self._max_accel.copy()

    def hold(self) -> None:
        """Hold where the drives are now (they decelerate within their limits)."""
        with self._lock:
            self._ref = self._x.copy()
            self._goal = self._x.copy()
            self._ref_speed[:] = 0.0

    def emergency_stop(self) -> None:
        """Stop every motor at once and disable the drives until enable()."""
        with self._lock:
            self._enabled = False
            self._v[:] = 0.0
            self._ref = self._x.copy()
            self._goal = self._x.copy()
            self._ref_speed[:] = 0.0

    def enable(self) -> None:
        """Re-enable the drives after emergency_stop(), holding the current position."""
        with self._lock:
            self._enabled = True

    @property
    def enabled(self) -> bool:
        """Whether the drives accept targets and move."""
        with self._lock:
            return self._enabled

    def advance(self, duration: float) -> None:
        """Integrate the drives over ``duration`` s in steps of at most ``max_step``."""
        if duration <= 0:
            return
        steps = max(1, math.ceil(duration / self._max_step))
        with self._lock:
            for _ in range(steps):
                self._step(duration / steps)

    def _step(self, dt: float) -> None:
        gap = self._goal - self._ref
        self._ref = self._ref + np.clip(gap, -self._ref_speed * dt, self._ref_speed * dt)
        if not self._enabled:
            self._v[:] = 0.0
            return
        wanted = np.clip(
            (self._ref - self._x) / max(self._tau, dt), -self._max_speed, self._max_speed
        )
        dv = np.clip(wanted - self._v, -self._max_accel * dt, self._max_accel * dt)
        self._v = np.where(self._free, self._v + dv, 0.0)
        self._x = self._x + self._v * dt
        if self._slack > 0:
            half = 0.5 * self._slack
            self._joint_side = np.clip(self._joint_side, self._x[:-1] - half, self._x[:-1] + half)
        else:
            self._joint_side = self._x[:-1].copy()

    @property
    def positions(self) -> np.ndarray:
        """True drive positions (3N + 1,)."""
        with self._lock:
            return self._x.copy()

    @property
    def goal(self) -> np.ndarray:
        """The positions the drives were last told to reach (3N + 1,)."""
        with self._lock:
            return self._goal.copy()

    @property
    def velocities(self) -> np.ndarray:
        """Drive velocities (3N + 1,): mm/s for cables, rad/s for the drum."""
        with self._lock:
            return self._v.copy()

    @property
    def moving(self) -> bool:
        """Whether any drive is moving (faster than 1e-9 per second)."""
        with self._lock:
            return bool(np.any(np.abs(self._v) > 1e-9))

    def measured(self) -> np.ndarray:
        """What the encoders read: drive positions plus measurement noise (3N + 1,)."""
        with self._lock:
            return self._x + self._noise * self._rng.standard_normal(self._x.shape)

    def joint_side(self) -> np.ndarray:
        """Positions that shape the robot (3N + 1,): cables after slack, then the drum."""
        with self._lock:
            return np.append(self._joint_side, self._x[-1])


def _actuator_problems(
    n: int,
    time_constant: float,
    noise: float,
    slack: float,
    stuck: Sequence[int],
    drop_fraction: float,
) -> list[Problem]:
    problems = []
    if not time_constant >= 0:
        problems.append(Problem("time_constant", f"must be >= 0, got {time_constant!r}"))
    if not noise >= 0:
        problems.append(Problem("noise", f"must be >= 0, got {noise!r}"))
    if not slack >= 0:
        problems.append(Problem("slack", f"must be >= 0, got {slack!r}"))
    if not 0 <= drop_fraction < 1:
        problems.append(Problem("drop_fraction", f"must be in [0, 1), got {drop_fraction!r}"))
    bad = [i for i in stuck if not 0 <= i < n]
    if bad:
        problems.append(Problem("stuck", f"actuators {bad} do not exist (0 .. {n - 1})"))
    return problems


class SimController(StreamingController):
    """A controller driving :class:`SimulatedActuators`.

    The actuators start at the trajectory's first sample (unless ``initial``
    is given), so the approach move is one control period. A later trajectory
    of as many links continues from where the drives are, with its own
    actuator limits (its scene's ``robot.cables``).

    Args:
        realtime: follow the wall clock (True) or step a virtual clock as fast
            as possible (False).
        time_scale: with ``realtime``, simulated seconds per wall-clock second.
        clock: a :class:`~scdm.hardware.clock.SteppedClock` to pace the periods
            on instead (not with ``realtime``): each wait lasts until the clock's
            driver moves it past the deadline, so a loop streaming to this
            controller runs exactly the periods its driver asks for.
        initial: starting actuator positions (3N + 1,), or None.
        time_constant, noise, drum_noise, slack, stuck, drop_fraction, seed:
            passed to :class:`SimulatedActuators`.
        max_following_error, max_drum_following_error, telemetry_every,
            start_tolerance, approach_check: as for :class:`StreamingController`.
    """

    def __init__(
        self,
        *,
        realtime: bool = False,
        time_scale: float = 1.0,
        clock: SteppedClock | None = None,
        initial: np.ndarray | None = None,
        time_constant: float = 0.02,
        noise: float = 0.0,
        drum_noise: float = 0.0,
        slack: float = 0.0,
        stuck: Sequence[int] = (),
        drop_fraction: float = 0.0,
        seed: int | None = None,
        max_following_error: float = 5.0,
        max_drum_following_error: float = 0.05,
        telemetry_every: int = 1,
        start_tolerance: float = START_TOLERANCE,
        approach_check: ApproachCheck | None = None,
    ) -> None:
        if not time_scale > 0:
            raise ControllerError(Problem("time_scale", f"must be positive, got {time_scale!r}"))
        if clock is not None and realtime:
            raise ControllerError(Problem("clock", "a stepped clock is virtual: not with realtime"))
        super().__init__(
            max_following_error=max_following_error,
            max_drum_following_error=max_drum_following_error,
            telemetry_every=telemetry_every,
            start_tolerance=start_tolerance,
            approach_check=approach_check,
        )
        self._realtime = realtime
        self._time_scale = time_scale
        self._clock = clock
        self._initial = initial
        self._options = {
            "time_constant": time_constant,
            "noise": noise,
            "drum_noise": drum_noise,
            "slack": slack,
            "stuck": tuple(stuck),
            "drop_fraction": drop_fraction,
            "seed": seed,
        }
        self._actuators: SimulatedActuators | None = None
        self._sim_time = 0.0
        self._wall_origin = time.monotonic()
        self._sim_origin = 0.0
        self._clock_lock = threading.Lock()

    @property
    def actuators(self) -> SimulatedActuators | None:
        """The simulated drives (None before a trajectory is loaded)."""
        return self._actuators

    def actual_shape(self) -> np.ndarray | None:
        """The robot's true joint points (N + 1, 3) now, after slack; None before a load."""
        with self._cond:
            trajectory, actuators, sent = self._trajectory, self._actuators, self._next_index
        if trajectory is None or actuators is None:
            return None
        index = min(max(sent - 1, 0), trajectory.n_samples - 1)
        side = actuators.joint_side()
        angles = cable_lengths_to_joint_angles(
            side[None, :-1],
            geometry=trajectory.cables,
            initial=trajectory.joint_angles[index][None],  # the drives are near their target
        )
        return actual_joints(
            trajectory, index=np.array([index]), joint_angles=angles, drum_angle=side[-1:]
        )[0]

    # -- hooks -----------------------------------------------------------------------------

    def _open(self) -> tuple[ControllerState, str | None]:
        return "idle", None

    def _shutdown(self) -> None:
        return None

    def _prepare(self, trajectory: ControllerTrajectory, targets: ActuatorTargets) -> None:
        n = trajectory.n_links
        current = self._actuators
        if current is not None and current.n_segments == n:
            # The same drives, still where the last run left them; but this trajectory's
            # scene may give them other limits (robot.cables), which they must follow.
            current.set_limits(trajectory.cables)
            return
        initial = targets.positions[0] if self._initial is None else self._initial
        self._actuators = SimulatedActuators(
            n_segments=n, geometry=trajectory.cables, initial=initial, **self._options
        )

    def _require_actuators(self) -> SimulatedActuators:
        if self._actuators is None:
            raise ControllerError(Problem("controller", "load a trajectory first"))
        return self._actuators

    def _measure(self) -> np.ndarray:
        actuators = self._require_actuators()
        self._keepalive()  # the drives as they are now, in real time
        return actuators.measured()

    def _send(self, index: int, positions: np.ndarray, duration: float) -> str | None:
        actuators = self._require_actuators()
        if not actuators.enabled:
            return "drives disabled by an emergency stop"
        actuators.set_targets(positions, duration)
        return None

    def _hold(self) -> None:
        if self._actuators is not None:
            self._actuators.hold()

    def _release(self) -> None:
        return None

    def _halt(self) -> None:
        if self._actuators is not None:
            self._actuators.emergency_stop()

    def _clear(self) -> None:
        if self._actuators is not None:
            self._actuators.enable()

    def _now(self) -> float:
        # In real time the clock is the wall clock's, also while the host works: a period
        # whose work runs past its deadline is then late on this clock too (an overrun).
        if self._realtime:
            return self._sim_origin + (time.monotonic() - self._wall_origin) * self._time_scale
        if self._clock is not None:
            return max(self._clock.now(), self._sim_time)
        with self._clock_lock:
            return self._sim_time

    def _wait_until(self, deadline: float) -> None:
        if self._clock is not None:
            self._clock.wait_until(deadline)
        if self._realtime:
            while True:
                pause = min(0.01, (deadline - self._now()) / self._time_scale)
                if pause <= 0:
                    break
                time.sleep(pause)
                self._keepalive()
        self._advance_to(deadline)

    def _unpaced(self) -> None:
        if self._clock is not None:
            self._clock.leave()

    def _keepalive(self) -> None:
        if self._realtime:
            self._advance_to(self._now())

    def _advance_to(self, when: float) -> None:
        with self._clock_lock:
            step = when - self._sim_time
            if step <= 0:
                return
            self._sim_time = when
        if self._actuators is not None:
            self._advance_drives(self._actuators, step)

    def _advance_drives(self, actuators: SimulatedActuators, step: float) -> None:
        """Move the drives ``step`` seconds on (a subclass moves what they drive with them)."""
        actuators.advance(step)
