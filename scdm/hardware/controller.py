"""The controller interface: the states a controller is in and what every controller offers.

:class:`Controller` is the interface of the simulated and the serial controller
(connect, load, start, pause, resume, stop, emergency stop, reset, status,
telemetry); :class:`~scdm.hardware.streaming.StreamingController` plays a
trajectory for both. Faults are states with a reason, never silent.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Literal

from scdm.hardware.telemetry import Telemetry, TrackingSummary
from scdm.hardware.timing import PeriodStats
from scdm.hardware.trajectory import ControllerTrajectory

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


__all__ = [
    "Controller",
    "ControllerState",
    "ControllerStatus",
    "ESTOP_STATES",
]
