"""Binary framed protocol between the host and the actuator controller (docs/protocol.md).

A frame is::

    SOF (0xA5 0x5A) | LEN u16 | SEQ u16 | CMD u8 | PAYLOAD (LEN bytes) | CRC u16

All integers are little-endian. The CRC is CRC-16/CCITT-FALSE (polynomial
0x1021, initial value 0xFFFF, no reflection, no final XOR) over LEN, SEQ, CMD
and PAYLOAD. Every host command gets exactly one reply echoing its SEQ, so the
host can match replies, retry a lost exchange with the same SEQ and let the
device answer a repeat from its cache instead of acting twice.
"""

from __future__ import annotations

import binascii
import dataclasses
import enum
import struct
from typing import ClassVar

from scdm.errors import ScdmError

SOF = b"\xa5\x5a"
PROTOCOL_VERSION = 1
HEADER = struct.Struct("<HHB")  # LEN, SEQ, CMD
CRC = struct.Struct("<H")
OVERHEAD = len(SOF) + HEADER.size + CRC.size
MAX_ACTUATORS = 255
MAX_PAYLOAD = 15 + 4 * MAX_ACTUATORS  # the largest message, telemetry of 255 cables
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
SEQ_MODULUS = 0x10000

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


def crc16_ccitt(data: bytes, *, initial: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data`` ("123456789" gives 0x29B1).

    :func:`binascii.crc_hqx` is this CRC (polynomial 0x1021, MSB first, no
    reflection, no final XOR) computed in C, given the initial value: a
    166-byte frame costs 0.6 us against 16 us for the table-driven loop in
    Python it replaces (measured), on every frame in both directions.
    """
    return binascii.crc_hqx(data, initial)


@dataclasses.dataclass(frozen=True)
class Frame:
    """One well-formed frame: its sequence number, command code and raw payload."""

    seq: int
    command: int
    payload: bytes


@dataclasses.dataclass(frozen=True)
class BadFrame:
    """Bytes the decoder threw away: a frame with a bad CRC, or noise before a frame.

    Attributes:
        seq: the (untrusted) sequence number of a bad-CRC frame, else None.
        reason: what was wrong.
        size: bytes discarded.
    """

    seq: int | None
    reason: str
    size: int


def encode_frame(*, seq: int, command: int, payload: bytes = b"") -> bytes:
    """Frame ``payload`` with start bytes, length, sequence number, command and CRC."""
    if not 0 <= seq <= 0xFFFF:
        raise ValueError(f"sequence number {seq} is outside 0..65535")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = HEADER.pack(len(payload), seq, command) + payload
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
    length, seq, command = HEADER.unpack_from(data, 2)
    if length > MAX_PAYLOAD or len(data) != OVERHEAD + length:
        raise ProtocolError(
            ErrorCode.BAD_LENGTH,
            f"length field {length} does not fit a frame of {len(data)} bytes",
        )
    body = data[2 : 2 + HEADER.size + length]
    (crc,) = CRC.unpack_from(data, 2 + HEADER.size + length)
    if crc != crc16_ccitt(body):
        raise ProtocolError(ErrorCode.BAD_CRC, f"CRC mismatch in frame with seq {seq}")
    return Frame(seq=seq, command=command, payload=bytes(body[HEADER.size :]))


class FrameDecoder:
    """Stream decoder: feed it bytes as they arrive, get frames and discarded garbage.

    It resynchronises after noise or corruption by searching for the next
    start bytes. A corrupted length field cannot stall it: while the frame at
    the front is incomplete, a later frame that is complete and passes its
    CRC wins and the bytes before it are discarded.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()

    def feed(self, data: bytes) -> list[Frame | BadFrame]:
        """Add received bytes; return the frames (and bad frames) now complete, in order."""
        self._buffer += data
        out: list[Frame | BadFrame] = []
        while True:
            event = self._next()
            if event is None:
                return out
            out.append(event)

    def _next(self) -> Frame | BadFrame | None:
        buf = self._buffer
        start = buf.find(SOF)
        if start < 0:
            keep = 1 if buf[-1:] == SOF[:1] else 0
            dropped = len(buf) - keep
            del buf[: len(buf) - keep]
            return BadFrame(None, "noise without start bytes", dropped) if dropped else None
        if start > 0:
            del buf[:start]
            return BadFrame(None, "noise before start bytes", start)
        status, frame, seq = self._try_at(0)
        if status == "ok":
            assert frame is not None
            del buf[: OVERHEAD + len(frame.payload)]
            return frame
        if status == "bad":
            del buf[:1]
            reason = "bad CRC" if seq is not None else "length beyond maximum"
            return BadFrame(seq, reason, 1)
        later = self._later_valid_frame()
        if later is None:
            return None
        del buf[:later]
        return BadFrame(None, "incomplete frame overtaken by a valid one", later)

    def _try_at(self, pos: int) -> tuple[str, Frame | None, int | None]:
        """Parse a frame at ``pos``: ("ok", frame, seq), ("bad", None, seq) or ("short", ...)."""
        buf = self._buffer
        if len(buf) - pos < 2 + HEADER.size:
            return "short", None, None
        length, seq, _ = HEADER.unpack_from(buf, pos + 2)
        if length > MAX_PAYLOAD:
            return "bad", None, None
        end = pos + OVERHEAD + length
        if len(buf) < end:
            return "short", None, seq
        try:
            return "ok", decode_frame(bytes(buf[pos:end])), seq
        except ProtocolError:
            return "bad", None, seq

    def _later_valid_frame(self) -> int | None:
        pos = self._buffer.find(SOF, 1)
        while pos > 0:
            if self._try_at(pos)[0] == "ok":
                return pos
            pos = self._buffer.find(SOF, pos + 1)
        return None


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


class Reset(_Empty):
    """Clear a latched e-stop or watchdog trip; the device becomes idle."""

    COMMAND = Command.RESET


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
        last_target_id: target_id of the last accepted SetTargets.
        time_ms: device clock (milliseconds, wraps at 2^32).
        lengths_um: measured cable lengths (micrometres).
        drum_urad: measured drum angle (microradians).
    """

    COMMAND: ClassVar[Command] = Command.TELEMETRY
    state: int
    fault: int
    last_target_id: int
    time_ms: int
    lengths_um: tuple[int, ...]
    drum_urad: int

    def encode_payload(self) -> bytes:
        n = len(self.lengths_um)
        return struct.pack(
            f"<BBIIB{n}ii",
            self.state,
            self.fault,
            self.last_target_id,
            self.time_ms,
            n,
            *self.lengths_um,
            self.drum_urad,
        )

    @classmethod
    def decode_payload(cls, payload: bytes) -> DeviceTelemetry:
        n = _counted(cls.COMMAND, payload, offset=10, fixed=15)
        state, fault, last, time_ms, _, *values = struct.unpack(f"<BBIIB{n}ii", payload)
        return cls(state, fault, last, time_ms, tuple(values[:n]), values[n])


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


def encode_message(message: Message, *, seq: int) -> bytes:
    """A complete frame carrying ``message``."""
    return encode_frame(seq=seq, command=message.COMMAND, payload=message.encode_payload())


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
    return OVERHEAD + 15 + 4 * n_cables


ACK_FRAME_SIZE = OVERHEAD + 1
NAK_FRAME_SIZE = OVERHEAD + 2
