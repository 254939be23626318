"""Protocol connections (issue 22, item 7): connection ids, monotonic sequence numbers,
latches released only by name, and one host per port.

The device logic is the emulator's (the firmware's reference): fed frame by frame through
``DeviceEmulator.respond`` for the property tests (no clock, no line), and over a real
pseudo-terminal with pyserial for the rest.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import threading
import tty

import numpy as np
import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.processes import start_device_process
from scdm.hardware.emulator import RETIRED_CONNECTIONS, DeviceEmulator
from scdm.hardware.errors import ControllerError, ControllerFault
from scdm.hardware.protocol import (
    NO_CONNECTION,
    Ack,
    DeviceState,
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
    Reset,
    Resume,
    SetTargets,
    encode_message,
    seq_newer,
)
from scdm.hardware.serial import SerialController, SerialLink
from tests.test_watchdog import Raw, move, wait_for

LINKS = 2
LATCHED = (DeviceState.ESTOP, DeviceState.WATCHDOG)


def frame_of(message: Message, *, seq: int, conn: int) -> Frame:
    return Frame(seq=seq, command=message.COMMAND, payload=message.encode_payload(), conn=conn)


@dataclasses.dataclass
class Host:
    """A host's side of one connection: its id and its next sequence number."""

    conn: int
    seq: int

    def frame(self, message: Message) -> Frame:
        self.seq = (self.seq + 1) % 0x10000
        return frame_of(message, seq=self.seq, conn=self.conn)


def snapshot(device: DeviceEmulator) -> tuple:
    """Everything a frame could change on the device."""
    return (
        device.state,
        device.latch,
        device.connection,
        tuple(device.actuators.goal),
        device.stats.targets,
    )


def genuine(kind: str, device: DeviceEmulator) -> Message:
    """The message a well-behaved host sends for ``kind`` now (a RESET names the latch it read)."""
    if kind == "target":
        goal = device.actuators.goal
        lengths = tuple(int(v) for v in np.rint((goal[:-1] + 0.05) * 1e3))
        return SetTargets(1, 500_000, lengths, int(np.rint(goal[-1] * 1e6)))
    messages: dict[str, Message] = {
        "reset": Reset(device.latch),
        "estop": EStop(),
        "heartbeat": Heartbeat(),
        "pause": Pause(),
        "resume": Resume(),
        "telemetry": GetTelemetry(),
        "hello": Hello(),
    }
    return messages[kind]


KINDS = ("target", "reset", "estop", "heartbeat", "pause", "resume", "telemetry", "hello")
steps = st.lists(
    st.one_of(
        st.tuples(st.just("send"), st.sampled_from(KINDS)),
        st.tuples(st.just("old"), st.sampled_from(KINDS)),  # the replaced host goes on
        st.tuples(st.just("dup"), st.integers(0, 10_000)),  # the line repeats a frame
        st.tuples(st.just("connect"), st.integers(1, 2**32 - 1)),  # a new host
    ),
    max_size=40,
)


@settings(max_examples=150, deadline=None)
@given(steps=steps, first_conn=st.integers(1, 2**32 - 1), first_seq=st.integers(0, 0xFFFF))
def test_only_the_current_connections_new_frames_act(
    steps: list[tuple[str, object]], first_conn: int, first_seq: int
) -> None:
    """Random interleavings of two hosts' frames and of frames the line duplicates.

    Invariants: every new frame of the current connection is answered (its sequence numbers
    go on from its HELLO's, never restart); a frame of another connection is refused and
    changes nothing; a duplicate changes nothing (an ESTOP may only stop); a latch is left
    only through a new frame naming it (a RESET with its number) or a new connection's
    HELLO for a watchdog trip, never through a duplicated HELLO or RESET.
    """
    device = DeviceEmulator(n_links=LINKS)
    try:
        current = Host(first_conn, first_seq)
        old: Host | None = None
        seen: set[int] = {first_conn}
        delivered: list[Frame] = []
        hello = current.frame(Hello())
        assert isinstance(device.respond(hello), HelloReply)
        delivered.append(hello)
        for action, arg in steps:
            before = snapshot(device)
            if action == "connect":
                assert isinstance(arg, int)
                if arg in seen:
                    continue  # a host draws a fresh id (2^32 of them)
                seen.add(arg)
                old, current = current, Host(arg, int(arg) % 0x10000)
                frame = current.frame(Hello())
                reply = device.respond(frame)
                assert isinstance(reply, HelloReply) and device.connection == arg
                if before[0] == DeviceState.ESTOP:
                    assert device.state == DeviceState.ESTOP  # a HELLO never clears an e-stop
                delivered.append(frame)
                continue
            if action == "dup":
                assert isinstance(arg, int)
                frame = delivered[arg % len(delivered)]
                reply = device.respond(frame)
                after = snapshot(device)
                if frame.command == EStop.COMMAND:
                    assert device.state == DeviceState.ESTOP and reply == Ack(DeviceState.ESTOP)
                    assert (after[2], after[4]) == (before[2], before[4])  # it stopped, no more
                else:
                    assert after == before, (frame, reply)
                    if frame.conn != device.connection:
                        assert reply is None or reply == Nak(ErrorCode.BAD_CONNECTION, before[0])
                continue
            assert isinstance(arg, str)
            host = current if action == "send" else old
            if host is None:
                continue
            frame = host.frame(genuine(arg, device))
            reply = device.respond(frame)
            delivered.append(frame)
            after = snapshot(device)
            if host is current:
                assert reply is not None, f"new frame of the current connection ignored: {frame}"
                assert not (isinstance(reply, Nak) and reply.code == ErrorCode.BAD_CONNECTION)
                if arg == "reset" and before[0] in LATCHED:
                    assert reply == Ack(DeviceState.IDLE)  # it named the latch set
            elif arg == "estop":
                assert device.state == DeviceState.ESTOP  # stopping is always obeyed
            elif arg == "hello":
                assert reply is None and after == before  # a retired connection stays retired
            else:
                assert reply == Nak(ErrorCode.BAD_CONNECTION, before[0])
                assert after == before
            if before[0] in LATCHED and after[0] not in LATCHED:
                # Released: by a new RESET of the current connection naming the latch.
                assert host is current and arg == "reset"
                assert Reset.decode_payload(frame.payload).latch == before[1]
    finally:
        device.stop()


@given(last=st.integers(0, 0xFFFF), ahead=st.integers(1, 0x7FFF), conn=st.integers(1, 2**32 - 1))
def test_sequence_numbers_go_on_across_a_repeated_hello(last: int, ahead: int, conn: int) -> None:
    """A HELLO of the current connection does not reset the sequence reference."""
    device = DeviceEmulator(n_links=LINKS)
    try:
        assert isinstance(device.respond(frame_of(Hello(), seq=last, conn=conn)), HelloReply)
        newer = (last + ahead) % 0x10000
        assert isinstance(device.respond(frame_of(Hello(), seq=newer, conn=conn)), HelloReply)
        assert device.connection == conn
        older = (newer - ahead) % 0x10000  # the first HELLO's number, now old
        assert not seq_newer(older, newer)
        assert device.respond(frame_of(Heartbeat(), seq=older, conn=conn)) is None
        assert device.respond(frame_of(Heartbeat(), seq=(newer + 1) % 0x10000, conn=conn)) == Ack(
            DeviceState.IDLE
        )
    finally:
        device.stop()


def test_hello_with_connection_zero_and_retired_hellos_open_nothing() -> None:
    device = DeviceEmulator(n_links=LINKS)
    try:
        reply = device.respond(frame_of(Hello(), seq=1, conn=NO_CONNECTION))
        assert reply == Nak(ErrorCode.BAD_CONNECTION, DeviceState.IDLE)
        assert device.connection is None and not device.armed
        conns = list(range(1, RETIRED_CONNECTIONS + 3))
        for conn in conns:
            assert isinstance(device.respond(frame_of(Hello(), seq=1, conn=conn)), HelloReply)
        for conn in conns[-RETIRED_CONNECTIONS - 1 : -1]:  # remembered: ignored, no reply
            assert device.respond(frame_of(Hello(), seq=9, conn=conn)) is None
        assert device.connection == conns[-1]
        assert device.stats.stale == RETIRED_CONNECTIONS
    finally:
        device.stop()


# -- over a real pty -------------------------------------------------------------------------


@pytest.fixture()
def device():
    with DeviceEmulator(n_links=4, watchdog_timeout=5.0) as emulator:
        yield emulator


def test_an_old_connections_frames_are_refused_and_the_new_hosts_act(
    device: DeviceEmulator,
) -> None:
    """The probe's case: after a new HELLO an old seq-500 frame acted, new seq 3 and 4 were lost."""
    old, new = Raw(device.port, conn=0xA11CE), Raw(device.port, conn=0xB0B)
    try:
        assert isinstance(old.ask(Hello(), 499), HelloReply)
        late = move(device, 1, by=1.0, seconds=0.5)
        assert isinstance(new.ask(Hello(), 1), HelloReply) and device.connection == 0xB0B
        assert old.ask(late, 500) == Nak(ErrorCode.BAD_CONNECTION, DeviceState.IDLE)
        assert device.stats.targets == 0 and device.stats.other_connection == 1
        assert new.ask(move(device, 2, by=0.5, seconds=0.5), 3) == Ack(DeviceState.MOVING)
        assert new.ask(Heartbeat(), 4) == Ack(DeviceState.MOVING)
        assert device.stats.targets == 1
        # The old host's HELLO, replayed by the line, does not take the device back.
        assert old.ask(Hello(), 499, wait=0.1) is None
        assert device.connection == 0xB0B
    finally:
        old.close()
        new.close()


def test_duplicated_hello_and_reset_do_not_clear_an_estop(device: DeviceEmulator) -> None:
    """The probe's case: a duplicated HELLO then RESET cleared an e-stop latch."""
    raw = Raw(device.port)
    try:
        assert isinstance(raw.ask(Hello(), 1), HelloReply)
        reset = Reset(device.latch)
        assert raw.ask(reset, 2) == Ack(DeviceState.IDLE)
        assert raw.ask(EStop(), 3) == Ack(DeviceState.ESTOP)
        latch = device.latch
        assert raw.ask(Hello(), 1, wait=0.1) is None  # stale: no reply
        assert raw.ask(reset, 2, wait=0.1) is None
        assert device.state == DeviceState.ESTOP and device.latch == latch
        # A new RESET naming an earlier latch is refused; naming the one set, it releases.
        assert raw.ask(reset, 4) == Nak(ErrorCode.WRONG_LATCH, DeviceState.ESTOP)
        assert device.state == DeviceState.ESTOP
        assert raw.ask(Reset(latch), 5) == Ack(DeviceState.IDLE)
    finally:
        raw.close()


def test_a_stop_the_host_has_not_seen_is_not_released_by_its_reset(
    device: DeviceEmulator,
) -> None:
    """An e-stop from another sender latches anew; the host's reset names what it read."""
    with SerialController(port=device.port) as controller:
        controller.connect()
        link = controller.link
        assert link is not None
        assert link.transact(EStop()) == Ack(DeviceState.ESTOP)
        first = device.latch
        tool = Raw(device.port, conn=NO_CONNECTION)  # a bare e-stop button on the line
        try:
            assert link.transact(Reset(first)) == Ack(DeviceState.IDLE)
            # Its reply goes to whoever reads the line first (the host's reader): watch the device.
            tool.send(EStop(), 1)
            assert wait_for(lambda: device.state == DeviceState.ESTOP, 2.0)  # obeyed, connection 0
        finally:
            tool.close()
        assert device.latch == first + 1
        assert link.transact(Reset(first)) == Nak(ErrorCode.WRONG_LATCH, DeviceState.ESTOP)
        controller.reset()  # reads the latch, names it, and the device acknowledges
        assert device.state == DeviceState.IDLE and controller.status().state == "idle"


def test_a_host_whose_device_was_taken_over_faults(device: DeviceEmulator) -> None:
    with SerialController(port=device.port) as controller:
        controller.connect()
        other = Raw(device.port, conn=0x0DDBA11)  # the line's replies go to the host's reader
        try:
            other.send(Hello(), 1)
            assert wait_for(lambda: device.connection == 0x0DDBA11, 2.0)
        finally:
            other.close()
        assert wait_for(lambda: controller.status().state == "fault", 2.0)
        assert "another host has connected" in (controller.status().reason or "")


def test_replies_of_another_connection_are_not_taken() -> None:
    """A reply echoing this link's SEQ but another CONN (an earlier host's) is not its answer."""
    master, slave = os.openpty()
    tty.setraw(slave)
    link = SerialLink(port=os.ttyname(slave), reply_timeout=1.0, max_retries=0)

    def device() -> None:
        decoder = FrameDecoder()
        while True:
            frames = [e for e in decoder.feed(os.read(master, 4096)) if isinstance(e, Frame)]
            if frames:
                request = frames[0]
                break
        foreign = encode_message(
            Ack(DeviceState.ESTOP), seq=request.seq, conn=(request.conn + 1) % 2**32
        )
        own = encode_message(Ack(DeviceState.IDLE), seq=request.seq, conn=request.conn)
        os.write(master, foreign + own)  # in one write: the host sees the foreign one first

    answering = threading.Thread(target=device, daemon=True)
    answering.start()
    try:
        assert link.transact(Heartbeat()) == Ack(DeviceState.IDLE)
        answering.join(5.0)
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_two_hosts_cannot_share_one_port(device: DeviceEmulator) -> None:
    first = SerialLink(port=device.port)
    try:
        with pytest.raises(ControllerFault, match="this process has it open already"):
            SerialLink(port=device.port)
        code = (
            "import sys\n"
            "from scdm.hardware.serial import SerialLink\n"
            "from scdm.hardware.errors import ControllerFault\n"
            "try:\n"
            f"    SerialLink(port={device.port!r})\n"
            "except ControllerFault as exc:\n"
            "    print(exc); sys.exit(3)\n"
        )
        other = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=60
        )
        assert other.returncode == 3, other.stderr
        assert "another process has the port open" in other.stdout
        # Not pyserial's own Serial either, asked for exclusive access.
        with pytest.raises(serial.SerialException):
            serial.Serial(device.port, exclusive=True)
    finally:
        first.close()
    second = SerialLink(port=device.port)  # released on close
    second.close()


def test_only_character_devices_are_opened(tmp_path) -> None:
    regular = tmp_path / "ttyFAKE"
    regular.write_bytes(b"")
    with pytest.raises(ControllerError, match="is not a character device"):
        SerialLink(port=str(regular), allowed_ports=(str(tmp_path / "*"),))
    console = tmp_path / "console-link"
    console.symlink_to("/dev/tty0")
    with pytest.raises(ControllerError, match=r"/dev/tty0, which it leads to, is a terminal"):
        SerialLink(port=str(console), allowed_ports=(str(tmp_path / "*"),))


def test_a_baud_rate_the_port_cannot_take_is_a_stated_fault(device: DeviceEmulator) -> None:
    """The library's answer to the probe's 10^15 baud: a fault naming the rate, no traceback."""
    with pytest.raises(ControllerFault, match=r"baud rate 1000000000000000 cannot be set"):
        SerialLink(port=device.port, baudrate=10**15)
    SerialLink(port=device.port).close()  # the failed open released its claim on the port


# ---------------------------------------------------------------------------- the device's log


STAMP = r"^\d\d:\d\d:\d\d\.\d{3} "


def test_device_sim_logs_connections_stops_resets_and_watchdog_trips() -> None:
    """Issue 18, defect 10: `scdm device-sim` says what the device did, a line each, timed."""
    import re

    device, port = start_device_process(2, args=["--watchdog", "0.3"], stderr=subprocess.PIPE)
    try:
        controller = SerialController(port=port)
        controller.connect()
        controller.emergency_stop()
        controller.reset()
        controller.close()  # the host goes quiet: the watchdog trips
        seen = _read_until(device, "WATCHDOG", timeout=20.0)
        again = SerialController(port=port)
        again.connect()  # a new host clears the trip
        again.close()
    finally:
        device.terminate()
        _, rest = device.communicate(timeout=10)
    err = "".join(seen) + rest
    lines = [line for line in err.splitlines() if re.match(STAMP, line)]
    text = "\n".join(lines)
    assert len(re.findall(r"HELLO: connection [0-9a-f]{8} opened", text)) == 2, err
    assert "ESTOP: motors stopped, latched (latch 1)" in text, err
    assert "RESET: latch 1 (ESTOP_LATCHED) released" in text, err
    assert re.search(r"WATCHDOG: no frame for 0\.\d\d s \(limit 0\.3 s\).*latch 2", text), err
    assert re.search(r"HELLO: connection [0-9a-f]{8} opened, [0-9a-f]{8} retired; "
                     r"the watchdog trip is cleared", text), err  # fmt: skip
    order = [next(i for i, line in enumerate(lines) if word in line)
             for word in ("HELLO", "ESTOP", "RESET", "WATCHDOG")]  # fmt: skip
    assert order == sorted(order), text


def _read_until(device: subprocess.Popen, word: str, *, timeout: float) -> list[str]:
    """Lines of ``device``'s stderr up to the first holding ``word`` (all of them by then)."""
    import select
    import time

    assert device.stderr is not None
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not any(word in line for line in lines):
        ready, _, _ = select.select([device.stderr], [], [], 0.1)
        if ready:
            lines.append(device.stderr.readline())
    return lines


def test_refused_targets_are_logged_once_a_run() -> None:
    events: list[str] = []
    with DeviceEmulator(n_links=2, on_event=events.append) as device:
        link = SerialLink(port=device.port, reply_timeout=1.0)
        try:
            link.transact(Hello())
            link.transact(EStop())
            lengths = tuple(int(v) for v in np.rint(device.actuators.goal[:-1] * 1e3))
            for k in range(5):  # e-stopped: every one refused, one line
                assert isinstance(link.transact(SetTargets(k, 20_000, lengths, 0)), Nak)
        finally:
            link.close()
    refused = [e for e in events if e.startswith("SET_TARGETS refused")]
    assert refused == ["SET_TARGETS refused: ESTOP_LATCHED (until targets are taken again)"]
