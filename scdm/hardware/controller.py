"""Controller interface: what a planned motion looks like to the actuators, and how it is played.

A :class:`ControllerTrajectory` is the plan sampled at the control period
(joint angles, drum angle, planned joint points and the base frame for forward
kinematics). :func:`trajectory_targets` turns it into actuator targets (3N
cable lengths and the drum angle per sample) and :func:`check_trajectory`
lists every joint, speed or acceleration limit it breaks, so a controller can
refuse it before anything moves.

:class:`Controller` is the interface every controller offers (connect, load,
start, pause, resume, stop, emergency stop, reset, status, telemetry).
:class:`StreamingController` implements the playback for both the simulated
and the serial controller: an approach move to the first sample (from rest to rest,
within half the speed and acceleration limits), then one
target per control period, each acknowledged or recorded as not delivered,
with the measured actuator positions checked against their targets. Faults
are states with a reason, never silent.
"""

from __future__ import annotations

import abc
import dataclasses
import math
import threading
import time
from collections.abc import Callable
from typing import Literal

import numpy as np

from scdm.errors import Problem, ScdmError
from scdm.hardware.approach import START_TOLERANCE, ApproachCheck, checked_approach
from scdm.hardware.cables import (
    CableGeometry,
    LimitViolation,
    actuator_name,
    cable_lengths_to_joint_angles,
    check_actuator_limits,
    check_joint_limits,
    joint_angles_to_cable_lengths,
)
from scdm.hardware.timing import PeriodMeter, PeriodStats
from scdm.model.kinematics import axis_angle_matrix, forward_kinematics

ControllerState = Literal[
    "disconnected",
    "idle",
    "running",
    "paused",
    "finished",
    "stopped",
    "estop_pending",
    "estopped",
    "estop_unconfirmed",
    "fault",
]
"""Controller states. The e-stop states and ``fault`` are latched until :meth:`Controller.reset`.

An e-stop is ``estop_pending`` from the request until the device acknowledges
it (``estopped``: the device confirmed it) or the confirmation time passes
without an acknowledgement (``estop_unconfirmed``: "e-stop not confirmed"; the
host keeps repeating it and stays otherwise silent so that the device's
watchdog stops the motors if the e-stop never arrives).
"""

ESTOP_STATES: frozenset[str] = frozenset({"estop_pending", "estopped", "estop_unconfirmed"})
_PLAYING: frozenset[str] = frozenset({"running", "paused"})
_STARTABLE: frozenset[str] = frozenset({"idle", "finished", "stopped"})
_LATCHED: frozenset[str] = ESTOP_STATES | {"fault", "disconnected"}
_CONNECTED: frozenset[str] = ESTOP_STATES | _PLAYING | _STARTABLE | {"fault"}


class ControllerError(ScdmError):
    """A request the controller refuses (bad trajectory, wrong state, incompatible device)."""


class ApproachRefused(ControllerError):
    """A run refused before anything moved: the robot is beyond the start tolerance of the
    plan's first sample, or the approach there fails the controller's approach check."""


class ControllerFault(ScdmError):
    """Raised inside a controller when the hardware or link fails; becomes the fault state."""


@dataclasses.dataclass(frozen=True)
class ControllerTrajectory:
    """A planned motion sampled at the control period, as a controller needs it.

    Attributes:
        t: (T,) sample times (s), ``t[k] = t[0] + k * period``.
        joint_angles: (T, N, 2) joint angles (alpha, beta), radians, tail first.
        drum_angle: (T,) drum rotation (rad).
        joints: (T, N + 1, 3) planned joint points (mm), tail first.
        period: control period (s).
        link_length: L (mm).
        base_position: (T, 3) or (3,) tail joint position for forward kinematics.
        base_rotation: (T, 3, 3) or (3, 3) tail frame T_1 (columns x, y, z).
        cables: cable geometry and actuator limits.
        drum_center: (3,) drum centre, or None. With the axis, it lets the
            measured drum angle move the base frame (the tail turns with the
            drum), so drum tracking errors show in the joint points.
        drum_axis: (3,) unit drum axis, or None.
    """

    t: np.ndarray
    joint_angles: np.ndarray
    drum_angle: np.ndarray
    joints: np.ndarray
    period: float
    link_length: float
    base_position: np.ndarray
    base_rotation: np.ndarray
    cables: CableGeometry = CableGeometry()
    drum_center: np.ndarray | None = None
    drum_axis: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        n_samples = t.shape[0] if t.ndim == 1 else 0
        fields = {
            "t": t,
            "joint_angles": np.asarray(self.joint_angles, dtype=float),
            "drum_angle": np.asarray(self.drum_angle, dtype=float),
            "joints": np.asarray(self.joints, dtype=float),
            "base_position": np.array(
                np.broadcast_to(self.base_position, (n_samples, 3)), dtype=float
            )
            if np.shape(self.base_position) in ((3,), (n_samples, 3))
            else np.asarray(self.base_position, dtype=float),
            "base_rotation": np.array(
                np.broadcast_to(self.base_rotation, (n_samples, 3, 3)), dtype=float
            )
            if np.shape(self.base_rotation) in ((3, 3), (n_samples, 3, 3))
            else np.asarray(self.base_rotation, dtype=float),
        }
        if self.drum_center is not None:
            fields["drum_center"] = np.asarray(self.drum_center, dtype=float)
        if self.drum_axis is not None:
            axis = np.asarray(self.drum_axis, dtype=float)
            fields["drum_axis"] = axis / np.linalg.norm(axis)
        for name, value in fields.items():
            object.__setattr__(self, name, value)
        problems = _trajectory_problems(self)
        if problems:
            raise ControllerError(problems)

    @property
    def n_samples(self) -> int:
        """T, the number of control samples."""
        return int(self.t.shape[0])

    @property
    def n_links(self) -> int:
        """N, the number of links (and joints)."""
        return int(self.joint_angles.shape[1])

    @property
    def n_cables(self) -> int:
        """3N cable actuators (the drum comes on top)."""
        return 3 * self.n_links


def trajectory_from_angles(
    joint_angles: np.ndarray,
    *,
    period: float,
    link_length: float,
    base_position: np.ndarray,
    base_rotation: np.ndarray,
    drum_angle: np.ndarray | None = None,
    start_time: float = 0.0,
    cables: CableGeometry | None = None,
    drum_center: np.ndarray | None = None,
    drum_axis: np.ndarray | None = None,
) -> ControllerTrajectory:
    """A trajectory from joint angles (T, N, 2), with planned joints by forward kinematics.

    The base frame may be fixed ((3,), (3, 3)) or per sample ((T, 3), (T, 3, 3));
    the drum angle defaults to zero throughout.
    """
    angles = np.asarray(joint_angles, dtype=float)
    t_count = angles.shape[0]
    joints = forward_kinematics(
        angles,
        base_position=np.asarray(base_position, dtype=float),
        base_rotation=np.asarray(base_rotation, dtype=float),
        link_length=link_length,
    )
    return ControllerTrajectory(
        t=start_time + period * np.arange(t_count),
        joint_angles=angles,
        drum_angle=np.zeros(t_count) if drum_angle is None else drum_angle,
        joints=joints,
        period=period,
        link_length=link_length,
        base_position=base_position,
        base_rotation=base_rotation,
        cables=CableGeometry() if cables is None else cables,
        drum_center=drum_center,
        drum_axis=drum_axis,
    )


def _trajectory_problems(traj: ControllerTrajectory) -> list[Problem]:
    where = "trajectory"
    t_count = traj.t.shape[0] if traj.t.ndim == 1 else -1
    if t_count < 1:
        return [Problem(f"{where}.t", f"expected a non-empty (T,) array, got {traj.t.shape}")]
    n = traj.joint_angles.shape[1] if traj.joint_angles.ndim == 3 else -1
    expected = {
        "joint_angles": (t_count, n, 2),
        "drum_angle": (t_count,),
        "joints": (t_count, n + 1, 3),
        "base_position": (t_count, 3),
        "base_rotation": (t_count, 3, 3),
    }
    problems = [
        Problem(f"{where}.{name}", f"expected shape {shape}, got {getattr(traj, name).shape}")
        for name, shape in expected.items()
        if n < 1 or getattr(traj, name).shape != shape
    ]
    for name in ("drum_center", "drum_axis"):
        value = getattr(traj, name)
        if value is not None and value.shape != (3,):
            problems.append(Problem(f"{where}.{name}", f"expected shape (3,), got {value.shape}"))
    if (traj.drum_center is None) != (traj.drum_axis is None):
        problems.append(Problem(where, "give both drum_center and drum_axis, or neither"))
    if not traj.period > 0:
        problems.append(Problem(f"{where}.period", f"must be positive, got {traj.period!r}"))
    elif t_count > 1 and not np.allclose(np.diff(traj.t), traj.period, rtol=1e-6, atol=1e-9):
        problems.append(Problem(f"{where}.t", f"samples are not {traj.period} s apart"))
    if not traj.link_length > 0:
        problems.append(Problem(f"{where}.link_length", "must be positive"))
    for name in ("t", "joint_angles", "drum_angle", "joints"):
        if not np.all(np.isfinite(getattr(traj, name))):
            problems.append(Problem(f"{where}.{name}", "contains NaN or infinite values"))
    return problems


@dataclasses.dataclass(frozen=True)
class ActuatorTargets:
    """Actuator positions per control sample.

    Attributes:
        t: (T,) sample times (s).
        positions: (T, 3N + 1) cable lengths (mm), then the drum angle (rad).
        period: control period (s).
    """

    t: np.ndarray
    positions: np.ndarray
    period: float

    @property
    def cable_lengths(self) -> np.ndarray:
        """(T, 3N) cable lengths (mm)."""
        return self.positions[:, :-1]

    @property
    def drum_angle(self) -> np.ndarray:
        """(T,) drum angles (rad)."""
        return self.positions[:, -1]


def trajectory_targets(trajectory: ControllerTrajectory) -> ActuatorTargets:
    """Cable lengths and drum angle for every sample of ``trajectory``."""
    lengths = joint_angles_to_cable_lengths(trajectory.joint_angles, geometry=trajectory.cables)
    positions = np.column_stack([lengths, trajectory.drum_angle])
    return ActuatorTargets(t=trajectory.t, positions=positions, period=trajectory.period)


def check_trajectory(
    trajectory: ControllerTrajectory, *, targets: ActuatorTargets | None = None
) -> list[LimitViolation]:
    """Every joint, actuator speed and actuator acceleration limit ``trajectory`` breaks."""
    targets = trajectory_targets(trajectory) if targets is None else targets
    geometry, period, t0 = trajectory.cables, trajectory.period, float(trajectory.t[0])
    found = check_joint_limits(
        trajectory.joint_angles, geometry=geometry, period=period, start_time=t0
    )
    found += check_actuator_limits(
        targets.cable_lengths,
        targets.drum_angle,
        period=period,
        geometry=geometry,
        start_time=t0,
    )
    return found


def actual_joints(
    trajectory: ControllerTrajectory,
    *,
    index: np.ndarray,
    joint_angles: np.ndarray,
    drum_angle: np.ndarray,
) -> np.ndarray:
    """Joint points (K, N + 1, 3) of measured joint angles (K, N, 2) at samples ``index`` (K,).

    The base frame is the planned one at each sample, turned about the drum
    axis by the drum's deviation from plan when the trajectory has a drum.
    """
    index = np.asarray(index, dtype=int)
    position = trajectory.base_position[index]
    rotation = trajectory.base_rotation[index]
    if trajectory.drum_center is not None and trajectory.drum_axis is not None:
        turn = axis_angle_matrix(trajectory.drum_axis, drum_angle - trajectory.drum_angle[index])
        center = trajectory.drum_center
        position = center + np.einsum("kij,kj->ki", turn, position - center)
        rotation = turn @ rotation
    return forward_kinematics(
        joint_angles,
        base_position=position,
        base_rotation=rotation,
        link_length=trajectory.link_length,
    )


@dataclasses.dataclass(frozen=True)
class Telemetry:
    """One measurement turned into the robot's actual shape and its error against the plan.

    Attributes:
        index: the trajectory sample the robot should be at.
        time: that sample's time (s).
        cable_lengths: (3N,) measured cable lengths (mm).
        drum_angle: measured drum angle (rad).
        joint_angles: (N, 2) joint angles from the measured lengths (rad).
        joints: (N + 1, 3) actual joint points by forward kinematics (mm).
        planned_joints: (N + 1, 3) planned joint points at that sample (mm).
        joint_errors: (N + 1,) distance of each actual joint from plan (mm).
    """

    index: int
    time: float
    cable_lengths: np.ndarray
    drum_angle: float
    joint_angles: np.ndarray
    joints: np.ndarray
    planned_joints: np.ndarray
    joint_errors: np.ndarray

    @property
    def tracking_error(self) -> float:
        """Largest joint error (mm)."""
        return float(np.max(self.joint_errors))

    @property
    def tip_error(self) -> float:
        """Error of the head joint (mm)."""
        return float(self.joint_errors[-1])


def telemetry_from_measurements(
    trajectory: ControllerTrajectory,
    *,
    index: np.ndarray,
    positions: np.ndarray,
    initial: np.ndarray | None = None,
) -> list[Telemetry]:
    """Telemetry for measured actuator positions (K, 3N + 1) at samples ``index`` (K,), batched.

    Measured cables need not be consistent (slack, drives lagging unevenly, a
    stuck drive): each joint gets the least-squares bend, and its misfit shows
    in the tracking error rather than ending the run (the following-error
    check against the targets is what faults a run).

    The cable model starts each joint from a warm start, ``initial`` (K, N, 2)
    if given (e.g. the commanded angles), else the planned angles at ``index``:
    a robot that tracks its plan is then a Gauss-Newton step or two from it, and
    the result does not depend on the start (only the time it takes).
    """
    index = np.asarray(index, dtype=int)
    positions = np.asarray(positions, dtype=float)
    warm = trajectory.joint_angles[index] if initial is None else initial
    angles = cable_lengths_to_joint_angles(
        positions[:, :-1], geometry=trajectory.cables, max_residual=math.inf, initial=warm
    )
    joints = actual_joints(
        trajectory, index=index, joint_angles=angles, drum_angle=positions[:, -1]
    )
    planned = trajectory.joints[index]
    errors = np.linalg.norm(joints - planned, axis=-1)
    return [
        Telemetry(
            index=int(k),
            time=float(trajectory.t[k]),
            cable_lengths=positions[i, :-1],
            drum_angle=float(positions[i, -1]),
            joint_angles=angles[i],
            joints=joints[i],
            planned_joints=planned[i],
            joint_errors=errors[i],
        )
        for i, k in enumerate(index)
    ]


@dataclasses.dataclass(frozen=True)
class TrackingSummary:
    """Tracking error over the measurements of one run.

    Attributes:
        samples: number of measurements.
        max_error: the largest joint error seen (mm).
        mean_error: mean over measurements of the largest joint error (mm).
        max_tip_error: the largest head error (mm).
        final_tip_error: head error at the last measurement (mm).
        worst_time: trajectory time of the largest error (s).
        worst_joint: joint of the largest error.
    """

    samples: int
    max_error: float
    mean_error: float
    max_tip_error: float
    final_tip_error: float
    worst_time: float
    worst_joint: int


def summarise_tracking(telemetry: list[Telemetry]) -> TrackingSummary | None:
    """Summary of a run's telemetry, None if there is none."""
    if not telemetry:
        return None
    errors = np.stack([item.joint_errors for item in telemetry])
    worst_sample, worst_joint = np.unravel_index(int(np.argmax(errors)), errors.shape)
    return TrackingSummary(
        samples=len(telemetry),
        max_error=float(errors.max()),
        mean_error=float(errors.max(axis=1).mean()),
        max_tip_error=float(errors[:, -1].max()),
        final_tip_error=float(errors[-1, -1]),
        worst_time=telemetry[int(worst_sample)].time,
        worst_joint=int(worst_joint),
    )


@dataclasses.dataclass(frozen=True)
class ControllerStatus:
    """Where a controller is and what happened to every target.

    Targets: ``targets_acked + len(not_delivered) + not_sent == n_targets``
    once a run has ended, so nothing is lost silently.

    Attributes:
        state: the controller state.
        reason: why it is in a fault, e-stop or stopped state (else None).
        n_targets: targets in the loaded trajectory (0 if none).
        next_index: the next target to send.
        targets_acked: targets the actuators accepted.
        not_delivered: targets that were tried and not accepted (indices).
        not_sent: targets never tried because the run ended early.
        frames_sent: frames written (every retry counts).
        frames_acked: frames answered with an acceptance.
        retries: frames written again after a timeout or a garbled exchange.
        estop_confirmed_in: seconds from the last e-stop request to the
            device's acknowledgement; None if there was none or it is not
            (yet) confirmed.
        overruns: control periods of this run whose work ended after the next
            target was due (that target went out late; see
            :mod:`scdm.hardware.timing`).
        worst_late: the most a target of this run went out late (s).
    """

    state: ControllerState
    reason: str | None
    n_targets: int
    next_index: int
    targets_acked: int
    not_delivered: tuple[int, ...]
    not_sent: int
    frames_sent: int
    frames_acked: int
    retries: int
    estop_confirmed_in: float | None = None
    overruns: int = 0
    worst_late: float = 0.0


class Controller(abc.ABC):
    """What every controller offers. Use as a context manager to close it reliably."""

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the link to the actuators; the state becomes ``idle`` (or a latched stop)."""

    @abc.abstractmethod
    def load(self, trajectory: ControllerTrajectory) -> None:
        """Check ``trajectory`` against every limit and the device, and keep it for start().

        Raises:
            ControllerError: a limit is broken, the device does not fit, or
                the controller is not idle.
        """

    @abc.abstractmethod
    def start(self) -> None:
        """Stream the loaded trajectory at its control period (returns at once)."""

    @abc.abstractmethod
    def pause(self) -> None:
        """Hold position; resume() carries on from the next target."""

    @abc.abstractmethod
    def resume(self) -> None:
        """Carry on after pause()."""

    @abc.abstractmethod
    def stop(self) -> None:
        """End the run with a controlled hold; later targets are not sent."""

    @abc.abstractmethod
    def emergency_stop(self, reason: str = "emergency stop requested") -> None:
        """Stop all motors at once; latched until reset(). Returns at once.

        The state is ``estop_pending`` until the device confirms
        (``estopped``) or the confirmation time passes (``estop_unconfirmed``).
        """

    @abc.abstractmethod
    def reset(self) -> None:
        """Clear a latched e-stop or fault; the state becomes ``idle``."""

    @abc.abstractmethod
    def status(self) -> ControllerStatus:
        """The current state and target accounting."""

    @abc.abstractmethod
    def telemetry(self) -> Telemetry | None:
        """The latest measurement as actual shape and tracking error (None before any)."""

    @abc.abstractmethod
    def tracking(self) -> TrackingSummary | None:
        """Tracking error over the run's measurements so far."""

    def period_stats(self) -> PeriodStats | None:
        """Host work per control period and overruns of the current run (None: not measured)."""
        return None

    @abc.abstractmethod
    def wait(self, timeout: float | None = None) -> ControllerStatus:
        """Block until the run ends (finished, stopped, e-stopped or fault) or ``timeout``."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop any run with a hold and release the link."""

    def run(
        self, trajectory: ControllerTrajectory, *, timeout: float | None = None
    ) -> ControllerStatus:
        """Load, start and wait for ``trajectory``."""
        self.load(trajectory)
        self.start()
        return self.wait(timeout)

    def __enter__(self) -> Controller:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StreamingController(Controller):
    """Playback shared by the simulated and serial controllers.

    Subclasses provide the device actions (``_open``, ``_send``, ``_measure``,
    ``_hold``, ``_release``, ``_halt``, ``_clear``, ``_shutdown``) and the clock
    (``_now``, ``_wait_until``, ``_keepalive``). A worker thread lives from
    connect() to close(): it streams while a run is on and keeps the link
    alive otherwise. User commands act on the device at once from the
    caller's thread.

    Args:
        max_following_error: fault when a measured cable is farther than this
            from the target it should have reached (mm): a stuck actuator or
            lost updates.
        max_drum_following_error: the same for the drum (rad).
        telemetry_every: measure every this many targets (the last is always measured).
        keepalive_interval: how often the idle worker calls ``_keepalive`` (s).
        start_tolerance: refuse a run whose robot is farther than this from the plan's
            first sample (mm; the largest joint distance between the measured body
            and the planned one): :data:`~scdm.hardware.approach.START_TOLERANCE`
            by default, ``math.inf`` for no bound.
        approach_check: checks the approach's bodies before anything moves (joint
            points (K, N + 1, 3), measured first) and says why it must not move, or
            None: the caller who knows the scene gives it (its obstacles). None
            checks nothing.
    """

    def __init__(
        self,
        *,
        max_following_error: float = 5.0,
        max_drum_following_error: float = 0.05,
        telemetry_every: int = 1,
        keepalive_interval: float = 0.05,
        start_tolerance: float = START_TOLERANCE,
        approach_check: ApproachCheck | None = None,
    ) -> None:
        if telemetry_every < 1:
            raise ControllerError(Problem("telemetry_every", "must be at least 1"))
        if not start_tolerance > 0:  # NaN too; math.inf is no bound
            raise ControllerError(
                Problem("start_tolerance", f"must be a positive distance, got {start_tolerance!r}")
            )
        self._start_tolerance = float(start_tolerance)
        self._approach_check = approach_check
        self._approach_refusal: str | None = None
        self._max_following = max_following_error
        self._max_drum_following = max_drum_following_error
        self._telemetry_every = telemetry_every
        self._keepalive_interval = keepalive_interval
        self._cond = threading.Condition(threading.RLock())
        self._state: ControllerState = "disconnected"
        self._reason: str | None = None
        self._trajectory: ControllerTrajectory | None = None
        self._targets: ActuatorTargets | None = None
        self._play_requested = False
        self._closing = False
        self._worker: threading.Thread | None = None
        self._estop_requested: float | None = None
        self._estop_confirmed_in: float | None = None
        self._estop_reason = ""
        self._streaming = False
        self._stream_last: tuple[ControllerTrajectory, np.ndarray] | None = None
        self._stream_deadline = 0.0
        self._meter = PeriodMeter()
        self._reset_run()

    # -- hooks -----------------------------------------------------------------------------

    @abc.abstractmethod
    def _open(self) -> tuple[ControllerState, str | None]:
        """Open the device; return the state it is found in (idle or a latched stop)."""

    @abc.abstractmethod
    def _shutdown(self) -> None:
        """Release the device."""

    def _prepare(self, trajectory: ControllerTrajectory, targets: ActuatorTargets) -> None:
        """Check the device fits ``trajectory`` (raise ControllerError) and get ready for it."""

    @abc.abstractmethod
    def _measure(self) -> np.ndarray:
        """Measured actuator positions (3N + 1,): cable lengths (mm) and drum angle (rad)."""

    @abc.abstractmethod
    def _send(self, index: int, positions: np.ndarray, duration: float) -> str | None:
        """Send one target; None if accepted, else why it was refused."""

    @abc.abstractmethod
    def _hold(self) -> None:
        """Make the actuators hold position (pause or controlled stop)."""

    @abc.abstractmethod
    def _release(self) -> None:
        """Let the actuators accept targets again after _hold."""

    @abc.abstractmethod
    def _halt(self) -> None:
        """Stop the motors at once and latch the stop (returns once the device confirmed it)."""

    def _request_halt(self, requested: float) -> None:
        """Start the e-stop of a request at ``requested`` (time.monotonic()).

        This default halts at once from the caller's thread, which suits
        actuators that answer in no time; a link with latency overrides it to
        return at once and confirm later (:meth:`_estop_outcome`).
        """
        try:
            self._halt()
        except ControllerFault as exc:
            self._estop_outcome(requested, confirmed=None, why=str(exc))
        else:
            self._estop_outcome(requested, confirmed=time.monotonic())

    def _estop_outcome(
        self, requested: float, *, confirmed: float | None, why: str | None = None
    ) -> None:
        """Record what the device confirmed of the e-stop requested at ``requested``."""
        with self._cond:
            if self._estop_requested != requested or self._state not in ESTOP_STATES:
                return  # a later request or a reset superseded this one
            if confirmed is not None:
                late = self._state == "estop_unconfirmed"
                self._state, self._reason = "estopped", self._estop_reason
                self._estop_confirmed_in = confirmed - requested
                if late:
                    self._reason += f" (confirmed late, {1e3 * (confirmed - requested):.0f} ms)"
            else:
                self._state = "estop_unconfirmed"
                self._reason = f"E-STOP NOT CONFIRMED by the device ({why}); {self._estop_reason}"
            self._cond.notify_all()

    def _cancel_halt(self) -> None:
        """Stop any e-stop still being repeated (before a reset or close)."""

    @abc.abstractmethod
    def _clear(self) -> None:
        """Clear a latched stop on the device."""

    @abc.abstractmethod
    def _now(self) -> float:
        """The controller clock (s)."""

    @abc.abstractmethod
    def _wait_until(self, deadline: float) -> None:
        """Wait until the clock reaches ``deadline``, keeping the link alive."""

    def _keepalive(self) -> None:
        """Called periodically while idle (heartbeats, physics)."""

    def _frame_counts(self) -> tuple[int, int, int]:
        """(frames sent, frames acked, retries) so far."""
        return self._targets_sent, self._targets_acked, 0

    # -- user commands ---------------------------------------------------------------------

    def connect(self) -> None:
        """Open the device and start the worker thread."""
        with self._cond:
            if self._state != "disconnected":
                raise ControllerError(Problem("controller", f"already connected ({self._state})"))
            try:
                state, reason = self._open()
            except ControllerFault as exc:
                raise ControllerError(Problem("controller", f"cannot connect: {exc}")) from exc
            self._state, self._reason = state, reason
            self._closing = False
            self._worker = threading.Thread(target=self._worker_main, daemon=True)
            self._worker.start()

    def load(self, trajectory: ControllerTrajectory) -> None:
        """Check every limit and the device, and keep the trajectory for start()."""
        with self._cond:
            self._require(_STARTABLE, "load a trajectory")
            self._streaming = False
            targets = trajectory_targets(trajectory)
            violations = check_trajectory(trajectory, targets=targets)
            if violations:
                raise ControllerError([Problem("trajectory", f"refused: {v}") for v in violations])
            self._prepare(trajectory, targets)
            self._trajectory, self._targets = trajectory, targets
            self._reset_run()

    def start(self) -> None:
        """Begin streaming the loaded trajectory."""
        with self._cond:
            self._require(_STARTABLE, "start")
            if self._trajectory is None:
                raise ControllerError(Problem("controller", "load a trajectory before start()"))
            self._reset_run()
            self._state, self._reason = "running", None
            self._play_requested = True
            self._cond.notify_all()

    def pause(self) -> None:
        """Hold position until resume()."""
        with self._cond:
            self._require(frozenset({"running"}), "pause")
            self._state = "paused"
        self._device_action(self._hold)

    def resume(self) -> None:
        """Carry on streaming after pause()."""
        with self._cond:
            self._require(frozenset({"paused"}), "resume")
        self._device_action(self._release)
        with self._cond:
            if self._state == "paused":
                self._state = "running"
                self._cond.notify_all()

    def stop(self) -> None:
        """End the run with a hold."""
        with self._cond:
            if self._state not in _PLAYING:
                return
            self._state, self._reason = "stopped", "stopped by request"
            self._cond.notify_all()
        self._device_action(self._hold)

    def emergency_stop(self, reason: str = "emergency stop requested") -> None:
        """Stop the motors at once; latched until reset(). Returns without waiting for the device.

        The state is ``estop_pending`` until the device acknowledges the stop
        (``estopped``) or does not in time (``estop_unconfirmed``); no target
        is sent in any of them.
        """
        with self._cond:
            if self._state == "disconnected":
                raise ControllerError(Problem("controller", "not connected"))
            if self._state == "fault" and self._reason:
                reason = f"{reason} (after a fault: {self._reason})"
            requested = time.monotonic()
            self._state, self._reason = "estop_pending", reason
            self._estop_requested, self._estop_confirmed_in = requested, None
            self._estop_reason = reason
            self._cond.notify_all()
        self._request_halt(requested)

    def reset(self) -> None:
        """Clear a latched stop or fault on the device and here."""
        with self._cond:
            self._require(ESTOP_STATES | {"fault", "stopped", "finished", "idle"}, "reset")
        self._cancel_halt()
        try:
            self._clear()
        except ControllerFault as exc:
            self._fault(f"reset failed: {exc}")
            raise ControllerError(Problem("controller", f"reset failed: {exc}")) from exc
        with self._cond:
            self._state, self._reason = "idle", None
            self._estop_requested = None

    def status(self) -> ControllerStatus:
        """The current state and target accounting."""
        with self._cond:
            n_targets = 0 if self._targets is None else self._targets.positions.shape[0]
            if self._streaming:
                n_targets = self._next_index  # a streamed run has as many as were sent
            frames_sent, frames_acked, retries = self._frame_counts()
            return ControllerStatus(
                state=self._state,
                reason=self._reason,
                n_targets=n_targets,
                next_index=self._next_index,
                targets_acked=self._targets_acked,
                not_delivered=tuple(self._not_delivered),
                not_sent=self._not_sent,
                frames_sent=frames_sent,
                frames_acked=frames_acked,
                retries=retries,
                estop_confirmed_in=self._estop_confirmed_in,
                overruns=self._meter.overruns,
                worst_late=self._meter.worst_late,
            )

    def telemetry(self) -> Telemetry | None:
        """The latest measurement as shape and tracking error (None before the first).

        The measurement is taken in the control loop; turning it into joint
        angles and points (the inverse cable model) happens here, on the
        caller's thread and only when asked, so that it never delays a target.
        """
        with self._cond:
            if self._streaming:
                if self._stream_measured is None:
                    return None
                trajectory, positions = self._stream_measured
                index = 0
            elif self._trajectory is None or not self._records:
                return None
            else:
                index, positions = self._records[-1]
                trajectory = self._trajectory
            cached = self._telemetry_cache
        if cached is not None and cached[0] is positions:
            return cached[1]  # asked again before the next measurement
        telemetry = telemetry_from_measurements(
            trajectory, index=np.array([index]), positions=positions[None]
        )[0]
        with self._cond:
            self._telemetry_cache = (positions, telemetry)
        return telemetry

    def telemetry_history(self) -> list[Telemetry]:
        """Every measurement of the current played run, batched through the cable model.

        A streamed run keeps only its latest measurement (:meth:`telemetry`).
        """
        with self._cond:
            if self._streaming or self._trajectory is None or not self._records:
                return []
            index = np.array([k for k, _ in self._records])
            positions = np.stack([p for _, p in self._records])
            trajectory = self._trajectory
        return telemetry_from_measurements(trajectory, index=index, positions=positions)

    def period_stats(self) -> PeriodStats | None:
        """Host work per control period and overruns of the current run (None before one)."""
        return self._meter.stats()

    def tracking(self) -> TrackingSummary | None:
        """Tracking error over the current run's measurements."""
        return summarise_tracking(self.telemetry_history())

    def measured_positions(self) -> np.ndarray | None:
        """The actuators' positions now: 3N cable lengths (mm), then the drum angle (rad).

        Where the robot is, whatever it last did (another program may have
        moved it): :func:`scdm.hardware.locate.locate_head` turns it into a
        head length. None when the device has no pose yet (a simulator before
        its first trajectory).

        Raises:
            ControllerError: not connected, or the device did not answer.
        """
        with self._cond:
            self._require(_CONNECTED, "measure")
        try:
            return np.asarray(self._measure(), dtype=float).copy()
        except ControllerError:
            return None  # a simulator without actuators yet
        except ControllerFault as exc:
            raise ControllerError(Problem("controller", f"cannot measure: {exc}")) from exc

    def stream(self, sample: ControllerTrajectory) -> None:
        """Send one target now, from the caller's thread, and wait out its period (live following).

        ``sample`` is a one-sample trajectory: the next commanded pose. The
        first call from ``idle``, ``finished`` or ``stopped`` starts a streamed
        run (state ``running``) whose first target is approached from the
        measured pose (:func:`~scdm.hardware.approach.approach_targets`); each later call sends one
        target to be reached in one period, guarded like a played target
        (joint limit; actuator speed against the last target). Every
        ``telemetry_every`` targets the actuators are measured against the
        previous target (a following error over the limit is a fault);
        :meth:`telemetry` turns the latest measurement into the robot's shape
        when asked. The period runs from the return of one call to the end of
        the next call's work (the caller's own work for the sample included):
        :meth:`period_stats` and the status count the periods that overran.
        stop() ends the run with a hold; emergency_stop() works as always.

        Raises:
            ControllerError: the controller cannot stream now (its state says
                why), or the target faulted the run (the state is then ``fault``).
        """
        if sample.n_samples != 1:
            raise ControllerError(Problem("sample", f"needs one sample, got {sample.n_samples}"))
        with self._cond:
            fresh = not (self._state == "running" and self._streaming)
            if fresh:
                self._require(_STARTABLE, "stream a target")
                if self._playing or self._play_requested:
                    raise ControllerError(Problem("controller", "a loaded trajectory is playing"))
        targets = trajectory_targets(sample)
        if fresh:
            self._prepare(sample, targets)
            with self._cond:
                self._trajectory, self._targets = sample, targets
                self._reset_run()
                self._state, self._reason = "running", None
                self._streaming, self._stream_last = True, None
                self._meter.reset(sample.period)
        try:
            self._stream_one(sample, targets.positions[0], fresh)
        except ControllerFault as exc:
            self._fault(str(exc))
            with self._cond:
                estop = self._state in ESTOP_STATES
            if not estop:
                self._device_action(self._hold)
            raise ControllerError(Problem("controller", f"fault: {exc}")) from exc

    def _stream_one(self, sample: ControllerTrajectory, positions: np.ndarray, fresh: bool) -> None:
        duration = sample.period
        if fresh:
            self._stream_deadline = self._now()
            for target in self._approach_targets(positions, sample):
                if not self._send_approach(target, duration):
                    break  # stopped meanwhile: the state check below says so
                self._sleep_period(duration)
        with self._cond:
            if self._state != "running":
                self._require(frozenset(), "stream a target")
            index = self._next_index
        refusal = self._guard(0, positions, duration, sample)
        if refusal is None:
            refusal = self._send(index, positions, duration)
            if refusal is not None:
                refusal = f"target {index} not delivered: {refusal}"
        with self._cond:
            self._next_index = index + 1
            self._targets_sent += 1
            if refusal is not None:
                self._not_delivered.append(index)
                raise ControllerFault(refusal)
            self._targets_acked += 1
            self._last_delivered = positions
            last, self._stream_last = self._stream_last, (sample, positions)
        if last is not None and index % self._telemetry_every == 0:
            before, expected = last
            measured = self._measure_against(expected, before, when="")
            with self._cond:
                self._stream_measured = (before, measured)
        self._sleep_period(duration)

    def _sleep_period(self, period: float) -> None:
        """End this period's work: wait for the next target's time (overruns counted)."""
        self._stream_deadline = self._meter.next_deadline(
            self._stream_deadline, period, self._now()
        )
        self._wait_until(self._stream_deadline)
        self._meter.woke()

    def _measure_against(
        self, expected: np.ndarray, trajectory: ControllerTrajectory, *, when: str
    ) -> np.ndarray:
        """Measured actuator positions; a fault when one is too far from ``expected``.

        Only actuator-space arithmetic: the inverse cable model is left to
        :meth:`telemetry`, off the loop.
        """
        measured = np.asarray(self._measure(), dtype=float)
        error = np.abs(measured - expected)
        limits = np.append(
            np.full(trajectory.n_cables, self._max_following), self._max_drum_following
        )
        if np.any(error > limits):
            worst = int(np.argmax(error / limits))
            name = actuator_name(worst, trajectory.n_links)
            raise ControllerFault(
                f"{name} is {error[worst]:.4g} from its target{when} "
                f"(limit {limits[worst]:.4g}): stuck actuator or lost updates"
            )
        return measured

    def wait(self, timeout: float | None = None) -> ControllerStatus:
        """Block until the run has ended or ``timeout`` passed."""
        with self._cond:
            self._cond.wait_for(lambda: not self._play_requested and not self._playing, timeout)
        return self.status()

    def close(self) -> None:
        """Hold any run, stop the worker and release the device."""
        self.stop()
        with self._cond:
            if self._state == "disconnected":
                return
            self._closing = True
            self._cond.notify_all()
        if self._worker is not None:
            self._worker.join(timeout=5.0)
        self._cancel_halt()
        self._shutdown()
        with self._cond:
            self._state = "disconnected"

    # -- internals -------------------------------------------------------------------------

    def _reset_run(self) -> None:
        self._next_index = 0
        self._targets_sent = 0
        self._targets_acked = 0
        self._not_delivered: list[int] = []
        self._not_sent = 0
        self._records: list[tuple[int, np.ndarray]] = []
        self._stream_measured: tuple[ControllerTrajectory, np.ndarray] | None = None
        self._telemetry_cache: tuple[np.ndarray, Telemetry] | None = None
        self._last_delivered: np.ndarray | None = None
        self._playing = False
        self._meter.reset(0.0 if self._trajectory is None else self._trajectory.period)

    def _require(self, allowed: frozenset[str], action: str) -> None:
        if self._state not in allowed:
            why = f" ({self._reason})" if self._reason else ""
            raise ControllerError(
                Problem("controller", f"cannot {action} while {self._state}{why}")
            )

    def _device_action(self, action: Callable[[], None]) -> None:
        try:
            action()
        except ControllerFault as exc:
            self._fault(str(exc))

    def _fault(self, reason: str) -> None:
        with self._cond:
            if self._state in _LATCHED:
                return  # a latched stop keeps its first reason
            self._state, self._reason = "fault", reason
            self._cond.notify_all()

    def _worker_main(self) -> None:
        while True:
            with self._cond:
                if self._closing:
                    return
                play = self._play_requested
                if play:
                    self._playing = True
                    self._play_requested = False
                else:
                    self._cond.wait(self._keepalive_interval)
            if play:
                self._play_safely()
            else:
                self._device_action(self._keepalive)

    def _play_safely(self) -> None:
        try:
            self._play()
        except ControllerFault as exc:
            self._fault(str(exc))
            with self._cond:
                estop = self._state in ESTOP_STATES
            if not estop:  # an e-stop already stopped the motors and owns the link
                self._device_action(self._hold)
        except Exception as exc:  # a bug must still end the run as a visible fault
            self.emergency_stop(f"internal error: {exc!r}")
        finally:
            with self._cond:
                total = 0 if self._targets is None else self._targets.positions.shape[0]
                self._not_sent = total - self._next_index
                self._playing = False
                self._cond.notify_all()

    def _play(self) -> None:
        trajectory, targets = self._trajectory, self._targets
        assert trajectory is not None and targets is not None
        period = trajectory.period
        if not self._approach(targets.positions[0], trajectory):
            return
        self._meter.woke()
        deadline = self._now()
        self._deliver(0, period)
        deadline = self._meter.next_deadline(deadline, period, self._now())
        self._wait_until(deadline)
        for k in range(1, targets.positions.shape[0]):
            self._meter.woke()
            resumed = self._await_running()
            if resumed is None:
                return
            if resumed:  # a pause ended: the schedule restarts now
                deadline = self._now()
                self._meter.woke()
            # The target first, then the measurement: telemetry never delays a target.
            self._deliver(k, period)
            if (k - 1) % self._telemetry_every == 0 and self._still_running():
                self._record(k - 1)
            deadline = self._meter.next_deadline(deadline, period, self._now())
            self._wait_until(deadline)
        self._wait_until(self._now() + period)
        if self._await_running() is None:
            return
        self._record(targets.positions.shape[0] - 1)
        with self._cond:
            if self._state == "running":
                self._state = "finished"

    def _still_running(self) -> bool:
        with self._cond:
            return self._state == "running" and not self._closing

    def _await_running(self) -> bool | None:
        """Block while paused; None if the run must end, True if it was paused."""
        was_paused = False
        while True:
            with self._cond:
                if self._closing or self._state not in _PLAYING:
                    return None
                if self._state == "running":
                    return was_paused
                was_paused = True
                self._cond.wait(self._keepalive_interval)
            self._keepalive()

    @property
    def approach_refusal(self) -> str | None:
        """Why the latest approach was refused before anything moved (None if it was not).

        Set each time an approach is planned: a refused run ends ``stopped`` with this as
        its reason, and ``stream()`` raises :class:`ApproachRefused` with it.
        """
        with self._cond:
            return self._approach_refusal

    def _approach_targets(self, first: np.ndarray, trajectory: ControllerTrajectory) -> np.ndarray:
        """Approach targets from the measured pose up to, not including, ``first``.

        Checked first (:func:`~scdm.hardware.approach.checked_approach`): the start
        tolerance, then the approach check on the bodies of this very approach.

        Raises:
            ApproachRefused: refused; the run is then ``stopped`` with the refusal as reason.
        """
        n = trajectory.n_links
        targets, refusal = checked_approach(
            np.asarray(self._measure(), dtype=float),
            first,
            first_body=trajectory.joints[0],
            bodies=lambda positions: _bodies_at_start(trajectory, positions),
            speed_limits=trajectory.cables.actuator_speed_limits(n),
            acceleration_limits=trajectory.cables.actuator_acceleration_limits(n),
            period=trajectory.period,
            start_tolerance=self._start_tolerance,
            check=self._approach_check,
        )
        with self._cond:
            self._approach_refusal = refusal
            if refusal is not None and self._state in _PLAYING:
                self._state, self._reason = "stopped", refusal
                self._cond.notify_all()
        if refusal is not None:
            raise ApproachRefused(Problem("controller", refusal))
        return targets[:-1]

    def _approach(self, first: np.ndarray, trajectory: ControllerTrajectory) -> bool:
        """Bring the actuators to ``first`` at rest, one approach target per period.

        A pause holds the drives wherever they are; on resuming, the approach
        is planned again from there, so it starts from rest once more.

        Returns:
            False when the run ended meanwhile (stop, e-stop, close) or its approach was
            refused (:meth:`_approach_targets`).
        """
        try:
            targets = self._approach_targets(first, trajectory)
        except ApproachRefused:
            return False  # stopped with the refusal as reason; nothing was sent
        deadline, k = self._now(), 0
        while k < len(targets):
            self._meter.woke()
            resumed = self._await_running()
            if resumed is None:
                return False
            if resumed:
                try:
                    targets = self._approach_targets(first, trajectory)
                except ApproachRefused:
                    return False
                deadline, k = self._now(), 0
                continue
            self._send_approach(targets[k], trajectory.period)
            deadline = self._meter.next_deadline(deadline, trajectory.period, self._now())
            self._wait_until(deadline)
            k += 1
        return self._await_running() is not None

    def _send_approach(self, positions: np.ndarray, period: float) -> bool:
        """Send one approach target (sample 0's id: the run is heading there).

        Returns:
            False when the run is no longer running (nothing was sent).
        """
        with self._cond:
            if self._state != "running":
                return False
        refusal = self._send(0, positions, period)
        if refusal is not None:
            raise ControllerFault(f"approach target not delivered: {refusal}")
        with self._cond:
            self._last_delivered = positions
        return True

    def _deliver(self, index: int, duration: float) -> None:
        targets, trajectory = self._targets, self._trajectory
        assert targets is not None and trajectory is not None
        positions = targets.positions[index]
        refusal = self._guard(index, positions, duration, trajectory)
        with self._cond:
            if self._state != "running":
                return
            self._next_index = index + 1
            self._targets_sent += 1
            if refusal is not None:
                self._not_delivered.append(index)
        if refusal is not None:
            raise ControllerFault(refusal)
        try:
            refusal = self._send(index, positions, duration)
        except ControllerFault:
            with self._cond:
                self._not_delivered.append(index)
            raise
        with self._cond:
            if refusal is None:
                self._targets_acked += 1
                self._last_delivered = positions
                return
            self._not_delivered.append(index)
            if self._state != "running":
                return
        raise ControllerFault(f"target {index} not delivered: {refusal}")

    def _guard(
        self,
        index: int,
        positions: np.ndarray,
        duration: float,
        trajectory: ControllerTrajectory,
    ) -> str | None:
        """Why target ``index`` must not be sent (speed or joint limit), or None."""
        geometry = trajectory.cables
        angles = trajectory.joint_angles[index]
        if np.max(np.abs(angles)) > geometry.joint_limit + 1e-12:
            joint = int(np.argmax(np.abs(angles).max(axis=1)))
            return f"target {index} refused: joint {joint} beyond the joint limit"
        if self._last_delivered is None:
            return None
        speeds = np.abs(positions - self._last_delivered) / duration
        limits = geometry.actuator_speed_limits(trajectory.n_links)
        over = speeds > limits * (1.0 + 1e-9)
        if not over.any():
            return None
        worst = int(np.argmax(speeds / limits))
        name = actuator_name(worst, trajectory.n_links)
        return (
            f"target {index} refused: {name} would move at {speeds[worst]:.4g}/s, "
            f"over its limit {limits[worst]:.4g}/s"
        )

    def _record(self, index: int) -> None:
        targets, trajectory = self._targets, self._trajectory
        assert targets is not None and trajectory is not None
        when = f" at t={trajectory.t[index]:.3f} s"
        measured = self._measure_against(targets.positions[index], trajectory, when=when)
        with self._cond:
            self._records.append((index, measured))


def _bodies_at_start(trajectory: ControllerTrajectory, positions: np.ndarray) -> np.ndarray:
    """Joint points (K, N + 1, 3) of actuator positions (K, 3N + 1) at ``trajectory``'s first
    sample, as telemetry computes them (:func:`telemetry_from_measurements`): the least-squares
    bend of each joint's cables, then forward kinematics from the plan's base frame turned by
    the drum's deviation."""
    positions = np.asarray(positions, dtype=float)
    angles = cable_lengths_to_joint_angles(
        positions[:, :-1], geometry=trajectory.cables, max_residual=math.inf
    )
    return actual_joints(
        trajectory,
        index=np.zeros(positions.shape[0], dtype=int),
        joint_angles=angles,
        drum_angle=positions[:, -1],
    )
