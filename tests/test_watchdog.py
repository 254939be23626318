"""The device's own safety over a real pty: watchdog arming, sessions, ranges, stale frames.

A raw pyserial client writes exactly the frames a test wants (sequence numbers
included) to the device emulator, which is the reference for the firmware.
"""

from __future__ import annotations

import functools
import signal
import time

import numpy as np
import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from benchmarks.processes import start_device_process, start_streaming_host
from scdm.hardware.cables import CableGeometry
from scdm.hardware.emulator import DeviceEmulator, cable_travel
from scdm.hardware.protocol import (
    MAX_DURATION_US,
    WATCHDOG_TIMEOUT,
    Ack,
    DeviceState,
    ErrorCode,
    EStop,
    Frame,
    FrameDecoder,
    Heartbeat,
    Hello,
    HelloReply,
    Message,
    Nak,
    Pause,
    Reset,
    SetTargets,
    decode_message,
    encode_frame,
    encode_message,
    seq_newer,
    set_targets_frame_size,
)
from scdm.hardware.serial import SerialController
from tests import _helpers as helpers

LINKS = 4


class Raw:
    """A bare protocol client on the emulator's pty: frames in, frames out, nothing hidden.

    Its frames carry connection id ``conn`` unless a call names another.
    """

    def __init__(self, port: str, conn: int = 0x5C0DE001) -> None:
        self.port = serial.Serial(port, timeout=0.005)
        self.decoder = FrameDecoder()
        self.conn = conn

    def write(self, data: bytes) -> None:
        self.port.write(data)

    def send(self, message: Message, seq: int, conn: int | None = None) -> None:
        self.write(encode_message(message, seq=seq, conn=self.conn if conn is None else conn))

    def replies(self, wait: float = 0.05) -> list[Frame]:
        """Every valid frame that arrives within ``wait`` s."""
        end, out = time.monotonic() + wait, []
        while time.monotonic() < end:
            data = self.port.read(max(1, self.port.in_waiting))
            out += [e for e in self.decoder.feed(data) if isinstance(e, Frame)]
        return out

    def ask(
        self, message: Message, seq: int, wait: float = 0.5, conn: int | None = None
    ) -> Message | None:
        """Send; the reply echoing ``seq`` and the connection, None if none in ``wait`` s."""
        conn = self.conn if conn is None else conn
        self.send(message, seq, conn)
        end = time.monotonic() + wait
        while time.monotonic() < end:
            for frame in self.replies(0.01):
                if frame.seq == seq and frame.conn == conn:
                    return decode_message(frame)
        return None

    def close(self) -> None:
        self.port.close()


@pytest.fixture()
def device():
    with DeviceEmulator(n_links=LINKS, watchdog_timeout=0.3) as emulator:
        yield emulator


@pytest.fixture()
def raw(device: DeviceEmulator):
    client = Raw(device.port)
    yield client
    client.close()


def move(device: DeviceEmulator, target_id: int, *, by: float, seconds: float) -> SetTargets:
    """A SetTargets shifting every cable by ``by`` mm from the device's goal over ``seconds``."""
    goal = device.actuators.goal
    lengths = tuple(int(v) for v in np.rint((goal[:-1] + by) * 1e3))
    return SetTargets(target_id, round(seconds * 1e6), lengths, int(np.rint(goal[-1] * 1e6)))


wait_for = functools.partial(helpers.wait_for, interval=0.002)
"""Polls every 2 ms: the device's stop times are checked to 50 ms."""


# -- watchdog ------------------------------------------------------------------------------


def test_watchdog_is_rearmed_after_a_trip_and_a_reset(device: DeviceEmulator, raw: Raw) -> None:
    assert not device.armed  # nothing can move yet: no session
    assert isinstance(raw.ask(Hello(), 1), HelloReply) and device.armed
    seq = 2
    for trip in (1, 2, 3):
        assert raw.ask(move(device, trip, by=3.0, seconds=2.0), seq) == Ack(DeviceState.MOVING)
        seq += 1
        assert wait_for(lambda: device.actuators.moving, 0.5)
        quiet_from = time.monotonic()
        assert wait_for(lambda: device.state == DeviceState.WATCHDOG, 1.0), f"trip {trip}"
        stopped = device.stopped_at
        assert stopped is not None and stopped - quiet_from <= 0.3 + 0.1
        assert np.all(device.actuators.velocities == 0.0)
        assert device.armed and device.stats.watchdog_trips == trip
        reply = raw.ask(move(device, 99, by=1.0, seconds=1.0), seq)
        assert reply == Nak(ErrorCode.WATCHDOG_TRIPPED, DeviceState.WATCHDOG)
        seq += 1
        assert raw.ask(Reset(device.latch), seq) == Ack(DeviceState.IDLE)  # re-arms, never disarms
        seq += 1
        assert device.armed


def test_watchdog_is_rearmed_after_an_estop_and_a_reset(device: DeviceEmulator, raw: Raw) -> None:
    assert isinstance(raw.ask(Hello(), 7), HelloReply)
    assert raw.ask(EStop(), 8) == Ack(DeviceState.ESTOP)
    assert raw.ask(Reset(device.latch), 9) == Ack(DeviceState.IDLE)
    assert raw.ask(move(device, 1, by=3.0, seconds=2.0), 10) == Ack(DeviceState.MOVING)
    assert wait_for(lambda: device.state == DeviceState.WATCHDOG, 1.0)
    assert np.all(device.actuators.velocities == 0.0)


def test_nothing_moves_before_hello(device: DeviceEmulator, raw: Raw) -> None:
    target = move(device, 1, by=2.0, seconds=1.0)
    assert raw.ask(target, 1) == Nak(ErrorCode.NO_SESSION, DeviceState.IDLE)
    assert raw.ask(Pause(), 2) == Nak(ErrorCode.NO_SESSION, DeviceState.IDLE)
    assert raw.ask(Reset(0), 3) == Nak(ErrorCode.NO_SESSION, DeviceState.IDLE)
    assert raw.ask(Heartbeat(), 4) == Ack(DeviceState.IDLE)  # harmless commands are answered
    time.sleep(0.05)
    assert device.stats.targets == 0 and not device.actuators.moving
    # ESTOP needs no session: a stop always stops.
    assert raw.ask(EStop(), 5) == Ack(DeviceState.ESTOP)
    assert isinstance(raw.ask(Hello(), 6), HelloReply)
    assert device.state == DeviceState.ESTOP  # HELLO does not clear an e-stop
    assert raw.ask(Reset(device.latch), 7) == Ack(DeviceState.IDLE)
    assert raw.ask(target, 8) == Ack(DeviceState.MOVING)  # the same target, in a session


# -- ranges --------------------------------------------------------------------------------


def test_out_of_range_targets_are_refused(device: DeviceEmulator, raw: Raw) -> None:
    assert isinstance(raw.ask(Hello(), 1), HelloReply)
    n = 3 * LINKS
    shortest, longest = cable_travel(device.geometry, LINKS)
    straight = device.actuators.goal[:-1]
    far = [
        SetTargets(1, 20_000, (2**31 - 1,) * n, 0),
        SetTargets(2, 0, (-(2**31),) * n, -(2**31)),
        move(device, 3, by=0.5, seconds=0.0),  # a jump with no time to make it
        move(device, 4, by=1.0, seconds=MAX_DURATION_US * 1e-6 + 1.0),  # beyond 60 s
        move(device, 5, by=10.0, seconds=0.02),  # 500 mm/s, ten times the speed limit
        SetTargets(6, 10_000_000, tuple(int(v) for v in np.rint((longest + 0.01) * 1e3)), 0),
        SetTargets(7, 10_000_000, tuple(int(v) for v in np.rint((shortest - 0.01) * 1e3)), 0),
        SetTargets(8, 20_000, tuple(int(v) for v in np.rint(straight * 1e3)), 1_000_000),  # drum
    ]
    for k, target in enumerate(far):
        assert raw.ask(target, 10 + k) == Nak(ErrorCode.OUT_OF_RANGE, DeviceState.IDLE), target
    time.sleep(0.05)
    assert device.stats.out_of_range == len(far) and device.stats.targets == 0
    assert not device.actuators.moving
    ok = move(device, 9, by=0.5, seconds=0.02)  # 25 mm/s: within every bound
    assert raw.ask(ok, 30) == Ack(DeviceState.MOVING)


def test_travel_bound_holds_every_reachable_length() -> None:
    """Every cable length reachable within the joint limit is inside cable_travel."""
    from scdm.hardware.cables import joint_angles_to_cable_lengths

    geometry = CableGeometry(radius=18.0, h_before=8.0, h_after=12.0, stagger_deg=17.0)
    rng = np.random.default_rng()
    limit = geometry.joint_limit
    angles = rng.uniform(-limit, limit, size=(4000, 5, 2))
    angles[:200] = np.sign(angles[:200]) * limit  # the corners too
    lengths = joint_angles_to_cable_lengths(angles, geometry=geometry)
    shortest, longest = cable_travel(geometry, 5)
    assert np.all(lengths >= shortest) and np.all(lengths <= longest)


@given(
    by=st.floats(-60.0, 60.0),
    drum=st.floats(-3.0, 3.0),
    duration_us=st.integers(0, 2 * MAX_DURATION_US),
)
def test_accepted_targets_are_within_travel_and_speed(
    by: float, drum: float, duration_us: int
) -> None:
    device = DeviceEmulator(n_links=2)
    try:
        device.respond(Frame(1, Hello.COMMAND, Hello().encode_payload(), conn=7))
        start = device.actuators.goal
        target = start + np.append(np.full(6, by), drum)
        message = SetTargets(
            1, duration_us, tuple(int(v) for v in np.rint(target[:-1] * 1e3)), round(drum * 1e6)
        )
        reply = device.respond(Frame(2, SetTargets.COMMAND, message.encode_payload(), conn=7))
        shortest, longest = cable_travel(device.geometry, 2)
        goal = device.actuators.goal
        if reply == Ack(DeviceState.MOVING):
            assert 1_000 <= duration_us <= MAX_DURATION_US
            assert np.all(goal[:-1] >= shortest - 1e-3) and np.all(goal[:-1] <= longest + 1e-3)
            limits = device.geometry.actuator_speed_limits(2)
            assert np.all(np.abs(goal - start) <= limits * (duration_us * 1e-6 + 0.05) + 1e-6)
        else:
            assert reply == Nak(ErrorCode.OUT_OF_RANGE, DeviceState.IDLE)
            np.testing.assert_array_equal(goal, start)
    finally:
        device.stop()


# -- sequence numbers ----------------------------------------------------------------------


@given(last=st.integers(0, 0xFFFF), ahead=st.integers(1, 0x7FFF))
def test_sequence_arithmetic_wraps(last: int, ahead: int) -> None:
    later = (last + ahead) % 0x10000
    assert seq_newer(later, last) and not seq_newer(last, later)
    assert not seq_newer(last, last)


def test_replayed_old_frames_are_ignored(device: DeviceEmulator, raw: Raw) -> None:
    # Start near the wrap so the sequence runs 65534, 65535, 0, 1, ...
    assert isinstance(raw.ask(Hello(), 65533), HelloReply)
    first = move(device, 1, by=1.0, seconds=0.5)
    assert raw.ask(first, 65534) == Ack(DeviceState.MOVING)
    assert raw.ask(Heartbeat(), 65535) == Ack(DeviceState.MOVING)
    lengths = tuple(int(v) for v in np.rint(device.actuators.goal[:-1] * 1e3 - 1e3))
    back = SetTargets(2, 500_000, lengths, 0)
    assert raw.ask(back, 0) == Ack(DeviceState.MOVING)
    goal = device.actuators.goal
    targets = device.stats.targets
    assert raw.ask(first, 65534, wait=0.1) is None  # older than 0: no reply, not acted on
    assert device.stats.stale == 1 and device.stats.targets == targets
    np.testing.assert_array_equal(device.actuators.goal, goal)
    # A replayed RESET cannot clear an e-stop latched after it.
    assert raw.ask(Reset(device.latch), 1) == Ack(DeviceState.IDLE)
    assert raw.ask(EStop(), 2) == Ack(DeviceState.ESTOP)
    assert raw.ask(Reset(device.latch), 1, wait=0.1) is None
    assert device.state == DeviceState.ESTOP and device.stats.stale == 2
    # A stale ESTOP is still obeyed: stopping is always safe.
    assert raw.ask(Reset(device.latch), 3) == Ack(DeviceState.IDLE)
    assert raw.ask(EStop(), 2) == Ack(DeviceState.ESTOP)
    # A stale frame does not feed the watchdog.
    assert raw.ask(Reset(device.latch), 4) == Ack(DeviceState.IDLE)
    before = device.last_frame_at
    raw.send(Heartbeat(), 3)
    time.sleep(0.05)
    assert device.last_frame_at == before and device.stats.stale == 3


# -- what held (issue 13, item 8) ----------------------------------------------------------


def test_random_bytes_are_never_acted_on(device: DeviceEmulator, raw: Raw) -> None:
    assert isinstance(raw.ask(Hello(), 1), HelloReply)
    rng = np.random.default_rng()
    noise = rng.integers(0, 256, 300_000, dtype=np.uint8).tobytes()
    for start in range(0, len(noise), 4096):
        raw.write(noise[start : start + 4096])
        raw.replies(0.0)  # keep the reply direction drained
        assert raw.ask(Heartbeat(), 2 + start // 4096) is not None  # the watchdog stays fed
    time.sleep(0.05)
    stats = device.stats
    assert stats.targets == 0 and not device.actuators.moving
    assert stats.frames == 1 + len(range(0, len(noise), 4096))  # only ours passed the decoder
    assert stats.bad_frames > 0


def test_no_single_bit_flip_or_truncation_of_a_target_is_acted_on() -> None:
    with DeviceEmulator(n_links=12, watchdog_timeout=5.0) as device:
        raw = Raw(device.port)
        try:
            _flips_and_truncations(device, raw)
        finally:
            raw.close()


def _flips_and_truncations(device: DeviceEmulator, raw: Raw) -> None:
    assert isinstance(raw.ask(Hello(), 1), HelloReply)
    good = encode_message(move(device, 5, by=0.5, seconds=0.5), seq=5, conn=raw.conn)
    flips = 0
    for position in range(len(good)):
        for bit in range(8):
            bad = bytearray(good)
            bad[position] ^= 1 << bit
            raw.write(bytes(bad) + encode_message(Heartbeat(), seq=3, conn=raw.conn))
            flips += 1
        raw.replies(0.0)
    assert flips == 8 * set_targets_frame_size(36) == 8 * 170
    for size in range(1, len(good)):
        raw.write(good[:size])
    raw.write(encode_message(Heartbeat(), seq=4, conn=raw.conn))
    time.sleep(0.1)
    raw.replies(0.05)
    assert device.stats.targets == 0 and not device.actuators.moving
    # The real frame works (a new SEQ: replies to the flipped ones echo seq 5).
    assert raw.ask(decode_message(_frame(good)), 6, wait=2.0) == Ack(DeviceState.MOVING)


def test_malformed_but_crc_valid_frames_are_refused(device: DeviceEmulator, raw: Raw) -> None:
    assert isinstance(raw.ask(Hello(), 1), HelloReply)
    target = move(device, 5, by=0.5, seconds=0.5).encode_payload()
    cases = [
        (
            encode_frame(seq=2, conn=raw.conn, command=SetTargets.COMMAND, payload=target[:-1]),
            ErrorCode.BAD_LENGTH,
        ),
        (
            encode_frame(seq=3, conn=raw.conn, command=SetTargets.COMMAND, payload=target + b"\0"),
            ErrorCode.BAD_LENGTH,
        ),
        (encode_frame(seq=4, conn=raw.conn, command=0x7E, payload=b""), ErrorCode.UNKNOWN_COMMAND),
        (
            encode_frame(seq=5, conn=raw.conn, command=Heartbeat.COMMAND, payload=b"\1"),
            ErrorCode.BAD_LENGTH,
        ),
        (
            encode_message(SetTargets(1, 500_000, (20_000,) * 9, 0), seq=6, conn=raw.conn),
            ErrorCode.WRONG_COUNT,
        ),
        (encode_message(Hello(version=1), seq=7, conn=raw.conn), ErrorCode.BAD_VERSION),
    ]
    for data, code in cases:
        raw.write(data)
        seq = _frame(data).seq
        replies = [f for f in raw.replies(0.1) if f.seq == seq]
        assert [decode_message(f) for f in replies] == [Nak(code, DeviceState.IDLE)]
    assert device.stats.targets == 0 and not device.actuators.moving


def _frame(data: bytes) -> Frame:
    (frame,) = FrameDecoder().feed(data)
    assert isinstance(frame, Frame)
    return frame


# -- processes killed or hung --------------------------------------------------------------


def test_device_stops_within_its_watchdog_time_when_the_host_is_killed() -> None:
    with DeviceEmulator(n_links=4) as device:  # the protocol's 0.5 s watchdog
        host = start_streaming_host(device.port, n_links=4)
        try:
            assert wait_for(lambda: device.actuators.moving, 3.0)
            time.sleep(0.5)
            assert device.state == DeviceState.MOVING and device.actuators.moving
            host.send_signal(signal.SIGKILL)
            killed = time.monotonic()
            host.wait()
            assert wait_for(lambda: device.state == DeviceState.WATCHDOG, 2.0)
            stopped = device.stopped_at
            assert stopped is not None
            assert stopped - device.last_frame_at == pytest.approx(WATCHDOG_TIMEOUT, abs=0.05)
            assert stopped - killed <= WATCHDOG_TIMEOUT + 0.05
            assert np.all(device.actuators.velocities == 0.0)
            held = device.actuators.positions
            time.sleep(0.2)
            np.testing.assert_array_equal(device.actuators.positions, held)
        finally:
            host.kill()
            host.wait()


def test_a_hung_device_is_a_fault_within_a_second() -> None:
    device, port = start_device_process(n_links=4)
    try:
        with SerialController(port=port) as controller:
            controller.connect()
            device.send_signal(signal.SIGSTOP)  # alive, port open, silent
            hung = time.monotonic()
            assert wait_for(lambda: controller.status().state == "fault", 1.0)
            assert time.monotonic() - hung < 1.0
            status = controller.status()
            assert status.reason is not None and "did not answer" in status.reason
            # An e-stop now cannot be confirmed, and the status says so.
            controller.emergency_stop("operator")
            assert wait_for(lambda: controller.status().state != "estop_pending", 1.0)
            status = controller.status()
            assert status.state == "estop_unconfirmed" and status.estop_confirmed_in is None
            assert "E-STOP NOT CONFIRMED" in (status.reason or "")
    finally:
        device.send_signal(signal.SIGCONT)
        device.kill()
        device.wait()
