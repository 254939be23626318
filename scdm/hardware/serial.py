"""Host side of the serial link: request/reply exchanges on pyserial and a controller on top.

:class:`SerialLink` sends one command at a time and waits for the reply that
echoes its sequence number. A timeout, a garbled reply or a NAK for a bad CRC
sends the same frame again (same sequence number, so the device answers a
repeat from its cache instead of acting twice); when every attempt fails or
the port breaks, the link is dead: it raises :class:`~scdm.hardware.errors.ControllerFault`
and writes nothing more but ESTOP frames, and the device's watchdog stops the motors.

:class:`SerialController` streams a trajectory through the link, sends
heartbeats whenever the line has been quiet for ``heartbeat_interval`` (sized
against the device's watchdog), and refuses targets that would break a speed
or joint limit. Its e-stop returns at once: a thread repeats the ESTOP frame
until the device acknowledges it, and reports "e-stop not confirmed" when no
acknowledgement came within ``estop_timeout``; until then the host sends
nothing else, so a device the e-stop cannot reach hears silence and its
watchdog stops it.
"""

from __future__ import annotations

import dataclasses
import os
import secrets
import stat
import sys
import threading
import time
from collections.abc import Sequence

import numpy as np
import serial

from scdm.errors import Problem
from scdm.hardware.approach import START_TOLERANCE, ApproachCheck
from scdm.hardware.controller import ControllerState
from scdm.hardware.errors import ControllerError, ControllerFault
from scdm.hardware.ports import opened_port_problems, port_problems
from scdm.hardware.protocol import (
    ESTOP_CONFIRM_TIMEOUT,
    HEARTBEAT_INTERVAL,
    INT32_MAX,
    INT32_MIN,
    MIN_DURATION_US,
    NO_CONNECTION,
    PROTOCOL_VERSION,
    WATCHDOG_TIMEOUT,
    Ack,
    BadFrame,
    DeviceState,
    DeviceTelemetry,
    ErrorCode,
    EStop,
    Frame,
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
from scdm.hardware.streaming import StreamingController
from scdm.hardware.trajectory import ActuatorTargets, ControllerTrajectory
from scdm.hardware.wire import (
    DEFAULT_BAUD,
    DEFAULT_TELEMETRY_EVERY,
    WireBudget,
    wire_budget,
    wire_problems,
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
        bytes_sent: bytes written to the port (whole frames, retries and ESTOPs included).
        bytes_received: bytes read from the port (noise and bad frames included).
    """

    frames_sent: int = 0
    frames_acked: int = 0
    naks: int = 0
    retries: int = 0
    timeouts: int = 0
    bad_frames: int = 0
    bytes_sent: int = 0
    bytes_received: int = 0


class SerialLink:
    """One request, one reply, with retries, over a pyserial port; and an e-stop that overtakes.

    A reader thread decodes every reply as it arrives and hands it to the
    exchange waiting for its sequence number, so an e-stop does not wait for
    an exchange in progress: :meth:`estop_begin` takes a new sequence number,
    aborts the exchange in flight (its retries would carry an older number,
    which the device ignores) and refuses every other command until
    :meth:`estop_end`, so that nothing but ESTOP frames leaves the host while
    an e-stop is unconfirmed.

    Every link is one protocol connection: its frames carry a connection id
    drawn at random when it opens (:attr:`conn`), and only replies echoing it
    are taken. The port is opened exclusively (an advisory ``flock`` through
    pyserial's ``exclusive=True`` on POSIX, as Windows opens COM ports), and
    a process-wide table refuses a second link to the same device under any
    name, so two hosts never share one line.

    Args:
        port: device path (``/dev/ttyUSB0``, ``/dev/pts/3``), or a name matching
            one of ``allowed_ports`` (see :mod:`scdm.hardware.ports`).
        baudrate: line speed (a pseudo-terminal ignores it; see :mod:`scdm.hardware.wire`).
        reply_timeout: how long to wait for each reply (s).
        max_retries: attempts after the first before the link is declared dead.
        allowed_ports: shell-style patterns of other port names the operator allows.
    """

    def __init__(
        self,
        *,
        port: str,
        baudrate: int = DEFAULT_BAUD,
        reply_timeout: float = 0.1,
        max_retries: int = 3,
        allowed_ports: Sequence[str] = (),
    ) -> None:
        problems = port_problems(port, allowed=allowed_ports)
        if problems:
            raise ControllerError(problems)
        self._claim = _claim_port(port)
        try:
            # A write that cannot drain in 0.5 s (a hung device, a full buffer) fails the
            # port rather than blocking an e-stop behind it.
            self._serial = serial.serial_for_url(
                port, baudrate=baudrate, timeout=0.005, write_timeout=0.5, exclusive=_EXCLUSIVE
            )
        except (serial.SerialException, OSError, ValueError, OverflowError) as exc:
            _release_port(self._claim)
            raise ControllerFault(f"cannot open {port}: {_open_failure(exc, baudrate)}") from exc
        self.conn = _new_connection_id()
        self.port = port
        self.baudrate = baudrate
        self._reply_timeout = reply_timeout
        self._max_retries = max_retries
        self._decoder = FrameDecoder()
        self._exchange = threading.Lock()  # one request/reply exchange at a time
        self._write_lock = threading.Lock()  # whole frames on the wire, never interleaved
        self._cond = threading.Condition()
        self._seq = 0
        self._waiting: set[int] = set()
        self._replies: dict[int, tuple[Message, float]] = {}
        self._estops: set[int] = set()
        self._estop_epoch = 0
        self._dead: str | None = None
        self._port_failed: str | None = None
        self._closing = False
        self._stats = LinkStats()
        self.last_write = time.monotonic()
        self._reader = threading.Thread(target=self._read_loop, daemon=True)
        self._reader.start()

    @property
    def stats(self) -> LinkStats:
        """Counters so far."""
        with self._cond:
            return self._stats

    @property
    def dead(self) -> str | None:
        """Why the link gave up, or None while it works."""
        with self._cond:
            return self._dead

    @property
    def estop_active(self) -> bool:
        """Whether an e-stop is being repeated (every other command is refused meanwhile)."""
        with self._cond:
            return bool(self._estops)

    def close(self) -> None:
        """Stop the reader and close the port."""
        with self._cond:
            if self._dead is None:
                self._dead = "link closed"
            self._port_failed = self._port_failed or "link closed"
            self._closing = True
            self._cond.notify_all()
        if self._reader is not threading.current_thread():
            self._reader.join(timeout=1.0)
        with self._write_lock:
            self._serial.close()
        _release_port(self._claim)

    def transact(self, message: Message) -> Message:
        """Send ``message`` and return the device's reply (ACK, NAK, hello reply or telemetry).

        Raises:
            ControllerFault: the port failed or no valid reply came after every
                retry (the link is then dead and sends nothing more but
                ESTOP), or an e-stop is in progress or overtook the exchange.
        """
        with self._exchange:
            with self._cond:
                if self._dead is not None:
                    raise ControllerFault(f"link is down: {self._dead}")
                if self._estops:
                    raise ControllerFault("an e-stop is in progress: nothing else is sent")
                seq = self._next_seq()
                epoch = self._estop_epoch
            frame = encode_message(message, seq=seq, conn=self.conn)
            try:
                return self._exchange_frame(type(message).__name__, frame, seq, epoch)
            finally:
                with self._cond:
                    self._waiting.discard(seq)
                    self._replies.pop(seq, None)

    def _exchange_frame(self, name: str, frame: bytes, seq: int, epoch: int) -> Message:
        attempts = self._max_retries + 1
        for attempt in range(attempts):
            if attempt:
                self._count(retries=1)
            self._write(frame)
            with self._cond:
                self._cond.wait_for(
                    lambda: (
                        seq in self._replies
                        or self._port_failed is not None
                        or self._estop_epoch != epoch
                    ),
                    self._reply_timeout,
                )
                if self._estop_epoch != epoch:
                    raise ControllerFault(f"{name} (seq {seq}) overtaken by an e-stop")
                if self._port_failed is not None:
                    raise ControllerFault(f"link is down: {self._port_failed}")
                got = self._replies.pop(seq, None)
                if got is None:
                    self._stats = _bump(self._stats, timeouts=1)
                    continue
                reply = got[0]
                if isinstance(reply, Nak) and reply.code == ErrorCode.BAD_CRC:
                    continue
                if isinstance(reply, Nak) and reply.code == ErrorCode.BAD_CONNECTION:
                    # The device serves another connection now: nothing this link sends acts.
                    reason = (
                        f"device refused {name} (seq {seq}): BAD_CONNECTION, another host "
                        "has connected to the device since"
                    )
                    self._dead = self._dead or reason
                    raise ControllerFault(reason)
                self._stats = _bump(
                    self._stats, **({"naks": 1} if isinstance(reply, Nak) else {"frames_acked": 1})
                )
                return reply
        reason = (
            f"device did not answer {name} (seq {seq}) in {attempts} attempts "
            f"of {self._reply_timeout * 1000:.0f} ms"
        )
        with self._cond:
            self._dead = self._dead or reason
        raise ControllerFault(reason)

    # -- e-stop ------------------------------------------------------------------------------

    def estop_begin(self) -> int:
        """Start an e-stop: a new sequence number; abort the exchange in flight; refuse others.

        Works on a link declared dead for want of replies (the device may
        still hear us); :meth:`estop_send` reports a port that is gone.
        """
        with self._cond:
            seq = self._next_seq()
            self._estops.add(seq)
            self._estop_epoch += 1
            self._cond.notify_all()
            return seq

    def estop_send(self, seq: int, *, wait: bool = True) -> str | None:
        """Write one ESTOP frame with ``seq``; None if written, else why not.

        With ``wait=False`` it writes only if no other frame is being written
        (so a caller's thread never blocks on the line).
        """
        with self._cond:
            failed = self._port_failed
        if failed is not None:
            return failed
        if not wait and self._write_lock.locked():
            return "the line is busy"
        try:
            self._write(encode_message(EStop(), seq=seq, conn=self.conn))
        except ControllerFault as exc:
            return str(exc)
        return None

    def estop_wait(self, seq: int, timeout: float) -> tuple[Message, float] | None:
        """The reply to ESTOP ``seq`` and when it arrived, waiting at most ``timeout`` s."""
        with self._cond:
            self._cond.wait_for(
                lambda: seq in self._replies or self._port_failed is not None, timeout
            )
            return self._replies.pop(seq, None)

    def estop_end(self, seq: int) -> None:
        """Stop waiting for ESTOP ``seq``; other commands are sent again once no e-stop is on."""
        with self._cond:
            self._estops.discard(seq)
            self._waiting.discard(seq)
            self._replies.pop(seq, None)

    # -- internals ---------------------------------------------------------------------------

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF
        self._waiting.add(self._seq)
        return self._seq

    def _count(self, **deltas: int) -> None:
        with self._cond:
            self._stats = _bump(self._stats, **deltas)

    def _fail_port(self, reason: str) -> None:
        with self._cond:
            self._port_failed = self._port_failed or reason
            self._dead = self._dead or reason
            self._cond.notify_all()

    def _write(self, frame: bytes) -> None:
        with self._write_lock:
            try:
                self._serial.write(frame)
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                self._fail_port(f"serial write failed: {exc}")
                raise ControllerFault(f"serial write failed: {exc}") from exc
            self.last_write = time.monotonic()
        self._count(frames_sent=1, bytes_sent=len(frame))

    def _read_loop(self) -> None:
        while True:
            with self._cond:
                if self._closing:
                    return
            try:
                data = self._serial.read(max(1, self._serial.in_waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                self._fail_port(f"serial read failed: {exc}")
                return
            if data:
                self._count(bytes_received=len(data))
                self._dispatch(self._decoder.feed(data), time.monotonic())

    def _dispatch(self, events: list[Frame | BadFrame], now: float) -> None:
        with self._cond:
            for event in events:
                if isinstance(event, BadFrame):
                    self._stats = _bump(self._stats, bad_frames=1)
                    continue
                try:
                    reply = decode_message(event)
                except ProtocolError:
                    self._stats = _bump(self._stats, bad_frames=1)
                    continue
                # A reply of another connection (an earlier host's, replayed) is not ours.
                if event.conn == self.conn and event.seq in self._waiting:
                    self._replies[event.seq] = (reply, now)
            self._cond.notify_all()


# pyserial locks the port with flock(LOCK_EX | LOCK_NB) on POSIX; Windows opens a COM port
# for one process only, and its pyserial has no such option.
_EXCLUSIVE: bool | None = None if sys.platform == "win32" else True
_claims: set[str] = set()
_claims_lock = threading.Lock()


def _new_connection_id() -> int:
    """A random connection id, never :data:`NO_CONNECTION` (which a HELLO may not use)."""
    while True:
        conn = secrets.randbits(32)
        if conn != NO_CONNECTION:
            return conn


def _claim_port(port: str) -> str:
    """Reserve ``port`` for one link in this process; the key to release it.

    A device path is keyed by the device it resolves to, so a second name for
    it (``/dev/serial/by-id/...`` and ``/dev/ttyUSB0``) is refused too; it
    must be a character device, and not the console (a ``/dev/serial/...``
    link to ``/dev/tty0`` is refused as ``/dev/tty0`` would be).

    Raises:
        ControllerError: the path is not a serial device.
        ControllerFault: another link of this process has the port open.
    """
    key = port
    if port.startswith("/"):
        key = os.path.realpath(port)
        problems = opened_port_problems(port, key)
        if not problems:
            try:
                mode = os.stat(key).st_mode
            except OSError as exc:
                raise ControllerFault(f"cannot open {port}: {exc.strerror or exc}") from exc
            if not stat.S_ISCHR(mode):
                problems = [Problem("port", f"{port!r} is not a character device")]
        if problems:
            raise ControllerError(problems)
    if "://" in port:  # a URL the operator allowed: the far end decides who may connect
        return ""
    with _claims_lock:
        if key in _claims:
            raise ControllerFault(
                f"cannot open {port}: this process has it open already (one host per port)"
            )
        _claims.add(key)
    return key


def _release_port(key: str) -> None:
    if not key:
        return
    with _claims_lock:
        _claims.discard(key)


def _open_failure(exc: BaseException, baudrate: int) -> str:
    """What went wrong opening a port: "in use" when another process holds it, or the rate."""
    text = str(exc)
    if "exclusively lock" in text or "Resource temporarily unavailable" in text:
        return "another process has the port open (one host per port)"
    if isinstance(exc, OverflowError | ValueError):  # termios refuses the rate
        return f"baud rate {baudrate} cannot be set ({text})"
    return text


def _bump(stats: LinkStats, **deltas: int) -> LinkStats:
    return dataclasses.replace(stats, **{k: getattr(stats, k) + v for k, v in deltas.items()})


def _refusal(reply: Nak) -> str:
    """A NAK's reason, with what it means when the cause is not on this host's side."""
    if reply.code == ErrorCode.BAD_CONNECTION:
        return "BAD_CONNECTION (another host has connected to the device since)"
    if reply.code == ErrorCode.WRONG_LATCH:
        return "WRONG_LATCH (the device latched a new stop since its last report; look, then reset)"
    return reply.reason


def _state_name(state: int) -> str:
    try:
        return DeviceState(state).name
    except ValueError:
        return f"state {state}"


class SerialController(StreamingController):
    """A controller talking the scdm protocol to a device on a serial port.

    Args:
        port: device path, or a name matching one of ``allowed_ports``; any
            other name (``socket://``, ``spy://``, ...) is refused here, before
            anything is opened (:mod:`scdm.hardware.ports`).
        baudrate: line speed. A trajectory (played or streamed) whose worst
            control period, one with telemetry, would take more than 70 % of
            the period on the line is refused before anything moves
            (:func:`scdm.hardware.wire.wire_problems`). The default, 460,800
            baud, carries the demo robot (12 links) in 40 % of a 20 ms period
            (:data:`scdm.hardware.wire.DEFAULT_BAUD` says why).
        reply_timeout: per-attempt reply timeout (s).
        max_retries: retries before the device is declared unreachable.
        heartbeat_interval: send a heartbeat when nothing was written for
            this long (s); at most a quarter of ``watchdog_timeout``, so that
            three heartbeats in a row may be lost before the watchdog trips.
        watchdog_timeout: the device's watchdog time (s), 0.5 in the protocol.
        estop_timeout: report "e-stop not confirmed" when no acknowledgement
            came this long after the request (s).
        estop_repeat: seconds between ESTOP frames until acknowledged; None
            picks 2 ms or twice the wire time of an ESTOP exchange at
            ``baudrate``, whichever is longer.
        telemetry_every: ask for telemetry every this many targets (default 5:
            the average line use; the worst period has telemetry whatever the rate).
        max_following_error, max_drum_following_error, start_tolerance,
            approach_check: as for :class:`~scdm.hardware.streaming.StreamingController`.
        allowed_ports: shell-style patterns of port names the operator allows
            besides device paths (e.g. ``loop://`` in tests).
    """

    def __init__(
        self,
        *,
        port: str,
        baudrate: int = DEFAULT_BAUD,
        reply_timeout: float = 0.1,
        max_retries: int = 3,
        heartbeat_interval: float = HEARTBEAT_INTERVAL,
        watchdog_timeout: float = WATCHDOG_TIMEOUT,
        estop_timeout: float = ESTOP_CONFIRM_TIMEOUT,
        estop_repeat: float | None = None,
        telemetry_every: int = DEFAULT_TELEMETRY_EVERY,
        max_following_error: float = 5.0,
        max_drum_following_error: float = 0.05,
        allowed_ports: Sequence[str] = (),
        start_tolerance: float = START_TOLERANCE,
        approach_check: ApproachCheck | None = None,
    ) -> None:
        problems = port_problems(port, allowed=allowed_ports)
        if not 0 < heartbeat_interval <= watchdog_timeout / 4:
            problems.append(
                Problem(
                    "heartbeat_interval",
                    f"must be positive and at most a quarter of the watchdog timeout "
                    f"{watchdog_timeout} s, got {heartbeat_interval!r}",
                )
            )
        if not estop_timeout > 0:
            problems.append(Problem("estop_timeout", f"must be positive, got {estop_timeout!r}"))
        if estop_repeat is not None and not 0 < estop_repeat <= estop_timeout:
            problems.append(
                Problem("estop_repeat", f"must be in (0, estop_timeout], got {estop_repeat!r}")
            )
        if not baudrate > 0:
            problems.append(Problem("baudrate", f"must be positive, got {baudrate!r}"))
        if problems:
            raise ControllerError(problems)
        super().__init__(
            max_following_error=max_following_error,
            max_drum_following_error=max_drum_following_error,
            telemetry_every=telemetry_every,
            keepalive_interval=heartbeat_interval / 2,
            start_tolerance=start_tolerance,
            approach_check=approach_check,
        )
        self._port = port
        self._allowed_ports = tuple(allowed_ports)
        self._baudrate = baudrate
        self._reply_timeout = reply_timeout
        self._max_retries = max_retries
        self._heartbeat_interval = heartbeat_interval
        self._watchdog_timeout = watchdog_timeout
        self._estop_timeout = estop_timeout
        # An ESTOP exchange is 9 + 10 bytes at 10 bits each (8N1).
        wire = 2 * (9 + 10) * 10 / baudrate
        self._estop_repeat = max(0.002, wire) if estop_repeat is None else estop_repeat
        self._estop_thread: threading.Thread | None = None
        self._estop_cancel = threading.Event()
        self._link: SerialLink | None = None
        self._device: HelloReply | None = None

    @property
    def baudrate(self) -> int:
        """The line speed (bits per second)."""
        return self._baudrate

    @property
    def telemetry_every(self) -> int:
        """A telemetry exchange every this many targets."""
        return self._telemetry_every

    def wire_budget(self, *, n_links: int, period: float) -> WireBudget:
        """The line use of ``n_links`` at ``period`` at this baud and telemetry rate."""
        return wire_budget(
            n_links=n_links,
            baud=self._baudrate,
            period=period,
            telemetry_every=self._telemetry_every,
        )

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
            allowed_ports=self._allowed_ports,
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
        if trajectory.period * 1e6 < MIN_DURATION_US:
            problems.append(
                Problem(
                    "trajectory.period",
                    f"{trajectory.period} s is below the device's shortest target duration "
                    f"{MIN_DURATION_US / 1e6} s",
                )
            )
        if trajectory.period > 0:
            # The exchanges of one period follow one another on the line: a rate that cannot
            # carry the worst period (one with telemetry) within the spare would fall behind.
            problems += wire_problems(
                n_links=trajectory.n_links,
                baud=self._baudrate,
                period=trajectory.period,
                telemetry_every=self._telemetry_every,
                field="baudrate",
            )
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
            raise ControllerFault(f"device refused {name}: {_refusal(reply)}")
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
            return f"device refused it: {_refusal(reply)} (device {_state_name(reply.state)})"
        return f"unexpected reply {reply}"

    def _hold(self) -> None:
        self._command(Pause())

    def _release(self) -> None:
        self._command(Resume())

    def _halt(self) -> None:
        link = self._require_link()
        seq = link.estop_begin()
        try:
            confirmed, why = self._repeat_estop(
                link, seq, until=time.monotonic() + self._estop_timeout, interval=None
            )
        finally:
            link.estop_end(seq)
        if confirmed is None:
            raise ControllerFault(f"e-stop not confirmed: {why}")

    def _request_halt(self, requested: float) -> None:
        link = self._link
        if link is None:
            self._estop_outcome(requested, confirmed=None, why="not connected")
            return
        self._estop_cancel.set()  # an earlier e-stop's repeats give way to this one
        cancel = self._estop_cancel = threading.Event()
        seq = link.estop_begin()
        link.estop_send(seq, wait=False)  # the first frame leaves now, from the caller's thread
        self._estop_thread = threading.Thread(
            target=self._estop_main, args=(link, seq, requested, cancel), daemon=True
        )
        self._estop_thread.start()

    def _estop_main(
        self, link: SerialLink, seq: int, requested: float, cancel: threading.Event
    ) -> None:
        """Repeat ESTOP ``seq`` until acknowledged; report the outcome, loudly if unconfirmed."""
        try:
            deadline = requested + self._estop_timeout
            confirmed, why = self._repeat_estop(link, seq, until=deadline, cancel=cancel)
            if confirmed is None and not cancel.is_set():
                self._estop_outcome(
                    requested,
                    confirmed=None,
                    why=f"{why}; the host sends nothing else, so the device's watchdog stops "
                    f"it within {self._watchdog_timeout:g} s of silence",
                )
                # Keep trying, more slowly: a late acknowledgement is still the device's word.
                slow = max(self._estop_repeat, 0.02)
                confirmed, _ = self._repeat_estop(
                    link, seq, until=float("inf"), cancel=cancel, interval=slow
                )
            if confirmed is not None and not cancel.is_set():
                self._estop_outcome(requested, confirmed=confirmed)
        finally:
            link.estop_end(seq)

    def _repeat_estop(
        self,
        link: SerialLink,
        seq: int,
        *,
        until: float,
        cancel: threading.Event | None = None,
        interval: float | None = None,
    ) -> tuple[float | None, str]:
        """Send ESTOP ``seq`` every ``interval`` until acked, ``until`` or cancelled.

        Returns when the acknowledgement arrived (time.monotonic()), or None
        and why not.
        """
        interval = self._estop_repeat if interval is None else interval
        start = time.monotonic()
        sent = 0
        why = "no acknowledgement"
        while cancel is None or not cancel.is_set():
            failure = link.estop_send(seq)
            if failure is not None:
                return None, f"{failure} after {sent} ESTOP frames"
            sent += 1
            wait = min(interval, max(0.0, until - time.monotonic()))
            got = link.estop_wait(seq, wait)
            if got is not None:
                reply, when = got
                if isinstance(reply, Ack) and reply.state == DeviceState.ESTOP:
                    return when, "acknowledged"
                why = f"the device answered {reply}"
            if time.monotonic() >= until:
                break
        span = 1e3 * (time.monotonic() - start)
        return None, f"{why} to {sent} ESTOP frames in {span:.0f} ms"

    def _cancel_halt(self) -> None:
        self._estop_cancel.set()
        thread = self._estop_thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0)
        self._estop_thread = None

    def _clear(self) -> None:
        # Name the latch the device reports: a stop latched after this reading (one the
        # operator has not seen) is not released by this RESET, whatever the line does.
        telemetry = self._require_link().transact(GetTelemetry())
        if not isinstance(telemetry, DeviceTelemetry):
            raise ControllerFault(f"device answered a telemetry request with {telemetry}")
        self._command(Reset(latch=telemetry.latch))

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
        if link is None:
            return
        with self._cond:
            if self._state in ("estop_pending", "estop_unconfirmed"):
                return  # silence, so the watchdog stops a device the e-stop did not reach
        dead = link.dead
        if dead is not None:  # the port may fail while idle: that is a fault too
            raise ControllerFault(f"link is down: {dead}")
        if link.estop_active:
            return
        if time.monotonic() - link.last_write >= self._heartbeat_interval:
            link.transact(Heartbeat())

    def _frame_counts(self) -> tuple[int, int, int]:
        if self._link is None:
            return 0, 0, 0
        stats = self._link.stats
        return stats.frames_sent, stats.frames_acked, stats.retries
