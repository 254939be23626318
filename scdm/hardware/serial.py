"""Host side of the serial link: request/reply exchanges on pyserial and a controller on top.

:class:`SerialLink` sends one command at a time and waits for the reply that
echoes its sequence number. A timeout, a garbled reply or a NAK for a bad CRC
sends the same frame again (same sequence number, so the device answers a
repeat from its cache instead of acting twice); when every attempt fails or
the port breaks, the link is dead: it raises :class:`~scdm.hardware.controller.ControllerFault`
and writes nothing more, and the device's watchdog stops the motors.

:class:`SerialController` streams a trajectory through the link, sends
heartbeats whenever the line has been quiet for ``heartbeat_interval``, and
refuses targets that would break a speed or joint limit.
"""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import serial

from scdm.errors import Problem
from scdm.hardware.controller import (
    ActuatorTargets,
    ControllerError,
    ControllerFault,
    ControllerState,
    ControllerTrajectory,
    StreamingController,
)
from scdm.hardware.protocol import (
    INT32_MAX,
    INT32_MIN,
    PROTOCOL_VERSION,
    Ack,
    BadFrame,
    DeviceState,
    DeviceTelemetry,
    ErrorCode,
    EStop,
    FrameDecoder,
    GetTelemetry,
    Heartbeat,
    Hello,
    HelloReply,
    Message,
    Nak,
    Pause,
    ProtocolError,
    Reset,
    Resume,
    SetTargets,
    decode_message,
    encode_message,
)


@dataclasses.dataclass(frozen=True)
class LinkStats:
    """Counters of a serial link.

    Attributes:
        frames_sent: frames written, retries included.
        frames_acked: exchanges answered with an acceptance (ACK, hello reply, telemetry).
        naks: exchanges answered with a NAK (other than for a bad CRC).
        retries: frames written again after a timeout or a garbled exchange.
        timeouts: attempts with no matching reply in time.
        bad_frames: received frames thrown away (bad CRC, noise, wrong payload).
    """

    frames_sent: int = 0
    frames_acked: int = 0
    naks: int = 0
    retries: int = 0
    timeouts: int = 0
    bad_frames: int = 0


class SerialLink:
    """One request, one reply, with retries, over a pyserial port.

    Args:
        port: device path (``/dev/ttyUSB0``, ``/dev/pts/3``) or a pyserial URL.
        baudrate: line speed (a pseudo-terminal ignores it).
        reply_timeout: how long to wait for each reply (s).
        max_retries: attempts after the first before the link is declared dead.
    """

    def __init__(
        self,
        *,
        port: str,
        baudrate: int = 115200,
        reply_timeout: float = 0.1,
        max_retries: int = 3,
    ) -> None:
        try:
            self._serial = serial.serial_for_url(port, baudrate=baudrate, timeout=0.005)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ControllerFault(f"cannot open {port}: {exc}") from exc
        self.port = port
        self._reply_timeout = reply_timeout
        self._max_retries = max_retries
        self._decoder = FrameDecoder()
        self._lock = threading.Lock()
        self._seq = 0
        self._dead: str | None = None
        self._stats = LinkStats()
        self.last_write = time.monotonic()

    @property
    def stats(self) -> LinkStats:
        """Counters so far."""
        return self._stats

    @property
    def dead(self) -> str | None:
        """Why the link gave up, or None while it works."""
        return self._dead

    def close(self) -> None:
        """Close the port."""
        with self._lock:
            if self._dead is None:
                self._dead = "link closed"
            self._serial.close()

    def transact(self, message: Message) -> Message:
        """Send ``message`` and return the device's reply (ACK, NAK, hello reply or telemetry).

        Raises:
            ControllerFault: the port failed or no valid reply came after every
                retry; the link is then dead and sends nothing more.
        """
        with self._lock:
            if self._dead is not None:
                raise ControllerFault(f"link is down: {self._dead}")
            self._seq = (self._seq + 1) & 0xFFFF
            frame = encode_message(message, seq=self._seq)
            attempts = self._max_retries + 1
            for attempt in range(attempts):
                if attempt:
                    self._count(retries=1)
                self._write(frame)
                reply = self._await_reply(self._seq)
                if reply is None:
                    continue
                if isinstance(reply, Nak) and reply.code == ErrorCode.BAD_CRC:
                    continue
                self._count(**({"naks": 1} if isinstance(reply, Nak) else {"frames_acked": 1}))
                return reply
            name = type(message).__name__
            self._die(
                f"device did not answer {name} (seq {self._seq}) in {attempts} attempts "
                f"of {self._reply_timeout * 1000:.0f} ms"
            )
            raise AssertionError("unreachable")

    def _count(self, **deltas: int) -> None:
        stats = self._stats
        self._stats = dataclasses.replace(
            stats, **{k: getattr(stats, k) + v for k, v in deltas.items()}
        )

    def _die(self, reason: str) -> None:
        self._dead = reason
        raise ControllerFault(reason)

    def _write(self, frame: bytes) -> None:
        try:
            self._serial.write(frame)
        except (serial.SerialException, OSError) as exc:
            self._die(f"serial write failed: {exc}")
        self.last_write = time.monotonic()
        self._count(frames_sent=1)

    def _await_reply(self, seq: int) -> Message | None:
        deadline = time.monotonic() + self._reply_timeout
        while time.monotonic() < deadline:
            try:
                data = self._serial.read(max(1, self._serial.in_waiting))
            except (serial.SerialException, OSError) as exc:
                self._die(f"serial read failed: {exc}")
            for event in self._decoder.feed(data) if data else ():
                if isinstance(event, BadFrame):
                    self._count(bad_frames=1)
                    continue
                try:
                    reply = decode_message(event)
                except ProtocolError:
                    self._count(bad_frames=1)
                    continue
                if event.seq == seq:
                    return reply
        self._count(timeouts=1)
        return None


def _state_name(state: int) -> str:
    try:
        return DeviceState(state).name
    except ValueError:
        return f"state {state}"


class SerialController(StreamingController):
    """A controller talking the scdm protocol to a device on a serial port.

    Args:
        port: device path or pyserial URL.
        baudrate: line speed.
        reply_timeout: per-attempt reply timeout (s).
        max_retries: retries before the device is declared unreachable.
        heartbeat_interval: send a heartbeat when nothing was written for
            this long (s); must be well under the device's watchdog timeout.
        telemetry_every: ask for telemetry every this many targets.
        max_following_error, max_drum_following_error: as for
            :class:`~scdm.hardware.controller.StreamingController`.
    """

    def __init__(
        self,
        *,
        port: str,
        baudrate: int = 115200,
        reply_timeout: float = 0.1,
        max_retries: int = 3,
        heartbeat_interval: float = 0.1,
        telemetry_every: int = 5,
        max_following_error: float = 5.0,
        max_drum_following_error: float = 0.05,
    ) -> None:
        super().__init__(
            max_following_error=max_following_error,
            max_drum_following_error=max_drum_following_error,
            telemetry_every=telemetry_every,
            keepalive_interval=heartbeat_interval / 2,
        )
        self._port = port
        self._baudrate = baudrate
        self._reply_timeout = reply_timeout
        self._max_retries = max_retries
        self._heartbeat_interval = heartbeat_interval
        self._link: SerialLink | None = None
        self._device: HelloReply | None = None

    @property
    def link(self) -> SerialLink | None:
        """The serial link while connected."""
        return self._link

    @property
    def device(self) -> HelloReply | None:
        """What the device said about itself on connect."""
        return self._device

    # -- hooks -----------------------------------------------------------------------------

    def _open(self) -> tuple[ControllerState, str | None]:
        link = SerialLink(
            port=self._port,
            baudrate=self._baudrate,
            reply_timeout=self._reply_timeout,
            max_retries=self._max_retries,
        )
        try:
            hello = link.transact(Hello(version=PROTOCOL_VERSION))
            if not isinstance(hello, HelloReply):
                raise ControllerFault(f"device answered hello with {hello}")
            if hello.version != PROTOCOL_VERSION:
                raise ControllerFault(
                    f"device speaks protocol {hello.version}, host {PROTOCOL_VERSION}"
                )
            telemetry = link.transact(GetTelemetry())
        except ControllerFault:
            link.close()
            raise
        self._link, self._device = link, hello
        if isinstance(telemetry, DeviceTelemetry) and telemetry.state == DeviceState.ESTOP:
            return "estopped", "device e-stop is latched; reset() to clear it"
        return "idle", None

    def _shutdown(self) -> None:
        if self._link is not None:
            self._link.close()

    def _prepare(self, trajectory: ControllerTrajectory, targets: ActuatorTargets) -> None:
        device = self._device
        problems = []
        if device is not None and (device.n_cables, device.n_drums) != (trajectory.n_cables, 1):
            problems.append(
                Problem(
                    "trajectory",
                    f"needs {trajectory.n_cables} cables and a drum; the device has "
                    f"{device.n_cables} cables and {device.n_drums} drums",
                )
            )
        wire = np.column_stack([targets.cable_lengths * 1e3, targets.drum_angle * 1e6])
        if np.any(wire < INT32_MIN) or np.any(wire > INT32_MAX):
            problems.append(Problem("trajectory", "targets exceed the protocol's int32 range"))
        if trajectory.period * 1e6 > 2**32 - 1:
            problems.append(Problem("trajectory.period", "too long for the protocol"))
        if problems:
            raise ControllerError(problems)

    def _require_link(self) -> SerialLink:
        if self._link is None:
            raise ControllerFault("not connected")
        return self._link

    def _command(self, message: Message) -> Message:
        reply = self._require_link().transact(message)
        if isinstance(reply, Nak) and reply.code not in (ErrorCode.ESTOP_LATCHED,):
            name = type(message).__name__
            raise ControllerFault(f"device refused {name}: {reply.reason}")
        return reply

    def _measure(self) -> np.ndarray:
        reply = self._require_link().transact(GetTelemetry())
        if not isinstance(reply, DeviceTelemetry):
            raise ControllerFault(f"device answered a telemetry request with {reply}")
        if reply.state in (DeviceState.ESTOP, DeviceState.WATCHDOG):
            with self._cond:
                playing = self._state in ("running", "paused")
            if playing:
                raise ControllerFault(f"device stopped on its own: {_state_name(reply.state)}")
        lengths = np.asarray(reply.lengths_um, dtype=float) * 1e-3
        return np.append(lengths, reply.drum_urad * 1e-6)

    def _send(self, index: int, positions: np.ndarray, duration: float) -> str | None:
        message = SetTargets(
            target_id=index,
            duration_us=round(duration * 1e6),
            lengths_um=tuple(int(v) for v in np.rint(positions[:-1] * 1e3)),
            drum_urad=int(np.rint(positions[-1] * 1e6)),
        )
        reply = self._require_link().transact(message)
        if isinstance(reply, Ack):
            return None
        if isinstance(reply, Nak):
            return f"device refused it: {reply.reason} (device {_state_name(reply.state)})"
        return f"unexpected reply {reply}"

    def _hold(self) -> None:
        self._command(Pause())

    def _release(self) -> None:
        self._command(Resume())

    def _halt(self) -> None:
        self._require_link().transact(EStop())

    def _clear(self) -> None:
        self._command(Reset())

    def _now(self) -> float:
        return time.monotonic()

    def _wait_until(self, deadline: float) -> None:
        while True:
            now = time.monotonic()
            if now >= deadline:
                return
            self._keepalive()
            link = self._require_link()
            quiet_left = self._heartbeat_interval - (time.monotonic() - link.last_write)
            time.sleep(max(0.0, min(deadline - now, quiet_left, 0.01)))

    def _keepalive(self) -> None:
        link = self._link
        if link is None or link.dead is not None:
            return
        if time.monotonic() - link.last_write >= self._heartbeat_interval:
            link.transact(Heartbeat())

    def _frame_counts(self) -> tuple[int, int, int]:
        if self._link is None:
            return 0, 0, 0
        stats = self._link.stats
        return stats.frames_sent, stats.frames_acked, stats.retries
