"""Binary framed protocol between the host and the actuator controller (docs/protocol.md).

A frame is::

    SOF (0xA5 0x5A) | LEN u16 | CONN u32 | SEQ u16 | CMD u8 | PAYLOAD (LEN bytes) | CRC u16

All integers are little-endian. The CRC is CRC-16/CCITT-FALSE (polynomial
0x1021, initial value 0xFFFF, no reflection, no final XOR) over LEN, CONN,
SEQ, CMD and PAYLOAD. CONN is the connection id a host picks at random for
its HELLO and puts in every later frame; the device acts only on frames of
its current connection (ESTOP excepted), so frames of an earlier host,
replayed or delayed by the line, cannot act. Every host command gets
exactly one reply echoing its CONN and SEQ, so the host can match replies,
retry a lost exchange with the same SEQ and let the device answer a repeat
from its cache instead of acting twice.
"""

from __future__ import annotations

import binascii
import dataclasses
import enum
import heapq
import struct
from collections import deque
from typing import ClassVar

from scdm.errors import ScdmError

SOF = b"\xa5\x5a"
PROTOCOL_VERSION = 2
"""Version 2 added the connection id (CONN) to every frame and the latch number to
TELEMETRY and RESET (docs/protocol.md)."""
HEADER = struct.Struct("<HIHB")  # LEN, CONN, SEQ, CMD
CRC = struct.Struct("<H")
OVERHEAD = len(SOF) + HEADER.size + CRC.size
MAX_ACTUATORS = 255
MAX_PAYLOAD = 19 + 4 * MAX_ACTUATORS  # the largest message, telemetry of 255 cables
MAX_FRAME = OVERHEAD + MAX_PAYLOAD
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
SEQ_MODULUS = 0x10000
CONN_MODULUS = 0x1_0000_0000
NO_CONNECTION = 0
"""The connection id of a frame sent outside any connection (an ESTOP from a bare
tool); a HELLO may not open connection 0."""

WATCHDOG_TIMEOUT = 0.5
"""The device stops its motors after this long (s) without a frame it acts on (docs/protocol.md)."""
HEARTBEAT_INTERVAL = 0.1
"""The host writes a frame at least this often (s): five chances per watchdog period."""
ESTOP_CONFIRM_TIMEOUT = 0.1
"""The host repeats ESTOP until acknowledged; past this (s) it reports "e-stop not confirmed"."""
MIN_DURATION_US = 1_000
"""Shortest SET_TARGETS duration the device accepts (1 ms)."""
MAX_DURATION_US = 60_000_000
"""Longest SET_TARGETS duration the device accepts (60 s)."""
LAG_ALLOWANCE = 0.05
"""Extra time (s) a target may need at the speed limit: the drives' lag behind their reference."""


class Command(enum.IntEnum):
    """Command codes: host to device below 0x80, device replies from 0x80."""

    HELLO = 0x01
    SET_TARGETS = 0x02
    HEARTBEAT = 0x03
    PAUSE = 0x04
    RESUME = 0x05
    ESTOP = 0x06
    RESET = 0x07
    GET_TELEMETRY = 0x08
    ACK = 0x80
    NAK = 0x81
    HELLO_REPLY = 0x82
    TELEMETRY = 0x83


class ErrorCode(enum.IntEnum):
    """Why the device refused a command (NAK payload)."""

    BAD_CRC = 1
    BAD_LENGTH = 2
    UNKNOWN_COMMAND = 3
    BAD_VERSION = 4
    WRONG_COUNT = 5
    OUT_OF_RANGE = 6
    ESTOP_LATCHED = 7
    WATCHDOG_TRIPPED = 8
    PAUSED = 9
    NO_SESSION = 10
    BAD_CONNECTION = 11
    WRONG_LATCH = 12


class DeviceState(enum.IntEnum):
    """What the device is doing (in every reply)."""

    IDLE = 0
    MOVING = 1
    PAUSED = 2
    ESTOP = 3
    WATCHDOG = 4


class ProtocolError(ScdmError):
    """A frame or payload that does not follow the protocol.

    Attributes:
        code: the NAK error code a device answers it with.
    """

    def __init__(self, code: ErrorCode, message: str) -> None:
        super().__init__(message)
        self.code = code


def seq_newer(seq: int, last: int) -> bool:
    """Whether ``seq`` comes after ``last`` in sequence-number arithmetic (RFC 1982).

    The counter wraps at 65536, so "newer" means 1 to 32767 steps ahead of
    ``last``; the same number or one up to 32768 steps behind is old. A frame
    duplicated by the line arrives well within that window.
    """
    return 0 < (seq - last) % SEQ_MODULUS < SEQ_MODULUS // 2


def crc16_ccitt(data: bytes | bytearray | memoryview, *, initial: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data`` ("123456789" gives 0x29B1).

    :func:`binascii.crc_hqx` is this CRC (polynomial 0x1021, MSB first, no
    reflection, no final XOR) computed in C, given the initial value: a
    166-byte frame costs 0.6 us against 16 us for the table-driven loop in
    Python it replaces (measured), on every frame in both directions.
    """
    return binascii.crc_hqx(data, initial)


@dataclasses.dataclass(frozen=True)
class Frame:
    """One well-formed frame: its sequence number, command code, raw payload and connection id."""

    seq: int
    command: int
    payload: bytes
    conn: int = NO_CONNECTION


@dataclasses.dataclass(frozen=True)
class BadFrame:
    """Bytes the decoder threw away: a frame with a bad CRC, or noise before a frame.

    Attributes:
        seq: the (untrusted) sequence number of a bad-CRC frame, else None.
        reason: what was wrong.
        size: bytes discarded.
        conn: the (untrusted) connection id of a bad-CRC frame, else None.
    """

    seq: int | None
    reason: str
    size: int
    conn: int | None = None


def encode_frame(
    *, seq: int, command: int, payload: bytes = b"", conn: int = NO_CONNECTION
) -> bytes:
    """Frame ``payload`` with start bytes, length, connection id, sequence number, command, CRC."""
    if not 0 <= seq <= 0xFFFF:
        raise ValueError(f"sequence number {seq} is outside 0..65535")
    if not 0 <= conn < CONN_MODULUS:
        raise ValueError(f"connection id {conn} is outside 0..{CONN_MODULUS - 1}")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = HEADER.pack(len(payload), conn, seq, command) + payload
    return SOF + body + CRC.pack(crc16_ccitt(body))


def decode_frame(data: bytes) -> Frame:
    """Decode exactly one complete frame.

    Raises:
        ProtocolError: no start bytes, a length that disagrees with the data
            or exceeds the maximum, or a CRC mismatch.
    """
    if data[:2] != SOF:
        raise ProtocolError(ErrorCode.BAD_LENGTH, "frame does not start with 0xA5 0x5A")
    if len(data) < OVERHEAD:
        raise ProtocolError(ErrorCode.BAD_LENGTH, f"frame of {len(data)} bytes is too short")
    length, conn, seq, command = HEADER.unpack_from(data, 2)
    if length > MAX_PAYLOAD or len(data) != OVERHEAD + length:
        raise ProtocolError(
            ErrorCode.BAD_LENGTH,
            f"length field {length} does not fit a frame of {len(data)} bytes",
        )
    body = data[2 : 2 + HEADER.size + length]
    (crc,) = CRC.unpack_from(data, 2 + HEADER.size + length)
    if crc != crc16_ccitt(body):
        raise ProtocolError(ErrorCode.BAD_CRC, f"CRC mismatch in frame with seq {seq}")
    return Frame(seq=seq, command=command, payload=bytes(body[HEADER.size :]), conn=conn)


@dataclasses.dataclass(eq=False)
class _Candidate:
    """A start of frame seen in the stream, judged once its bytes are in.

    ``state`` is "header" (waiting for LEN, CONN, SEQ, CMD), "body" (waiting for
    the rest of the frame), "ok" or "bad"; ``need`` is the stream offset its
    next judgement waits for.
    """

    pos: int
    need: int
    state: str = "header"
    seq: int | None = None
    conn: int | None = None
    reason: str = ""
    frame: Frame | None = None


class FrameDecoder:
    """Stream decoder: feed it bytes as they arrive, get frames and discarded garbage.

    Every start-of-frame (``A5 5A``) in the stream is a candidate, found by one
    scan of the bytes and judged exactly once when all the bytes its length
    field claims have arrived: at most one CRC per candidate, over at most
    :data:`MAX_FRAME` bytes, and no byte is scanned twice. Line noise made of
    start bytes and long length fields (``A5 5A 0B 04`` repeated) therefore
    costs time in proportion to its length, not to its square, and does not
    hold up the frames behind it. A corrupted length field cannot stall the
    stream: the earliest complete candidate with a good CRC wins, and every
    byte before it (an incomplete frame included) is discarded.

    Attributes:
        crc_checks: CRCs computed so far (the decoder's work, for tests).
        crc_bytes: bytes those CRCs covered.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._base = 0  # stream offset of _buffer[0]
        self._searched = 0  # every start of frame before this stream offset is a candidate
        self._candidates: deque[_Candidate] = deque()  # by position, unconsumed
        self._waiting: list[tuple[int, int, _Candidate]] = []  # heap by the offset awaited
        self._valid: list[tuple[int, int, _Candidate]] = []  # heap by position
        self._serial = 0  # heap tie-breaker
        self.crc_checks = 0
        self.crc_bytes = 0

    def feed(self, data: bytes) -> list[Frame | BadFrame]:
        """Add received bytes; return the frames (and bad frames) now complete, in order."""
        self._buffer += data
        self._find_starts()
        self._judge()
        return self._emit()

    @property
    def _end(self) -> int:
        return self._base + len(self._buffer)

    def _find_starts(self) -> None:
        buf, base = self._buffer, self._base
        index = max(self._searched - base, 0)
        while True:
            index = buf.find(SOF, index)
            if index < 0:
                break
            pos = base + index
            candidate = _Candidate(pos=pos, need=pos + 2 + HEADER.size)
            self._candidates.append(candidate)
            self._wait(candidate)
            index += 1
        # The last byte may be the first half of a start of frame: search it again.
        self._searched = max(self._searched, self._end - 1)

    def _wait(self, candidate: _Candidate) -> None:
        self._serial += 1
        heapq.heappush(self._waiting, (candidate.need, self._serial, candidate))

    def _judge(self) -> None:
        """Judge every candidate whose awaited bytes have arrived (each one once per stage)."""
        end = self._end
        while self._waiting and self._waiting[0][0] <= end:
            _, _, candidate = heapq.heappop(self._waiting)
            if candidate.pos < self._base:  # inside a frame already delivered
                continue
            offset = candidate.pos - self._base
            if candidate.state == "header":
                length, conn, seq, _ = HEADER.unpack_from(self._buffer, offset + 2)
                candidate.conn, candidate.seq = conn, seq
                if length > MAX_PAYLOAD:
                    candidate.state, candidate.reason = "bad", "length beyond maximum"
                    candidate.seq = candidate.conn = None
                    continue
                candidate.state, candidate.need = "body", candidate.pos + OVERHEAD + length
                if candidate.need > end:
                    self._wait(candidate)
                    continue
            self._check(candidate, offset)

    def _check(self, candidate: _Candidate, offset: int) -> None:
        """The one CRC of a candidate whose bytes are all in."""
        size = candidate.need - candidate.pos
        self.crc_checks += 1
        self.crc_bytes += size - len(SOF) - CRC.size
        with memoryview(self._buffer) as view:
            body = view[offset + 2 : offset + size - CRC.size]
            good = crc16_ccitt(body) == CRC.unpack_from(view, offset + size - CRC.size)[0]
            frame = bytes(body) if good else b""
            body.release()
        if not good:
            candidate.state, candidate.reason = "bad", "bad CRC"
            return
        _, conn, seq, command = HEADER.unpack_from(frame)
        candidate.state = "ok"
        candidate.frame = Frame(seq=seq, command=command, payload=frame[HEADER.size :], conn=conn)
        self._serial += 1
        heapq.heappush(self._valid, (candidate.pos, self._serial, candidate))

    def _emit(self) -> list[Frame | BadFrame]:
        out: list[Frame | BadFrame] = []
        while self._valid:
            _, _, first = heapq.heappop(self._valid)
            if first.pos < self._base:  # inside a frame already delivered
                continue
            self._discard(first.pos, out)
            assert first.frame is not None
            out.append(first.frame)
            self._drop(first.need)
            while self._candidates and self._candidates[0].pos < self._base:
                self._candidates.popleft()  # start bytes inside the frame: part of it
        # No valid frame waits: what lies before the first undecided candidate is garbage.
        candidates = self._candidates
        while candidates and candidates[0].state == "bad":
            self._discard(candidates[1].pos if len(candidates) > 1 else self._searched, out)
        if candidates:
            self._discard(candidates[0].pos, out)
        else:  # keep a last byte that may be the first half of a start of frame
            self._discard(self._end - (self._buffer[-1:] == SOF[:1]), out)
        return out

    def _discard(self, until: int, out: list[Frame | BadFrame]) -> None:
        """Throw away the bytes before stream offset ``until``, saying what they were."""
        while self._base < until:
            head = self._candidates[0] if self._candidates else None
            if head is None or head.pos >= until:
                out.append(BadFrame(None, "noise before start bytes", until - self._base))
                self._drop(until)
                return
            if head.pos > self._base:
                out.append(BadFrame(None, "noise before start bytes", head.pos - self._base))
                self._drop(head.pos)
                continue
            self._candidates.popleft()
            nxt = self._candidates[0].pos if self._candidates else until
            size = min(nxt, until) - self._base
            if head.state == "bad":
                out.append(BadFrame(head.seq, head.reason, size, head.conn))
            else:
                reason = "incomplete frame overtaken by a valid one"
                out.append(BadFrame(None, reason, size))
            self._drop(self._base + size)

    def _drop(self, until: int) -> None:
        del self._buffer[: until - self._base]
        self._base = until


# Messages ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Empty:
    """A message with no payload."""

    COMMAND: ClassVar[Command]

    def encode_payload(self) -> bytes:
        return b""

    @classmethod
    def decode_payload(cls, payload: bytes) -> _Empty:
        _expect_size(cls.COMMAND, payload, 0)
        return cls()


@dataclasses.dataclass(frozen=True)
class Hello:
    """Host introduces itself with its protocol version; the device answers HelloReply."""

    COMMAND: ClassVar[Command] = Command.HELLO
    version: int = PROTOCOL_VERSION

    def encode_payload(self) -> bytes:
        return struct.pack("<B", self.version)

    @classmethod
    def decode_payload(cls, payload: bytes) -> Hello:
        _expect_size(cls.COMMAND, payload, 1)
        return cls(version=payload[0])


@dataclasses.dataclass(frozen=True)
class SetTargets:
    """Cable lengths and drum angle to reach ``duration_us`` after receipt.

    Attributes:
        target_id: the trajectory sample, echoed in telemetry.
        duration_us: time to reach the targets (microseconds).
        lengths_um: cable lengths (micrometres, int32 each).
        drum_urad: drum angle (microradians, int32).
    """

    COMMAND: ClassVar[Command] = Command.SET_TARGETS
    target_id: int
    duration_us: int
    lengths_um: tuple[int, ...]
    drum_urad: int

    def encode_payload(self) -> bytes:
        n = len(self.lengths_um)
        if n > MAX_ACTUATORS:
            raise ValueError(f"{n} cables exceed the protocol's {MAX_ACTUATORS}")
        return struct.pack(
            f"<IIB{n}ii", self.target_id, self.duration_us, n, *self.lengths_um, self.drum_urad
        )

    @classmethod
    def decode_payload(cls, payload: bytes) -> SetTargets:
        n = _counted(cls.COMMAND, payload, offset=8, fixed=13)
        target_id, duration_us, _, *values = struct.unpack(f"<IIB{n}ii", payload)
        return cls(target_id, duration_us, tuple(values[:n]), values[n])


class Heartbeat(_Empty):
    """Keeps the device watchdog fed when there is nothing else to send."""

    COMMAND = Command.HEARTBEAT


class Pause(_Empty):
    """Hold the current position; targets are refused until Resume."""

    COMMAND = Command.PAUSE


class Resume(_Empty):
    """Accept targets again after Pause."""

    COMMAND = Command.RESUME


class EStop(_Empty):
    """Stop all motors at once; latched until Reset."""

    COMMAND = Command.ESTOP


@dataclasses.dataclass(frozen=True)
class Reset:
    """Release latched stop number ``latch``; the device becomes idle.

    The device counts its latched stops (e-stops and watchdog trips) and
    reports the number of the latest in telemetry. A RESET releases a latch
    only if it names that number, so a RESET written before the host saw a
    newer stop (or one the line duplicated) cannot release it: the host
    reads the latch, then names it, and the release is the device's ACK.
    """

    COMMAND: ClassVar[Command] = Command.RESET
    latch: int

    def encode_payload(self) -> bytes:
        return struct.pack("<I", self.latch)

    @classmethod
    def decode_payload(cls, payload: bytes) -> Reset:
        _expect_size(cls.COMMAND, payload, 4)
        return cls(latch=struct.unpack("<I", payload)[0])


class GetTelemetry(_Empty):
    """Ask for a DeviceTelemetry reply."""

    COMMAND = Command.GET_TELEMETRY


@dataclasses.dataclass(frozen=True)
class Ack:
    """The command was accepted; ``state`` is the device state after it."""

    COMMAND: ClassVar[Command] = Command.ACK
    state: int

    def encode_payload(self) -> bytes:
        return struct.pack("<B", self.state)

    @classmethod
    def decode_payload(cls, payload: bytes) -> Ack:
        _expect_size(cls.COMMAND, payload, 1)
        return cls(state=payload[0])


@dataclasses.dataclass(frozen=True)
class Nak:
    """The command was refused with ``code`` (an ErrorCode); ``state`` as in Ack."""

    COMMAND: ClassVar[Command] = Command.NAK
    code: int
    state: int

    def encode_payload(self) -> bytes:
        return struct.pack("<BB", self.code, self.state)

    @classmethod
    def decode_payload(cls, payload: bytes) -> Nak:
        _expect_size(cls.COMMAND, payload, 2)
        return cls(code=payload[0], state=payload[1])

    @property
    def reason(self) -> str:
        """The error code's name, or the raw number if unknown."""
        try:
            return ErrorCode(self.code).name
        except ValueError:
            return f"error code {self.code}"


@dataclasses.dataclass(frozen=True)
class HelloReply:
    """The device's protocol version, cable count and drum count (0 or 1)."""

    COMMAND: ClassVar[Command] = Command.HELLO_REPLY
    version: int
    n_cables: int
    n_drums: int

    def encode_payload(self) -> bytes:
        return struct.pack("<BBB", self.version, self.n_cables, self.n_drums)

    @classmethod
    def decode_payload(cls, payload: bytes) -> HelloReply:
        _expect_size(cls.COMMAND, payload, 3)
        return cls(*struct.unpack("<BBB", payload))


@dataclasses.dataclass(frozen=True)
class DeviceTelemetry:
    """Measured actuator positions.

    Attributes:
        state: DeviceState.
        fault: the ErrorCode of the latched stop, 0 if none.
        latch: the number of the device's latest latched stop (0 before any); a
            Reset must name it to release the stop.
        last_target_id: target_id of the last accepted SetTargets.
        time_ms: device clock (milliseconds, wraps at 2^32).
        lengths_um: measured cable lengths (micrometres).
        drum_urad: measured drum angle (microradians).
    """

    COMMAND: ClassVar[Command] = Command.TELEMETRY
    state: int
    fault: int
    latch: int
    last_target_id: int
    time_ms: int
    lengths_um: tuple[int, ...]
    drum_urad: int

    def encode_payload(self) -> bytes:
        n = len(self.lengths_um)
        return struct.pack(
            f"<BBIIIB{n}ii",
            self.state,
            self.fault,
            self.latch,
            self.last_target_id,
            self.time_ms,
            n,
            *self.lengths_um,
            self.drum_urad,
        )

    @classmethod
    def decode_payload(cls, payload: bytes) -> DeviceTelemetry:
        n = _counted(cls.COMMAND, payload, offset=14, fixed=19)
        state, fault, latch, last, time_ms, _, *values = struct.unpack(f"<BBIIIB{n}ii", payload)
        return cls(state, fault, latch, last, time_ms, tuple(values[:n]), values[n])


Message = (
    Hello
    | SetTargets
    | Heartbeat
    | Pause
    | Resume
    | EStop
    | Reset
    | GetTelemetry
    | Ack
    | Nak
    | HelloReply
    | DeviceTelemetry
)

MESSAGE_TYPES: dict[int, type] = {
    m.COMMAND: m
    for m in (
        Hello,
        SetTargets,
        Heartbeat,
        Pause,
        Resume,
        EStop,
        Reset,
        GetTelemetry,
        Ack,
        Nak,
        HelloReply,
        DeviceTelemetry,
    )
}


def _expect_size(command: Command, payload: bytes, size: int) -> None:
    if len(payload) != size:
        raise ProtocolError(
            ErrorCode.BAD_LENGTH,
            f"{command.name} payload is {len(payload)} bytes, expected {size}",
        )


def _counted(command: Command, payload: bytes, *, offset: int, fixed: int) -> int:
    """The cable count at ``offset``, checked against the payload size (fixed + 4 n)."""
    if len(payload) < fixed:
        raise ProtocolError(
            ErrorCode.BAD_LENGTH, f"{command.name} payload of {len(payload)} bytes is too short"
        )
    n = payload[offset]
    _expect_size(command, payload, fixed + 4 * n)
    return n


def encode_message(message: Message, *, seq: int, conn: int = NO_CONNECTION) -> bytes:
    """A complete frame carrying ``message`` in connection ``conn``."""
    return encode_frame(
        seq=seq, command=message.COMMAND, payload=message.encode_payload(), conn=conn
    )


def decode_message(frame: Frame) -> Message:
    """The message in a frame.

    Raises:
        ProtocolError: unknown command or a payload of the wrong size.
    """
    kind = MESSAGE_TYPES.get(frame.command)
    if kind is None:
        raise ProtocolError(ErrorCode.UNKNOWN_COMMAND, f"unknown command 0x{frame.command:02X}")
    return kind.decode_payload(frame.payload)


def set_targets_frame_size(n_cables: int) -> int:
    """Bytes on the wire of one SetTargets frame for ``n_cables``."""
    return OVERHEAD + 13 + 4 * n_cables


def telemetry_frame_size(n_cables: int) -> int:
    """Bytes on the wire of one Telemetry frame for ``n_cables``."""
    return OVERHEAD + 19 + 4 * n_cables


ACK_FRAME_SIZE = OVERHEAD + 1
NAK_FRAME_SIZE = OVERHEAD + 2
