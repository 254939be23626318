"""Protocol framing, and the pyserial host against the device emulator over a real pty."""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from benchmarks.processes import start_device_process
from scdm import Scene
from scdm.hardware.controller import ControllerStatus
from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.errors import ControllerError
from scdm.hardware.locate import planned_positions
from scdm.hardware.protocol import (
    MAX_FRAME,
    MAX_PAYLOAD,
    OVERHEAD,
    Ack,
    BadFrame,
    DeviceState,
    DeviceTelemetry,
    ErrorCode,
    Frame,
    FrameDecoder,
    Heartbeat,
    Hello,
    HelloReply,
    Nak,
    ProtocolError,
    Reset,
    SetTargets,
    crc16_ccitt,
    decode_frame,
    decode_message,
    encode_frame,
    encode_message,
    set_targets_frame_size,
)
from scdm.hardware.protocol import SOF as SOF_BYTES
from scdm.hardware.serial import SerialController, SerialLink
from scdm.hardware.trajectory import trajectory_from_angles

INT32 = st.integers(-(2**31), 2**31 - 1)
U32 = st.integers(0, 2**32 - 1)
U8 = st.integers(0, 255)


def wave(*, samples: int, links: int, period: float = 0.02, amp_deg: float = 12.0):
    t = np.arange(samples) * period
    envelope = 0.5 * (1.0 - np.cos(2.0 * np.pi * t / t[-1]))
    angles = np.zeros((samples, links, 2))
    angles[:, :, 0] = math.radians(amp_deg) * envelope[:, None] * np.cos(np.arange(links))
    angles[:, :, 1] = math.radians(amp_deg) * envelope[:, None] * np.sin(np.arange(links))
    return trajectory_from_angles(
        angles, period=period, link_length=200.0, base_position=np.zeros(3), base_rotation=np.eye(3)
    )


def accounted(status: ControllerStatus) -> bool:
    total = status.targets_acked + len(status.not_delivered) + status.not_sent
    return total == status.n_targets


def settle(controller, timeout: float = 2.0) -> ControllerStatus:
    """The status once a requested e-stop is no longer pending (or after ``timeout``)."""
    end = time.monotonic() + timeout
    while controller.status().state == "estop_pending" and time.monotonic() < end:
        time.sleep(0.001)
    return controller.status()


# -- protocol ------------------------------------------------------------------------------


def test_crc_vector() -> None:
    assert crc16_ccitt(b"123456789") == 0x29B1
    assert crc16_ccitt(b"") == 0xFFFF


def test_frame_layout() -> None:
    frame = encode_frame(seq=0x1234, command=0x03, payload=b"", conn=0xDEADBEEF)
    assert frame[:2] == b"\xa5\x5a"
    assert frame[2:4] == b"\x00\x00" and frame[4:8] == b"\xef\xbe\xad\xde"
    assert frame[8:10] == b"\x34\x12" and frame[10] == 0x03
    assert int.from_bytes(frame[11:13], "little") == crc16_ccitt(frame[2:11])
    assert len(frame) == OVERHEAD == 13
    assert len(encode_message(SetTargets(1, 2, (0,) * 36, 3), seq=1)) == 170
    assert set_targets_frame_size(36) == 170
    assert decode_frame(frame) == Frame(seq=0x1234, command=0x03, payload=b"", conn=0xDEADBEEF)


messages = st.one_of(
    st.builds(Hello, version=U8),
    st.builds(
        SetTargets,
        target_id=U32,
        duration_us=U32,
        lengths_um=st.lists(INT32, max_size=255).map(tuple),
        drum_urad=INT32,
    ),
    st.just(Heartbeat()),
    st.builds(Reset, latch=U32),
    st.builds(Ack, state=U8),
    st.builds(Nak, code=U8, state=U8),
    st.builds(HelloReply, version=U8, n_cables=U8, n_drums=U8),
    st.builds(
        DeviceTelemetry,
        state=U8,
        fault=U8,
        latch=U32,
        last_target_id=U32,
        time_ms=U32,
        lengths_um=st.lists(INT32, max_size=255).map(tuple),
        drum_urad=INT32,
    ),
)


@given(message=messages, seq=st.integers(0, 0xFFFF), conn=U32)
def test_encode_decode_round_trip(message, seq: int, conn: int) -> None:
    frame = decode_frame(encode_message(message, seq=seq, conn=conn))
    assert frame.seq == seq and frame.conn == conn
    assert decode_message(frame) == message


@given(message=messages, seq=st.integers(0, 0xFFFF), data=st.data())
def test_any_single_bit_flip_is_rejected(message, seq: int, data) -> None:
    raw = bytearray(encode_message(message, seq=seq))
    position = data.draw(st.integers(2, len(raw) - 1))
    raw[position] ^= 1 << data.draw(st.integers(0, 7))
    with pytest.raises(ProtocolError):
        decode_frame(bytes(raw))


def test_bad_crc_and_length_are_rejected() -> None:
    raw = bytearray(encode_message(Ack(1), seq=5))
    raw[-1] ^= 0xFF
    with pytest.raises(ProtocolError, match="CRC") as info:
        decode_frame(bytes(raw))
    assert info.value.code == ErrorCode.BAD_CRC
    with pytest.raises(ProtocolError, match="length"):
        decode_frame(encode_message(Ack(1), seq=5)[:-1])
    with pytest.raises(ProtocolError, match="ACK payload is 2 bytes"):
        decode_message(Frame(seq=1, command=0x80, payload=b"\x00\x00"))
    with pytest.raises(ProtocolError, match="SET_TARGETS payload"):
        decode_message(Frame(seq=1, command=0x02, payload=bytes(13 + 4 * 3 - 1)))
    with pytest.raises(ProtocolError, match="unknown command 0x7F"):
        decode_message(Frame(seq=1, command=0x7F, payload=b""))
    with pytest.raises(ValueError, match="exceeds"):
        encode_frame(seq=1, command=1, payload=bytes(MAX_PAYLOAD + 1))


@given(
    chunks=st.lists(
        st.tuples(st.binary(max_size=12), st.integers(0, 0xFFFF), st.binary(max_size=40)),
        min_size=1,
        max_size=8,
    ),
    split=st.integers(1, 64),
)
def test_decoder_resynchronises_through_noise(chunks, split: int) -> None:
    stream = b"".join(
        noise.replace(b"\xa5", b"") + encode_frame(seq=seq, command=0x80, payload=payload)
        for noise, seq, payload in chunks
    )
    decoder = FrameDecoder()
    frames = []
    for start in range(0, len(stream), split):
        frames += [e for e in decoder.feed(stream[start : start + split]) if isinstance(e, Frame)]
    assert [(f.seq, f.payload) for f in frames] == [(seq, p) for _, seq, p in chunks]


def test_decoder_survives_a_corrupted_length() -> None:
    bad = bytearray(encode_message(Ack(0), seq=1))
    bad[3] = 0x03  # LEN now claims 769 bytes
    good = [encode_message(Ack(0), seq=s) for s in range(2, 6)]
    events = FrameDecoder().feed(bytes(bad) + b"".join(good))
    assert [e.seq for e in events if isinstance(e, Frame)] == [2, 3, 4, 5]
    assert any(isinstance(e, BadFrame) for e in events)


NOISE = b"\xa5\x5a\x0b\x04"  # a start of frame and LEN 1035 every 4 bytes: the worst case


@pytest.mark.parametrize("chunk", [1, 7, 4096, 64 * 1024])
def test_start_byte_noise_costs_one_crc_per_start_byte(chunk: int) -> None:
    """64 KiB of ``A5 5A 0B 04`` (issue 22 item 11): bounded work, and the frame after it found.

    The work is counted, not timed: each start byte is judged once (one CRC over at most
    one frame), however the bytes are split into reads. The old decoder judged the start
    bytes behind an incomplete front frame again on every read.
    """
    noise = NOISE * (64 * 1024 // len(NOISE))
    frame = encode_message(Ack(1), seq=7, conn=0xC0FFEE)
    stream = noise + frame
    decoder = FrameDecoder()
    events = []
    for start in range(0, len(stream), chunk):
        events += decoder.feed(stream[start : start + chunk])
    starts = stream.count(SOF_BYTES)
    assert starts == len(noise) // 4 + 1
    assert decoder.crc_checks <= starts
    assert decoder.crc_bytes <= starts * (MAX_FRAME - 4)
    frames = [e for e in events if isinstance(e, Frame)]
    assert frames == [Frame(seq=7, command=Ack.COMMAND, payload=b"\x01", conn=0xC0FFEE)]
    assert sum(e.size for e in events if isinstance(e, BadFrame)) == len(noise)
    # Noise draws no replies worth sending: none of its bad frames claims a connection that a
    # host would own (the device answers BAD_CRC only for its current connection's frames).
    claimed = {e.conn for e in events if isinstance(e, BadFrame) and e.conn is not None}
    assert claimed <= {int.from_bytes(NOISE, "little")}


@given(
    chunks=st.lists(
        st.tuples(st.binary(max_size=24), st.integers(0, 0xFFFF), st.binary(max_size=40)),
        min_size=1,
        max_size=8,
    ),
    cuts=st.lists(st.integers(1, 400), min_size=1, max_size=30),
)
def test_decoder_work_is_bounded_by_the_start_bytes(chunks, cuts: list[int]) -> None:
    """Whatever the noise and the reads, no more CRCs than start bytes, and every frame found.

    The noise keeps its start bytes (unlike the test above), so candidates overlap frames.
    """
    stream = b"".join(
        noise + SOF_BYTES + encode_frame(seq=seq, command=0x80, payload=payload, conn=seq + 1)
        for noise, seq, payload in chunks
    )
    decoder, events, start = FrameDecoder(), [], 0
    for cut in cuts * (len(stream) // max(sum(cuts), 1) + 1):
        events += decoder.feed(stream[start : start + cut])
        start += cut
        if start >= len(stream):
            break
    events += decoder.feed(stream[start:])
    assert decoder.crc_checks <= stream.count(SOF_BYTES)
    got = iter((e.seq, e.conn, e.payload) for e in events if isinstance(e, Frame))
    # Every frame is found, in order: a start byte in the noise whose LEN reaches over a
    # frame is overtaken by it. (Noise may, once in 65536 candidates, pass a CRC itself: an
    # extra frame, so the frames sent are a subsequence of those found.)
    assert all((seq, seq + 1, p) in got for _, seq, p in chunks)
    consumed = sum(e.size for e in events if isinstance(e, BadFrame)) + sum(
        OVERHEAD + len(e.payload) for e in events if isinstance(e, Frame)
    )
    assert consumed <= len(stream)


# -- host against the emulator on a pty ----------------------------------------------------


@pytest.fixture()
def emulator():
    with DeviceEmulator(n_links=4, watchdog_timeout=0.3) as device:
        yield device


def test_full_trajectory_delivered_and_acknowledged(emulator: DeviceEmulator) -> None:
    traj = wave(samples=100, links=4)
    with SerialController(port=emulator.port, telemetry_every=5) as controller:
        controller.connect()
        assert controller.device == HelloReply(2, 12, 1)
        status = controller.run(traj, timeout=10.0)
        assert status.state == "finished", status.reason
        assert status.targets_acked == 100 and status.not_delivered == () and status.not_sent == 0
        assert status.retries == 0
        assert emulator.stats.targets == 100
        tracking = controller.tracking()
        assert tracking is not None and tracking.samples == 21
        assert tracking.final_tip_error < 2.0
        final = controller.telemetry()
        assert final is not None and final.index == 99
        measured = emulator.actuators.positions
        np.testing.assert_allclose(final.cable_lengths, measured[:-1], atol=0.02)  # settling


def test_corrupted_and_dropped_replies_are_retried() -> None:
    traj = wave(samples=100, links=4)
    with DeviceEmulator(n_links=4, corrupt_fraction=0.1, drop_fraction=0.1, seed=3) as device:
        controller = SerialController(
            port=device.port, reply_timeout=0.03, max_retries=8, telemetry_every=2
        )
        with controller:
            controller.connect()
            status = controller.run(traj, timeout=20.0)
            assert status.state == "finished", status.reason
            assert status.targets_acked == 100 and status.not_delivered == ()
            assert status.retries > 5
            link = controller.link
            assert link is not None and link.stats.bad_frames > 0 and link.stats.timeouts > 0
            stats = device.stats
            assert stats.replies_corrupted > 0 and stats.replies_dropped > 0
            assert stats.repeats > 0
            assert stats.targets == 100  # a retried target is answered from the cache, not re-run


def test_killed_device_gives_a_fault_within_a_second_and_no_more_sends() -> None:
    device, port = start_device_process(n_links=4)
    try:
        assert port.startswith("/dev/pts/")
        traj = wave(samples=500, links=4)
        controller = SerialController(port=port)
        controller.connect()
        controller.load(traj)
        controller.start()
        time.sleep(0.4)
        device.kill()
        killed = time.monotonic()
        device.wait()
        status = controller.wait(1.0)
        assert time.monotonic() - killed < 1.0
        assert status.state == "fault" and status.reason
        assert accounted(status) and status.not_sent > 0
        link = controller.link
        assert link is not None and link.dead
        sent = link.stats.frames_sent
        time.sleep(0.3)
        assert link.stats.frames_sent == sent
        controller.close()
        assert link.stats.frames_sent == sent
    finally:
        device.kill()
        device.wait()


def test_emergency_stop_stops_motors_and_stays_latched(emulator: DeviceEmulator) -> None:
    traj = wave(samples=200, links=4)
    with SerialController(port=emulator.port) as controller:
        controller.connect()
        controller.load(traj)
        controller.start()
        time.sleep(1.0)
        assert emulator.actuators.moving
        controller.emergency_stop("operator")  # returns at once; the device confirms soon after
        assert settle(controller).state == "estopped"
        assert emulator.state == DeviceState.ESTOP
        assert np.all(emulator.actuators.velocities == 0.0)
        held = emulator.actuators.positions
        status = controller.wait(1.0)
        assert status.state == "estopped" and status.reason == "operator" and accounted(status)
        time.sleep(0.4)  # heartbeats keep flowing; the e-stop stays latched
        np.testing.assert_array_equal(emulator.actuators.positions, held)
        assert emulator.state == DeviceState.ESTOP
    # A new host session finds the latch still set and cannot move the robot. (It was stopped
    # mid-bend, far from the next wave's start: this session knowingly takes it back there.)
    with SerialController(port=emulator.port, start_tolerance=math.inf) as again:
        again.connect()
        assert again.status().state == "estopped"
        with pytest.raises(ControllerError, match="estopped"):
            again.load(traj)
        link = again.link
        assert link is not None
        reply = link.transact(SetTargets(0, 20000, (20000,) * 12, 0))
        assert reply == Nak(ErrorCode.ESTOP_LATCHED, DeviceState.ESTOP)
        again.reset()
        assert emulator.state == DeviceState.IDLE and again.status().state == "idle"
        status = again.run(wave(samples=50, links=4), timeout=5.0)
        assert status.state == "finished", status.reason


def test_watchdog_stops_motors_when_heartbeats_stop(emulator: DeviceEmulator) -> None:
    link = SerialLink(port=emulator.port)
    try:
        assert isinstance(link.transact(Hello()), HelloReply)
        start = emulator.actuators.positions
        goal = start.copy()
        goal[:-1] += 2.0
        duration_us = 2_000_000  # 1 mm/s: still moving when the watchdog trips
        lengths = tuple(int(v) for v in np.rint(goal[:-1] * 1e3))
        assert link.transact(SetTargets(0, duration_us, lengths, 0)) == Ack(DeviceState.MOVING)
        time.sleep(0.15)
        assert emulator.actuators.moving and emulator.state == DeviceState.MOVING
        time.sleep(0.4)  # silence beyond the 0.3 s watchdog
        assert emulator.state == DeviceState.WATCHDOG
        assert np.all(emulator.actuators.velocities == 0.0)
        stopped = emulator.actuators.positions
        assert np.all(stopped[:-1] < goal[:-1] - 1.0)
        reply = link.transact(SetTargets(1, duration_us, lengths, 0))
        assert reply == Nak(ErrorCode.WATCHDOG_TRIPPED, DeviceState.WATCHDOG)
        assert emulator.stats.watchdog_trips == 1
    finally:
        link.close()


def test_heartbeats_keep_an_idle_link_alive(emulator: DeviceEmulator) -> None:
    with SerialController(port=emulator.port, heartbeat_interval=0.1) as controller:
        controller.connect()
        time.sleep(0.8)
        assert emulator.state != DeviceState.WATCHDOG
        assert controller.status().state == "idle"
        assert controller.status().frames_sent >= 6


def test_host_refuses_limit_breaking_and_mismatched_trajectories(emulator: DeviceEmulator) -> None:
    with SerialController(port=emulator.port) as controller:
        controller.connect()
        with pytest.raises(ControllerError, match=r"cable \d+ .*speed"):
            controller.load(wave(samples=30, links=4, amp_deg=28.0))
        with pytest.raises(ControllerError, match="needs 9 cables and a drum; the device has 12"):
            controller.load(wave(samples=100, links=3))
        assert emulator.stats.targets == 0


def test_connect_to_a_missing_port_is_an_error() -> None:
    with pytest.raises(ControllerError, match="cannot connect"):
        SerialController(port="/dev/pts/987654").connect()


def test_send_command_over_the_emulator(scenes_dir, demo_path, capsys) -> None:
    """`scdm send` plans with R-SCP and plays the first 300 mm on the emulated device."""
    from scdm.cli import send as cli_send

    scene_path = scenes_dir / "external_maintenance.json"
    parser = argparse.ArgumentParser()
    cli_send.add_send_parser(parser.add_subparsers())
    coiled = planned_positions(Scene.load(scene_path), 0.0)  # where the plan starts
    with DeviceEmulator(n_links=12, watchdog_timeout=0.5, initial=coiled) as emulator:
        args = parser.parse_args(
            [
                "send",
                str(scene_path),
                "--controller",
                "serial",
                "--port",
                emulator.port,
                "--to",
                "300",
                "--json",
            ]
        )
        assert args.func(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["state"] == "finished"
    total = report["targets"]["total"]
    assert total > 100  # 300 mm at v_max = 50 mm/s and T = 20 ms, plus ramps
    assert report["targets"] == {"total": total, "acked": total, "not_delivered": [], "not_sent": 0}
    # A clean link retries a frame only when its ack misses the timeout, which a loaded
    # machine can make happen now and then; every target is still acknowledged once.
    assert report["frames"]["sent"] >= total and report["frames"]["retried"] <= total // 10
    assert report["tracking_mm"]["max"] >= 0.0
    args = parser.parse_args(["send", str(demo_path), "--controller", "serial"])
    assert args.func(args) == 2
    assert "--port: is required" in capsys.readouterr().err
    args = parser.parse_args(
        ["send", str(demo_path), "--controller", "serial", "--port", "/dev/pts/987654"]
    )
    assert args.func(args) == 1
