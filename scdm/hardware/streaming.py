"""Playing a trajectory on a streaming controller: the simulated and the serial one.

:class:`StreamingController` implements the playback for both: an approach
move to the first sample (from rest to rest, within half the speed and
acceleration limits), then one target per control period, each acknowledged
or recorded as not delivered, with the measured actuator positions checked
against their targets. Each period's cost is measured and overruns are
counted (:class:`~scdm.hardware.timing.PeriodMeter`). Faults are states with a
reason, never silent.
"""

from __future__ import annotations

import abc
import math
import threading
import time
from collections.abc import Callable

import numpy as np

from scdm.errors import Problem
from scdm.hardware.approach import START_TOLERANCE, ApproachCheck, checked_approach
from scdm.hardware.cables import (
    actuator_name,
    cable_lengths_to_joint_angles,
)
from scdm.hardware.controller import ESTOP_STATES, Controller, ControllerState, ControllerStatus
from scdm.hardware.errors import ApproachRefused, ControllerError, ControllerFault
from scdm.hardware.recording import RunRecorder
from scdm.hardware.telemetry import (
    Telemetry,
    TrackingSummary,
    actual_joints,
    summarise_tracking,
    telemetry_from_measurements,
)
from scdm.hardware.timing import PeriodMeter, PeriodStats
from scdm.hardware.trajectory import (
    ActuatorTargets,
    ControllerTrajectory,
    check_trajectory,
    trajectory_targets,
)

_PLAYING: frozenset[str] = frozenset({"running", "paused"})


_STARTABLE: frozenset[str] = frozenset({"idle", "finished", "stopped"})


_LATCHED: frozenset[str] = ESTOP_STATES | {"fault", "disconnected"}


_CONNECTED: frozenset[str] = ESTOP_STATES | _PLAYING | _STARTABLE | {"fault"}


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
        self._recorder: RunRecorder | None = None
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

    def now(self) -> float:
        """The controller's clock (s): the wall clock's for a device, a simulated one's own.

        What a loop streaming to this controller should time itself by (a dead man,
        a timeout): on a virtual clock it then keeps the periods' time, not the host's.
        """
        return self._now()

    @abc.abstractmethod
    def _now(self) -> float:
        """The controller clock (s)."""

    @abc.abstractmethod
    def _wait_until(self, deadline: float) -> None:
        """Wait until the clock reaches ``deadline``, keeping the link alive."""

    def _keepalive(self) -> None:
        """Called periodically while idle (heartbeats, physics)."""

    def _unpaced(self) -> None:
        """Called on the worker thread when it stops waiting for deadlines for a while (its
        run ended, or is paused): a clock pacing it may move on without it."""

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
        recorder = self._recorder
        if recorder is not None:
            recorder.plan(trajectory, time=self._now())

    def note_command(self, command: str, *, source: str = "") -> None:
        """Record the operator's command (a teleop line, a Live request), if recording."""
        recorder = self._recorder
        if recorder is not None:
            recorder.write("/scdm/command", self._now(), {"command": command, "source": source})

    def record_to(self, recorder: RunRecorder | None) -> None:
        """Write every target, measurement and (for physics) ground truth to ``recorder``
        from now on; None stops recording. The caller closes the recorder."""
        self._recorder = recorder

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
        self._log_target(index, positions, joints=sample.joints[0])
        if last is not None and index % self._telemetry_every == 0:
            before, expected = last
            measured = self._measure_against(expected, before, when="")
            with self._cond:
                self._stream_measured = (before, measured)
            self._log_measured(index - 1, measured, expected, trajectory=before)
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
            self._unpaced()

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
                if not was_paused:
                    self._unpaced()  # (a clock's lock is only ever taken after this one)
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
        self._log_target(-1, positions)  # the approach: no sample of the plan yet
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
        if refusal is None:
            self._log_target(index, positions)
            return
        with self._cond:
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
        self._log_measured(index, measured, targets.positions[index], trajectory=trajectory)

    def _log_target(
        self, index: int, positions: np.ndarray, *, joints: np.ndarray | None = None
    ) -> None:
        """Record a target delivered (index -1: an approach target; a streamed one carries
        its planned joint points, as no plan of the whole run exists)."""
        recorder = self._recorder  # once: record_to(None) may come from another thread
        if recorder is not None:
            recorder.target(self._now(), index, positions, joints=joints)

    def _log_measured(
        self,
        index: int,
        measured: np.ndarray,
        target: np.ndarray,
        *,
        trajectory: ControllerTrajectory | None = None,
    ) -> None:
        """Record a measurement of a sample of ``trajectory`` (and, in a subclass that knows
        it, the ground truth)."""
        recorder = self._recorder
        if recorder is not None:
            recorder.measured(self._now(), index, measured, target, trajectory=trajectory)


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


__all__ = ["StreamingController"]
