"""Device emulator: the scdm protocol served on a real pseudo-terminal, driving simulated actuators.

``scdm device-sim`` (or ``python -m scdm.hardware.emulator``) creates a pty, prints
the path of its terminal side (``/dev/pts/N``) as the first line of stdout,
and serves until SIGINT or SIGTERM. A host opens that path with pyserial as
if it were a USB serial adapter. Fault injection (corrupted or dropped
replies, stuck actuators) exercises the host's retries and fault handling.

Device behaviour (docs/protocol.md): nothing moves before a HELLO; a HELLO
with a connection id the device has not seen opens that connection, and from
then on only frames of it are acted on (others get NAK BAD_CONNECTION), with
sequence numbers that only go forward; a HELLO of the current connection or
of one it has retired changes nothing. From the first HELLO on the watchdog is
armed and stays armed (a trip, a RESET or an e-stop never disarms it), and it
stops the motors when no frame was acted on for ``watchdog_timeout``,
refusing targets until a reset or a new connection; an e-stop stops the
motors at once, whatever its connection and sequence number, and stays
latched until a RESET that names the latch's number; a repeated frame is
answered from the reply cache without acting again, and an older sequence
number than the newest one acted on is ignored; targets beyond the
actuators' travel or speed are refused with OUT_OF_RANGE.

A pty moves bytes as fast as the kernel copies them, whatever baud rate the
host asks for; with ``enforce_baud`` the emulator delivers them as a UART at
``baud`` would (8N1, 10 bits a byte), in both directions: a received byte
reaches the device no sooner than ``10 / baud`` s after the previous one,
and a reply leaves byte by byte at that pace, so a host that asks the line
for more than it carries falls behind as it would on hardware.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import math
import os
import select
import signal
import sys
import threading
import time
import tty
from collections.abc import Callable, Sequence

import numpy as np

from scdm.errors import InputError, Problem, ScdmError
from scdm.hardware.cables import CableGeometry
from scdm.hardware.protocol import (
    LAG_ALLOWANCE,
    MAX_DURATION_US,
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
    seq_newer,
)
from scdm.hardware.sim import SimulatedActuators
from scdm.hardware.wire import BAUD_RATES_TEXT, BITS_PER_BYTE, DEFAULT_BAUD, baud_rate


@dataclasses.dataclass(frozen=True)
class EmulatorStats:
    """What the emulator saw and did.

    Attributes:
        frames: valid frames received.
        bad_frames: frames or bytes thrown away (bad CRC, noise).
        repeats: frames answered from the reply cache (a host retry).
        targets: SetTargets accepted.
        replies_dropped: replies not sent (fault injection).
        replies_corrupted: replies sent with a flipped bit (fault injection).
        watchdog_trips: times the watchdog stopped the motors.
        stale: frames ignored because their sequence number was old (a replay), or
            HELLOs of a retired connection.
        other_connection: frames refused because they belong to another connection.
        out_of_range: SetTargets refused with OUT_OF_RANGE.
        frames_lost: received frames discarded unseen (fault injection).
        bytes_received: bytes read from the line (noise and lost frames included).
        bytes_sent: bytes written to the line.
    """

    frames: int = 0
    bad_frames: int = 0
    repeats: int = 0
    targets: int = 0
    replies_dropped: int = 0
    replies_corrupted: int = 0
    watchdog_trips: int = 0
    stale: int = 0
    other_connection: int = 0
    out_of_range: int = 0
    frames_lost: int = 0
    bytes_received: int = 0
    bytes_sent: int = 0


def cable_travel(geometry: CableGeometry, n_links: int) -> tuple[np.ndarray, np.ndarray]:
    """The lengths (3N,) each cable can take within the joint limit: (shortest, longest), mm.

    A joint crossing is ``|R b - a|`` with ``|b - a| = h1 + h2`` straight
    (docs of scdm.hardware.cables), and ``|R b - b| = 2 sin(theta / 2) |b|`` for the
    rotation angle theta of ``R = Rot(Z, alpha) Rot(Y, beta)``, at most
    ``|alpha| + |beta| <= 2 * limit``. By the triangle inequality every
    crossing lies within ``h1 + h2 -+ 2 sin(limit) sqrt(h2^2 + r^2)``, and a
    cable of segment s crosses s + 1 joints. The bound is loose but sound: no
    reachable length is refused.
    """
    swing = (
        2.0
        * math.sin(min(geometry.joint_limit, math.pi / 2))
        * math.hypot(geometry.h_after, geometry.radius)
    )
    straight = geometry.h_before + geometry.h_after
    crossings = np.repeat(np.arange(1, n_links + 1), 3)
    return crossings * max(straight - swing, 0.0), crossings * (straight + swing)


RETIRED_CONNECTIONS = 256
"""How many replaced connection ids the device remembers, to ignore their HELLOs."""


class DeviceEmulator:
    """A protocol device on a pty, in a thread (start/stop) or in the foreground (serve).

    Args:
        n_links: N; the device has 3N cables and a drum.
        geometry: actuator limits.
        watchdog_timeout: stop the motors after this long without a frame acted on (s).
        corrupt_fraction: fraction of replies sent with one bit flipped.
        drop_fraction: fraction of replies not sent at all.
        loss_fraction: fraction of frames lost in each direction: a received
            frame is discarded before the device sees it (it does not feed the
            watchdog) and a reply is not sent. It may be changed while serving
            (1.0 cuts the line).
        stuck: actuators that do not move.
        seed: random seed for fault injection.
        initial: starting actuator positions (3N + 1,); straight and drum at 0 if None.
        baud: the line speed the device runs at (bits per second).
        enforce_baud: deliver bytes at ``baud`` in both directions, as a UART
            would (a pty alone moves them at once); off by default, so that
            tests of the protocol's logic do not wait on the wire.
        on_event: called with one line for each event an operator would want
            to see a device log: a connection opened (HELLO), an e-stop, a
            watchdog trip, a reset (done or refused), targets refused (the
            first of a run of them). Called with the device's lock held: keep
            it short (``scdm device-sim`` prints it to stderr).
    """

    def __init__(
        self,
        *,
        n_links: int = 12,
        geometry: CableGeometry | None = None,
        watchdog_timeout: float = WATCHDOG_TIMEOUT,
        corrupt_fraction: float = 0.0,
        drop_fraction: float = 0.0,
        loss_fraction: float = 0.0,
        stuck: Sequence[int] = (),
        seed: int | None = None,
        initial: np.ndarray | None = None,
        baud: int = DEFAULT_BAUD,
        enforce_baud: bool = False,
        on_event: Callable[[str], None] | None = None,
    ) -> None:
        self._on_event = on_event
        self._refusing: ErrorCode | None = None  # the code of the run of refused targets
        if not baud > 0:
            raise InputError(Problem("baud", f"must be positive, got {baud!r}"))
        self.n_links = n_links
        self.baud = baud
        self.enforce_baud = enforce_baud
        self._byte_time = BITS_PER_BYTE / baud
        # Enforced baud: bytes read but not yet delivered, the time the first of them is
        # due and the time the line last finished a byte (per direction: a UART is duplex).
        self._rx = bytearray()
        self._rx_due = 0.0
        self._rx_line = 0.0
        self._tx_due = 0.0
        self._tx_line = 0.0
        self._tx_blocked = False
        self.geometry = CableGeometry() if geometry is None else geometry
        self._travel = cable_travel(self.geometry, n_links)
        self._speed_limits = self.geometry.actuator_speed_limits(n_links)
        self.actuators = SimulatedActuators(
            n_segments=n_links,
            geometry=self.geometry,
            initial=initial,
            stuck=stuck,
        )
        self.watchdog_timeout = watchdog_timeout
        self.corrupt_fraction = corrupt_fraction
        self.drop_fraction = drop_fraction
        self.loss_fraction = loss_fraction
        self._rng = np.random.default_rng(seed)
        self._decoder = FrameDecoder()
        self._state = DeviceState.IDLE
        self._fault = 0
        self._armed = False
        self._conn: int | None = None  # the current connection, None before any HELLO
        self._retired: collections.deque[int] = collections.deque(maxlen=RETIRED_CONNECTIONS)
        self._latch = 0  # number of the latest latched stop
        self._last_seq: int | None = None
        self._last_frame = time.monotonic()
        self._stopped_at: float | None = None
        self._last_target = 0
        self._cache: tuple[int, int, int, bytes, Message] | None = None
        self._tx = bytearray()
        self._stats = EmulatorStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._t0 = time.monotonic()

    @property
    def state(self) -> DeviceState:
        """The device state."""
        with self._lock:
            return self._state

    @property
    def armed(self) -> bool:
        """Whether the watchdog is armed (from the first HELLO on)."""
        with self._lock:
            return self._armed

    @property
    def connection(self) -> int | None:
        """The current connection id (None before the first HELLO)."""
        with self._lock:
            return self._conn

    @property
    def latch(self) -> int:
        """The number of the latest latched stop (0 before any); a RESET must name it."""
        with self._lock:
            return self._latch

    @property
    def stopped_at(self) -> float | None:
        """time.monotonic() when the motors last stopped on an e-stop or watchdog trip."""
        with self._lock:
            return self._stopped_at

    @property
    def last_frame_at(self) -> float:
        """time.monotonic() of the last frame that fed the watchdog."""
        with self._lock:
            return self._last_frame

    @property
    def stats(self) -> EmulatorStats:
        """Counters so far."""
        with self._lock:
            return self._stats

    def start(self) -> DeviceEmulator:
        """Serve in a background thread; returns self (the path is ``port``)."""
        self._thread = threading.Thread(target=self.serve, daemon=True)
        self._thread.start()
        return self

    def request_stop(self) -> None:
        """Ask serve() to return (safe from a signal handler)."""
        self._stop.set()

    def stop(self) -> None:
        """Stop serving and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> DeviceEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def serve(self) -> None:
        """Serve until stop() (or the stop event) is set."""
        last = time.monotonic()
        while not self._stop.is_set():
            enforce = self.enforce_baud
            # Paced bytes are written when due, not when the pty has room: wait on the pty
            # only when it refused a write.
            wait_write = self._tx and (not enforce or self._tx_blocked)
            writers = [self._master] if wait_write else []
            timeout = self._wake_in(time.monotonic()) if enforce else 0.002
            readable, writable, _ = select.select([self._master], writers, [], timeout)
            if readable:
                self._receive()
            if self._rx:
                self._deliver(time.monotonic())
            if writable or self._tx:
                self._flush()
            now = time.monotonic()
            self.actuators.advance(now - last)
            last = now
            self._check_watchdog(now)

    def _wake_in(self, now: float) -> float:
        """Seconds until the loop must act on paced bytes: the last byte due, or 2 ms."""
        wake = 0.002
        for buffer, due in ((self._rx, self._rx_due), (self._tx, self._tx_due)):
            if buffer:
                wake = min(wake, max(0.0, due + (len(buffer) - 1) * self._byte_time - now))
        return wake

    def _due(self, buffer: bytearray, due: float, now: float) -> int:
        """How many bytes of ``buffer``, the first due at ``due``, a UART has carried by ``now``."""
        if not buffer or now < due - 1e-9:
            return 0
        return min(len(buffer), int((now - due) / self._byte_time + 1e-6) + 1)

    def _receive(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # the terminal side went away for good
            self._stop.set()
            return
        self._count(bytes_received=len(data))
        if not self.enforce_baud:
            self._handle(data)
            return
        if not self._rx:  # the line starts on these bytes once it is free
            self._rx_due = max(time.monotonic(), self._rx_line) + self._byte_time
        self._rx += data

    def _deliver(self, now: float) -> None:
        """Hand the device the received bytes a UART at ``baud`` has carried by ``now``."""
        n = self._due(self._rx, self._rx_due, now)
        if not n:
            return
        chunk = bytes(self._rx[:n])
        del self._rx[:n]
        self._rx_line = self._rx_due + (n - 1) * self._byte_time
        self._rx_due += n * self._byte_time
        self._handle(chunk)

    def _handle(self, data: bytes) -> None:
        """Decode bytes that reached the device and answer the frames they complete."""
        for event in self._decoder.feed(data):
            if self._lost():
                continue
            if isinstance(event, BadFrame):
                self._count(bad_frames=1)
                # A retry is worth asking for only from our own host: noise made of start
                # bytes would otherwise draw a NAK per start byte.
                if event.seq is not None and event.conn == self.connection:
                    self._reply(event.seq, Nak(ErrorCode.BAD_CRC, self.state), event.conn)
                continue
            reply = self.respond(event)
            if reply is not None:
                self._reply(event.seq, reply, event.conn)

    def _lost(self) -> bool:
        loss = self.loss_fraction
        if loss and (loss >= 1.0 or self._rng.random() < loss):
            self._count(frames_lost=1)
            return True
        return False

    def respond(self, frame: Frame) -> Message | None:
        """Act on one received frame; the reply to send, or None for an ignored stale frame.

        A HELLO with a connection id not seen before opens that connection
        (the previous one is retired) and sets the sequence reference. In a
        connection, a repeat of the last frame is answered from the cache, a
        frame whose sequence number is not newer than the last one acted on
        is ignored without a reply and does not feed the watchdog, and a frame
        of any other connection is refused (NAK BAD_CONNECTION) without
        acting: a line that duplicates or replays frames, or a host that lost
        the device to another, cannot move the robot again, clear a latch,
        nor keep it moving after its host went silent. A HELLO of the current
        or a retired connection opens nothing. ESTOP is acted on whatever its
        connection and sequence number (stopping again is always safe).
        """
        with self._lock:
            self._stats = _bump(self._stats, frames=1)
            current = self._conn
        command = frame.command
        if command == EStop.COMMAND:
            return self._decode_and_act(frame, track=frame.conn == current)
        if command == Hello.COMMAND and frame.conn != current:
            return self._open(frame)
        if current is None:  # no connection: only what cannot lead to motion is done
            return self._decode_and_act(frame, track=False)
        if frame.conn != current:
            self._count(other_connection=1)
            return Nak(ErrorCode.BAD_CONNECTION, self.state)
        with self._lock:
            cached, last = self._cache, self._last_seq
        key = (frame.conn, frame.seq, command, frame.payload)
        if cached is not None and cached[:4] == key:
            with self._lock:
                self._last_frame = time.monotonic()
                self._stats = _bump(self._stats, repeats=1)
            return cached[4]
        if last is not None and not seq_newer(frame.seq, last):
            self._count(stale=1)
            return None
        return self._decode_and_act(frame, track=True)

    def _open(self, frame: Frame) -> Message | None:
        """A HELLO of a connection other than the current one: open it, or say why not."""
        with self._lock:
            retired = frame.conn in self._retired
        if retired:  # a HELLO of a connection already replaced: the line replayed it
            self._count(stale=1)
            return None
        if frame.conn == NO_CONNECTION:
            return Nak(ErrorCode.BAD_CONNECTION, self.state)
        try:
            message = decode_message(frame)
        except ProtocolError as exc:
            return Nak(exc.code, self.state)
        assert isinstance(message, Hello)
        with self._lock:
            if message.version != PROTOCOL_VERSION:
                return Nak(ErrorCode.BAD_VERSION, self._state)
            old = self._conn
            if self._conn is not None:
                self._retired.append(self._conn)
            self._conn, self._last_seq = frame.conn, frame.seq
            self._armed = True  # and it stays armed: nothing below disarms it
            cleared = self._state == DeviceState.WATCHDOG
            if cleared:  # a new host clears a watchdog trip
                self.actuators.enable()
                self._state, self._fault = DeviceState.IDLE, 0
            self._event(
                f"HELLO: connection {frame.conn:08x} opened"
                + ("" if old is None else f", {old:08x} retired")
                + ("; the watchdog trip is cleared" if cleared else "")
                + (f"; still e-stopped (latch {self._latch})" if self._refusal() else "")
            )
            reply = HelloReply(PROTOCOL_VERSION, 3 * self.n_links, 1)
            self._last_frame = time.monotonic()
            self._cache = (frame.conn, frame.seq, frame.command, frame.payload, reply)
        return reply

    def _decode_and_act(self, frame: Frame, *, track: bool) -> Message:
        """Act on ``frame``; with ``track``, as the current connection's newest frame."""
        try:
            message = decode_message(frame)
        except ProtocolError as exc:
            reply: Message = Nak(exc.code, self.state)
        else:
            reply = self._act(message, frame.seq)
        with self._lock:
            self._last_frame = time.monotonic()
            last = self._last_seq
            if track and (last is None or seq_newer(frame.seq, last)):
                self._last_seq = frame.seq
                self._cache = (frame.conn, frame.seq, frame.command, frame.payload, reply)
        return reply

    def _act(self, message: Message, seq: int) -> Message:
        with self._lock:
            if self._state == DeviceState.MOVING and not self.actuators.moving:
                self._state = DeviceState.IDLE
            if isinstance(message, Hello):  # of the current connection: nothing to do
                if message.version != PROTOCOL_VERSION:
                    return Nak(ErrorCode.BAD_VERSION, self._state)
                return HelloReply(PROTOCOL_VERSION, 3 * self.n_links, 1)
            if isinstance(message, EStop):
                self.actuators.emergency_stop()
                if self._state != DeviceState.ESTOP:
                    self._stopped_at = time.monotonic()
                    self._latch = (self._latch + 1) & 0xFFFFFFFF
                    self._event(f"ESTOP: motors stopped, latched (latch {self._latch})")
                self._state, self._fault = DeviceState.ESTOP, ErrorCode.ESTOP_LATCHED
                return Ack(self._state)
            if isinstance(message, GetTelemetry):
                return self._telemetry()
            if isinstance(message, Heartbeat):
                return Ack(self._state)
            if not self._armed:  # no session: nothing that could lead to motion
                return Nak(ErrorCode.NO_SESSION, self._state)
            if isinstance(message, SetTargets):
                return self._targets_logged(self._set_targets(message))
            if isinstance(message, Reset):
                stopped = self._refusal()
                if stopped is not None and message.latch != self._latch:
                    self._event(
                        f"RESET refused: it names latch {message.latch}, the device is "
                        f"{stopped.name} at latch {self._latch}"
                    )
                    return Nak(ErrorCode.WRONG_LATCH, self._state)  # a stop it never saw
                self.actuators.enable()
                self.actuators.hold()
                self._state, self._fault = DeviceState.IDLE, 0
                if stopped is not None:
                    self._event(f"RESET: latch {self._latch} ({stopped.name}) released")
                return Ack(self._state)
            return self._pause_resume(message)

    def _event(self, text: str) -> None:
        if self._on_event is not None:
            with contextlib.suppress(Exception):  # a log that fails never stops the device
                self._on_event(text)

    def _targets_logged(self, reply: Message) -> Message:
        """Log the first of a run of refused targets (a host may send fifty a second)."""
        code = ErrorCode(reply.code) if isinstance(reply, Nak) else None
        if code is not None and code != self._refusing:
            self._event(f"SET_TARGETS refused: {code.name} (until targets are taken again)")
        self._refusing = code
        return reply

    def _refusal(self) -> ErrorCode | None:
        if self._state == DeviceState.ESTOP:
            return ErrorCode.ESTOP_LATCHED
        if self._state == DeviceState.WATCHDOG:
            return ErrorCode.WATCHDOG_TRIPPED
        return None

    def _set_targets(self, message: SetTargets) -> Message:
        refusal = self._refusal()
        if refusal is None and self._state == DeviceState.PAUSED:
            refusal = ErrorCode.PAUSED
        if refusal is None and len(message.lengths_um) != 3 * self.n_links:
            refusal = ErrorCode.WRONG_COUNT
        if refusal is not None:
            return Nak(refusal, self._state)
        positions = np.append(
            np.asarray(message.lengths_um, float) * 1e-3, message.drum_urad * 1e-6
        )
        if not self._in_range(positions, message.duration_us):
            self._stats = _bump(self._stats, out_of_range=1)
            return Nak(ErrorCode.OUT_OF_RANGE, self._state)
        self.actuators.set_targets(positions, message.duration_us * 1e-6)
        self._state, self._last_target = DeviceState.MOVING, message.target_id
        self._stats = _bump(self._stats, targets=1)
        return Ack(self._state)

    def _in_range(self, positions: np.ndarray, duration_us: int) -> bool:
        """Whether a target is one the drives can honour (docs/protocol.md, "Range").

        The duration lies in 1 ms .. 60 s, every cable within its travel
        (:func:`cable_travel`, plus 1 um for rounding), and every actuator can
        reach its target from the last one at its speed limit within the
        duration plus LAG_ALLOWANCE (the drives lag their reference, e.g. after
        a PAUSE holds where they are).
        """
        if not MIN_DURATION_US <= duration_us <= MAX_DURATION_US:
            return False
        shortest, longest = self._travel
        cables = positions[:-1]
        if np.any(cables < shortest - 1e-3) or np.any(cables > longest + 1e-3):
            return False
        reach = self._speed_limits * (duration_us * 1e-6 + LAG_ALLOWANCE)
        return bool(np.all(np.abs(positions - self.actuators.goal) <= reach))

    def _pause_resume(self, message: Message) -> Message:
        refusal = self._refusal()
        if refusal is not None:
            return Nak(refusal, self._state)
        if isinstance(message, Pause):
            self.actuators.hold()
            self._state = DeviceState.PAUSED
        elif isinstance(message, Resume):
            self._state = DeviceState.IDLE
        else:
            return Nak(ErrorCode.UNKNOWN_COMMAND, self._state)
        return Ack(self._state)

    def _telemetry(self) -> DeviceTelemetry:
        measured = self.actuators.measured()
        return DeviceTelemetry(
            state=self._state,
            fault=self._fault,
            latch=self._latch,
            last_target_id=self._last_target,
            time_ms=int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF,
            lengths_um=tuple(int(v) for v in np.rint(measured[:-1] * 1e3)),
            drum_urad=int(np.rint(measured[-1] * 1e6)),
        )

    def _check_watchdog(self, now: float) -> None:
        with self._lock:
            quiet = now - self._last_frame
            if not self._armed or quiet <= self.watchdog_timeout:
                return
            if self._state in (DeviceState.ESTOP, DeviceState.WATCHDOG):
                return
            self.actuators.emergency_stop()
            self._state, self._fault = DeviceState.WATCHDOG, ErrorCode.WATCHDOG_TRIPPED
            self._latch = (self._latch + 1) & 0xFFFFFFFF
            self._stopped_at = now
            self._stats = _bump(self._stats, watchdog_trips=1)
            self._event(
                f"WATCHDOG: no frame for {quiet:.2f} s (limit {self.watchdog_timeout:g} s): "
                f"motors stopped, latched (latch {self._latch})"
            )

    def _reply(self, seq: int, message: Message, conn: int | None) -> None:
        if self.drop_fraction and self._rng.random() < self.drop_fraction:
            self._count(replies_dropped=1)
            return
        if self._lost():
            return
        data = bytearray(encode_message(message, seq=seq, conn=conn or NO_CONNECTION))
        if self.corrupt_fraction and self._rng.random() < self.corrupt_fraction:
            data[int(self._rng.integers(len(data)))] ^= 1 << int(self._rng.integers(8))
            self._count(replies_corrupted=1)
        if self.enforce_baud and not self._tx:
            # A reply answers the frame whose last byte was due at _rx_line: it leaves from
            # then, as from a device that answers at once, not from whenever this thread ran
            # (a loaded machine's scheduling must not lengthen the wire time).
            self._tx_due = max(self._rx_line, self._tx_line) + self._byte_time
        self._tx += data
        self._flush()

    def _flush(self) -> None:
        enforce = self.enforce_baud
        n = self._due(self._tx, self._tx_due, time.monotonic()) if enforce else len(self._tx)
        if not n:
            return
        try:
            written = os.write(self._master, self._tx[:n])
        except (BlockingIOError, InterruptedError):
            self._tx_blocked = True
            return
        except OSError:
            self._tx.clear()
            return
        self._tx_blocked = written < n
        del self._tx[:written]
        if enforce and written:
            self._tx_line = self._tx_due + (written - 1) * self._byte_time
            self._tx_due += written * self._byte_time
        self._count(bytes_sent=written)

    def _count(self, **deltas: int) -> None:
        with self._lock:
            self._stats = _bump(self._stats, **deltas)


def _bump(stats: EmulatorStats, **deltas: int) -> EmulatorStats:
    return dataclasses.replace(stats, **{k: getattr(stats, k) + v for k, v in deltas.items()})


def build_parser() -> argparse.ArgumentParser:
    """Options of ``scdm device-sim``."""
    parser = argparse.ArgumentParser(
        prog="scdm device-sim",
        description="Serve the scdm serial protocol on a pseudo-terminal, driving simulated "
        "actuators. Prints the terminal path (/dev/pts/N) as the first line.",
    )
    add_device_sim_arguments(parser)
    return parser


def add_device_sim_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scdm device-sim`` on the main parser's sub-commands."""
    p = subparsers.add_parser(
        "device-sim",
        help="serve the serial protocol on a pty with simulated actuators",
        description=build_parser().description,
    )
    add_device_sim_arguments(p)
    p.set_defaults(func=run_device_sim)


def add_device_sim_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the emulator's options to ``parser`` (for the ``scdm device-sim`` sub-command)."""
    parser.add_argument(
        "--links", type=int, default=None, help="number of links N (3N cables; default 12)"
    )
    parser.add_argument(
        "--watchdog",
        type=float,
        default=WATCHDOG_TIMEOUT,
        help=f"watchdog timeout in seconds (default {WATCHDOG_TIMEOUT})",
    )
    parser.add_argument(
        "--corrupt", type=float, default=0.0, help="fraction of replies with a flipped bit"
    )
    parser.add_argument("--drop", type=float, default=0.0, help="fraction of replies not sent")
    parser.add_argument(
        "--loss",
        type=float,
        default=0.0,
        help="fraction of frames lost in each direction (received frames unseen, replies unsent)",
    )
    parser.add_argument(
        "--stuck", type=int, action="append", default=[], help="actuator that does not move"
    )
    parser.add_argument("--seed", type=int, default=None, help="random seed for fault injection")
    parser.add_argument(
        "--baud",
        type=baud_rate,
        default=DEFAULT_BAUD,
        metavar="B",
        help=f"line speed the device runs at, one of {BAUD_RATES_TEXT} "
        f"(default {DEFAULT_BAUD}); a pty ignores it "
        "unless --enforce-baud",
    )
    parser.add_argument(
        "--enforce-baud",
        action="store_true",
        help="deliver bytes at --baud in both directions, as a UART would (10 bits a byte)",
    )
    parser.add_argument(
        "--scene",
        default=None,
        help="emulate this scene's robot: its link count and cable geometry, starting at the "
        "planned pose at --head (default: --links links of the default geometry, lying straight)",
    )
    parser.add_argument(
        "--head",
        type=float,
        default=0.0,
        help="with --scene: the head length (mm) whose pose the device starts in (default 0)",
    )


def _check_options(args: argparse.Namespace) -> str | None:
    if args.scene is not None and args.links is not None:
        return "--links and --scene: the scene gives the link count; give one of them"
    if args.links is None:
        args.links = 12
    if args.scene is None and (args.links < 1 or 3 * args.links > 255):
        return f"--links must be 1..85, got {args.links}"
    if not args.watchdog > 0:
        return f"--watchdog must be positive, got {args.watchdog}"
    for name in ("corrupt", "drop", "loss"):
        value = getattr(args, name)
        if not 0 <= value < 1:
            return f"--{name} must be in [0, 1), got {value}"
    bad = [i for i in args.stuck if not 0 <= i <= 3 * args.links] if args.scene is None else []
    if bad:
        return f"--stuck {bad}: actuators are 0 .. {3 * args.links}"
    return None


def _scene_robot(
    args: argparse.Namespace,
) -> tuple[int, CableGeometry, np.ndarray] | None:
    """``--scene``'s link count, cable geometry and the planned pose at ``--head`` (or None)."""
    if args.scene is None:
        return None
    from scdm.hardware.locate import planned_positions  # the solver: only when a scene is given
    from scdm.scene.scene_file import Scene

    scene = Scene.load(args.scene)
    robot = scene.robot
    if 3 * robot.n_links > 255:
        raise InputError(Problem("--scene", f"{robot.n_links} links: the protocol carries 85"))
    try:
        pose = planned_positions(scene, args.head)
    except InputError as exc:
        raise InputError([Problem("--head", str(p)) for p in exc.problems]) from None
    return robot.n_links, robot.cable_geometry(), pose


def _print_event(text: str) -> None:
    """One line of the device's log on stderr, with the local time to the millisecond."""
    now = time.time()
    stamp = time.strftime("%H:%M:%S", time.localtime(now)) + f".{int(now % 1 * 1000):03d}"
    print(f"{stamp} {text}", file=sys.stderr, flush=True)


def run_device_sim(args: argparse.Namespace) -> int:
    """Serve in the foreground until SIGINT or SIGTERM; exit status 0 (2 for bad options)."""
    problem = _check_options(args)
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        robot = _scene_robot(args)
        n_links, geometry, initial = robot if robot is not None else (args.links, None, None)
        emulator = DeviceEmulator(
            n_links=n_links,
            geometry=geometry,
            initial=initial,
            watchdog_timeout=args.watchdog,
            corrupt_fraction=args.corrupt,
            drop_fraction=args.drop,
            loss_fraction=args.loss,
            stuck=args.stuck,
            seed=args.seed,
            baud=args.baud,
            enforce_baud=args.enforce_baud,
            on_event=_print_event,
        )
    except ScdmError as exc:
        for p in exc.problems:
            print(f"error: {p}", file=sys.stderr)
        return 2
    previous = {
        sig: signal.signal(sig, lambda *_: emulator.request_stop())
        for sig in (signal.SIGINT, signal.SIGTERM)
    }
    print(emulator.port, flush=True)
    try:
        emulator.serve()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        emulator.stop()
        stats = emulator.stats
        print(
            f"served {stats.frames} frames, {stats.targets} targets, "
            f"{stats.bad_frames} bad, {stats.watchdog_trips} watchdog trips",
            file=sys.stderr,
        )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``scdm device-sim`` entry point."""
    return run_device_sim(build_parser().parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
