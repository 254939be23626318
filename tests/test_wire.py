"""The serial line's budget, the emulator's enforced baud rate and the standard-library CRC.

The wire budget is checked against frames actually encoded and bytes actually
counted on a pty; the over-budget refusal against the controller and the
command line; the emulator's pacing against the wire time it must take
(a lower bound, which a loaded machine cannot break). The ``wallclock``
tests run real time on the emulator that enforces its baud rate.
"""

from __future__ import annotations

import argparse
import io
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scdm.cli import main as scdm_main
from scdm.cli import send as cli_send
from scdm.cli import teleop as cli_teleop
from scdm.cli.main import build_parser
from scdm.errors import InputError
from scdm.hardware.controller import ControllerStatus
from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.errors import ControllerError
from scdm.hardware.locate import planned_positions
from scdm.hardware.plans import plan_from_current
from scdm.hardware.protocol import (
    Ack,
    DeviceTelemetry,
    GetTelemetry,
    Hello,
    HelloReply,
    SetTargets,
    crc16_ccitt,
    encode_message,
)
from scdm.hardware.serial import SerialController, SerialLink
from scdm.hardware.timing import PeriodStats
from scdm.hardware.trajectory import trajectory_from_angles
from scdm.hardware.wire import (
    BITS_PER_BYTE,
    DEFAULT_BAUD,
    DEFAULT_TELEMETRY_EVERY,
    HEARTBEAT_FRAME_SIZE,
    MAX_LINE_USE,
    STANDARD_BAUDS,
    what_fits,
    wire_budget,
    wire_problems,
    wire_refusal,
    wire_status,
    wire_table,
)
from scdm.scene.bundled import bundled_scene_path
from scdm.scene.scene_file import Scene

LINKS = st.integers(1, 85)
BAUDS = st.integers(300, 4_000_000)
PERIODS = st.floats(0.001, 1.0)
RATES = st.integers(1, 50)

# -- the CRC -------------------------------------------------------------------------------


def _old_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_OLD_TABLE = _old_table()


def old_crc16_ccitt(data: bytes, *, initial: int = 0xFFFF) -> int:
    """The table-driven CRC-16/CCITT-FALSE the protocol used before binascii: the oracle."""
    crc = initial
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _OLD_TABLE[(crc >> 8) ^ byte]
    return crc


@given(data=st.binary(max_size=2100), initial=st.integers(0, 0xFFFF))
def test_crc_equals_the_table_driven_implementation(data: bytes, initial: int) -> None:
    assert crc16_ccitt(data, initial=initial) == old_crc16_ccitt(data, initial=initial)
    assert crc16_ccitt(data) == old_crc16_ccitt(data)


@given(head=st.binary(max_size=200), tail=st.binary(max_size=200))
def test_crc_continues_from_an_initial_value(head: bytes, tail: bytes) -> None:
    assert crc16_ccitt(tail, initial=crc16_ccitt(head)) == crc16_ccitt(head + tail)


def test_crc_check_values() -> None:
    assert crc16_ccitt(b"123456789") == 0x29B1  # the CRC catalogue's check value
    assert crc16_ccitt(b"") == 0xFFFF


# -- the budget ----------------------------------------------------------------------------


def _encoded_period(n_links: int) -> tuple[int, int]:
    """Bytes of one target exchange and one telemetry exchange, from encoded frames."""
    n = 3 * n_links
    target = len(encode_message(SetTargets(1, 20_000, (0,) * n, 0), seq=1))
    ack = len(encode_message(Ack(1), seq=1))
    request = len(encode_message(GetTelemetry(), seq=2))
    reply = len(encode_message(DeviceTelemetry(1, 0, 3, 1, 0, (0,) * n, 0), seq=2))
    return target + ack, request + reply


def test_demo_robot_at_115200_baud_needs_162_percent() -> None:
    budget = wire_budget(n_links=12, baud=115_200, period=0.02, telemetry_every=5)
    assert (budget.target_bytes, budget.telemetry_bytes) == (184, 189)
    assert budget.worst_bytes == 373
    assert budget.worst_seconds == pytest.approx(0.032378, abs=1e-6)
    assert budget.worst_use == pytest.approx(1.619, abs=1e-3)
    assert budget.average_bytes == pytest.approx(221.8)
    assert budget.average_use == pytest.approx(0.9627, abs=1e-4)
    assert not budget.fits()
    at_default = wire_budget(
        n_links=12, baud=DEFAULT_BAUD, period=0.02, telemetry_every=DEFAULT_TELEMETRY_EVERY
    )
    assert at_default.fits() and at_default.worst_use == pytest.approx(0.405, abs=1e-3)


@given(n_links=LINKS, baud=BAUDS, period=PERIODS, every=RATES)
def test_budget_counts_encoded_frames_at_ten_bits_a_byte(
    n_links: int, baud: int, period: float, every: int
) -> None:
    budget = wire_budget(n_links=n_links, baud=baud, period=period, telemetry_every=every)
    target, telemetry = _encoded_period(n_links)
    assert (budget.target_bytes, budget.telemetry_bytes) == (target, telemetry)
    assert budget.worst_bytes == target + telemetry
    assert budget.average_bytes == pytest.approx(target + telemetry / every)
    assert budget.worst_seconds == pytest.approx(budget.worst_bytes * BITS_PER_BYTE / baud)
    assert budget.worst_use == pytest.approx(budget.worst_seconds / period)
    assert budget.average_use <= budget.worst_use * (1 + 1e-12)
    # The worst period holds one telemetry exchange whatever the rate.
    other = wire_budget(n_links=n_links, baud=baud, period=period, telemetry_every=every + 1)
    assert other.worst_bytes == budget.worst_bytes and other.average_bytes < budget.average_bytes


@given(n_links=LINKS, baud=st.sampled_from(STANDARD_BAUDS), period=PERIODS, every=RATES)
def test_what_fits_is_the_smallest_that_fits(
    n_links: int, baud: int, period: float, every: int
) -> None:
    budget = wire_budget(n_links=n_links, baud=baud, period=period, telemetry_every=every)
    fit = what_fits(budget)
    smaller = [b for b in STANDARD_BAUDS if fit.baud is None or b < fit.baud]
    for b in smaller:  # no smaller standard rate fits
        assert not wire_budget(n_links=n_links, baud=b, period=period, telemetry_every=every).fits()
    if fit.baud is not None:
        at = wire_budget(n_links=n_links, baud=fit.baud, period=period, telemetry_every=every)
        assert at.fits() and fit.baud_use == pytest.approx(at.worst_use)
    longer = wire_budget(n_links=n_links, baud=baud, period=fit.period, telemetry_every=every)
    assert longer.fits()
    if fit.period > 0.0011:  # 0.1 ms shorter no longer fits (the rounding step)
        shorter = fit.period - 1e-4
        assert not wire_budget(
            n_links=n_links, baud=baud, period=shorter, telemetry_every=every
        ).fits()
    assert (wire_refusal(budget) is None) == budget.fits()


def test_refusal_says_what_would_fit() -> None:
    budget = wire_budget(n_links=12, baud=115_200, period=0.02, telemetry_every=5)
    refusal = wire_refusal(budget)
    assert refusal is not None
    assert refusal.startswith(
        "at 115200 baud, 12 links, telemetry every 5 periods need 32.4 ms of a 20 ms period "
        "(162 %; 96 % on average)"
    )
    assert "460800 baud (40 %)" in refusal and "a period of 46.3 ms" in refusal
    assert "telemetry less often does not help" in refusal
    fit = what_fits(budget)
    assert (fit.baud, fit.period) == (460_800, pytest.approx(0.0463))
    # 85 links (the protocol's most) at 50 Hz need 2 Mbaud.
    most = wire_budget(n_links=85, baud=921_600, period=0.02, telemetry_every=5)
    assert what_fits(most).baud == 2_000_000


def test_bad_values_name_their_field() -> None:
    problems = wire_problems(n_links=0, baud=-1, period=0.0, telemetry_every=0, field="--baud")
    assert [p.location for p in problems] == ["n_links", "--baud", "period", "telemetry_every"]
    assert "1..85" in str(problems[0])
    with pytest.raises(ValueError, match="n_links"):
        wire_budget(n_links=86, baud=DEFAULT_BAUD, period=0.02, telemetry_every=5)
    assert "n_links" in wire_status(n_links=100, baud=DEFAULT_BAUD, period=0.02, telemetry_every=5)
    over = wire_problems(n_links=12, baud=115_200, period=0.02, telemetry_every=5, field="--baud")
    assert [p.location for p in over] == ["--baud"] and "460800 baud" in over[0].message


def test_status_and_table() -> None:
    ok = wire_status(n_links=12, baud=DEFAULT_BAUD, period=0.02, telemetry_every=5)
    assert ok.startswith("at 460800 baud, 12 links") and "(40 %; 24 % on average): fits" in ok
    slow = wire_status(n_links=12, baud=115_200, period=0.02, telemetry_every=5)
    assert slow.startswith("too slow: ")
    table = wire_table().splitlines()
    assert "| 12 | 5 | 162 % (96 %) | **40 % (24 %)** | **20 % (12 %)** | 460800 baud |" in table
    assert any(line.startswith("| 200 | 10 | n/a") for line in table)
    assert len(table) == 2 + 5 * 3


def test_defaults_fit_the_bundled_scenes_with_the_spare() -> None:
    for name in ("ccdhrm_demo", "first_reach", "external_maintenance", "feeder_cavity"):
        scene = Scene.load(bundled_scene_path(name))
        budget = wire_budget(
            n_links=scene.robot.n_links,
            baud=DEFAULT_BAUD,
            period=scene.limits.period,
            telemetry_every=DEFAULT_TELEMETRY_EVERY,
        )
        assert budget.worst_use <= MAX_LINE_USE, name
    defaults = SerialController(port="/dev/pts/987654")
    assert (defaults.baudrate, defaults.telemetry_every) == (
        DEFAULT_BAUD,
        DEFAULT_TELEMETRY_EVERY,
    )
    parser = build_parser()
    for command in ("send", "teleop", "device-sim", "info"):
        args = parser.parse_args([command, "scene.json"] if command != "device-sim" else [command])
        assert args.baud == DEFAULT_BAUD, command


# -- the host refuses what the line cannot carry ---------------------------------------------


def _wave(*, samples: int, links: int, period: float = 0.02):
    t = np.arange(samples) * period
    envelope = 0.5 * (1.0 - np.cos(2.0 * np.pi * t / max(t[-1], period)))
    angles = np.zeros((samples, links, 2))
    angles[:, :, 0] = np.radians(8.0) * envelope[:, None] * np.cos(np.arange(links))
    return trajectory_from_angles(
        angles, period=period, link_length=200.0, base_position=np.zeros(3), base_rotation=np.eye(3)
    )


def test_controller_refuses_a_played_and_a_streamed_run_over_budget() -> None:
    with (
        DeviceEmulator(n_links=12) as device,
        SerialController(port=device.port, baudrate=115_200) as controller,
    ):
        controller.connect()
        with pytest.raises(ControllerError) as played:
            controller.load(_wave(samples=20, links=12))
        message = str(played.value.problems[0])
        assert message.startswith("baudrate: at 115200 baud, 12 links, telemetry every 5")
        assert "460800 baud (40 %)" in message
        with pytest.raises(ControllerError, match=r"baudrate: at 115200 baud.*460800 baud"):
            controller.stream(_wave(samples=1, links=12))
        assert device.stats.targets == 0  # nothing moved
        assert controller.status().state == "idle"
        # A slower control period fits the same line.
        controller.load(_wave(samples=20, links=12, period=0.05))


def test_send_and_teleop_refuse_the_baud_before_connecting(capsys) -> None:
    scene = str(bundled_scene_path("first_reach"))
    missing = "/dev/pts/987654"  # never opened: the refusal comes first
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    cli_send.add_send_parser(sub)
    cli_teleop.add_teleop_parser(sub)
    base = ["--controller", "serial", "--port", missing, "--baud", "115200"]
    args = parser.parse_args(["send", scene, *base])
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert "error: --baud: at 115200 baud, 12 links, telemetry every 5 periods need 32.4 ms" in err
    assert "460800 baud (40 %) or a period of 46.3 ms would fit" in err
    args = parser.parse_args(["teleop", scene, *base])
    assert cli_teleop.cmd_teleop(args, stdin=io.StringIO("")) == 2
    assert "error: --baud: at 115200 baud" in capsys.readouterr().err
    args = parser.parse_args(["send", scene, "--controller", "serial", "--port", missing])
    assert args.func(args) == 1  # the default baud fits: it gets as far as connecting
    assert "cannot connect" in capsys.readouterr().err


def test_info_prints_the_line_use(capsys) -> None:
    scene = str(bundled_scene_path("first_reach"))
    assert scdm_main(["info", scene]) == 0
    out = capsys.readouterr().out
    assert "serial line  at 460800 baud, 12 links, telemetry every 5 periods need 8.1 ms" in out
    assert scdm_main(["info", scene, "--baud", "115200", "--telemetry-every", "10"]) == 0
    assert "serial line  too slow: at 115200 baud" in capsys.readouterr().out
    assert scdm_main(["info", scene, "--wire"]) == 0
    out = capsys.readouterr().out
    assert "| 50 | 5 | 558 % (334 %) | 139 % (83 %) | **70 % (42 %)** | 921600 baud |" in out


# -- bytes on the line agree with the budget -------------------------------------------------


def test_bytes_counted_on_the_link_match_the_budget() -> None:
    """Every byte of a played run is a target or a telemetry exchange the budget counts."""
    scene = Scene.load(bundled_scene_path("first_reach"))
    traj = plan_from_current(scene, head_length=0.0, stop=40.0)
    every = 4
    with (
        DeviceEmulator(
            n_links=12, geometry=scene.robot.cable_geometry(), initial=planned_positions(scene, 0)
        ) as device,
        SerialController(port=device.port, telemetry_every=every, reply_timeout=1.0) as controller,
    ):
        controller.connect()
        controller.load(traj)
        link = controller.link
        assert link is not None
        before = link.stats
        controller.start()
        status = controller.wait(60.0)
        after = link.stats
        assert status.state == "finished", status.reason
        assert after.retries == 0 and after.bad_frames == 0
    budget = controller.wire_budget(n_links=12, period=traj.period)
    targets = traj.n_samples
    # Telemetry after targets 0, every, 2 every, ... before the last, the last one, and the
    # approach's one measurement of where the drives are.
    requests = len(range(0, targets - 1, every)) + 1 + 1
    expected = targets * budget.target_bytes + requests * budget.telemetry_bytes
    counted = (after.bytes_sent - before.bytes_sent) + (
        after.bytes_received - before.bytes_received
    )
    heartbeat = HEARTBEAT_FRAME_SIZE + len(encode_message(Ack(0), seq=0))
    extra = counted - expected  # heartbeats of the idle moments around start and end only
    assert extra % heartbeat == 0 and 0 <= extra <= 2 * heartbeat, (counted, expected)
    # Over the run the average is the budget's, but for the last and the approach's requests
    # and the one after target 0 (the budget spreads it over the first `every` periods).
    surplus = counted - extra - targets * budget.average_bytes
    assert 0 <= surplus < 3 * budget.telemetry_bytes
    assert device.stats.bytes_received == after.bytes_sent
    assert device.stats.bytes_sent == after.bytes_received


# -- the emulator's baud rate --------------------------------------------------------------


def test_emulator_paces_bytes_by_its_clock() -> None:
    with DeviceEmulator(n_links=1, baud=10_000, enforce_baud=True) as device:
        byte = BITS_PER_BYTE / 10_000  # 1 ms a byte
        buffer = bytearray(10)
        assert device._due(buffer, 5.0, 4.9) == 0
        assert device._due(buffer, 5.0, 5.0) == 1
        assert device._due(buffer, 5.0, 5.0 + 3.5 * byte) == 4
        assert device._due(buffer, 5.0, 100.0) == 10
        assert device._due(bytearray(), 5.0, 100.0) == 0
    with pytest.raises(InputError, match="baud"):
        DeviceEmulator(n_links=1, baud=0)


@pytest.mark.wallclock
def test_enforced_baud_delays_every_exchange_by_its_wire_time() -> None:
    """At 9600 baud a HELLO exchange (10 + 12 bytes) cannot take less than 22.9 ms."""
    baud = 9_600
    with DeviceEmulator(n_links=2, baud=baud, enforce_baud=True) as device:
        link = SerialLink(port=device.port, baudrate=baud, reply_timeout=1.0)
        try:
            hello = len(encode_message(Hello(), seq=1)) + len(
                encode_message(HelloReply(2, 6, 1), seq=1)
            )
            start = time.monotonic()
            link.transact(Hello())
            took = time.monotonic() - start
            assert took >= hello * BITS_PER_BYTE / baud - 1e-4
            n = 6
            exchange = _encoded_period(2)[0]
            start = time.monotonic()
            lengths = tuple(int(v) for v in np.rint(device.actuators.goal[:-1] * 1e3))
            for k in range(n):
                link.transact(SetTargets(k, 1_000_000, lengths, 0))
            took = time.monotonic() - start
            assert took >= n * exchange * BITS_PER_BYTE / baud - 1e-4
            assert took < n * exchange * BITS_PER_BYTE / baud + 2.0  # not stuck either
        finally:
            link.close()


def _timed_run(
    scene: Scene, traj, *, enforce_baud: bool
) -> tuple[float, ControllerStatus, PeriodStats]:
    """Wall time (s) from start() to the end of ``traj`` played on the emulator at the defaults,
    the run's final status and its periods."""
    with (
        DeviceEmulator(
            n_links=scene.robot.n_links,
            geometry=scene.robot.cable_geometry(),
            initial=planned_positions(scene, 0.0),
            baud=DEFAULT_BAUD,
            enforce_baud=enforce_baud,
        ) as device,
        SerialController(port=device.port) as controller,
    ):
        controller.connect()
        controller.load(traj)
        start = time.monotonic()
        controller.start()
        status = controller.wait(3.0 * traj.n_samples * traj.period)
        wall = time.monotonic() - start
        assert status.state == "finished", status.reason
        assert status.targets_acked == traj.n_samples and not status.not_delivered
        stats = controller.period_stats()
        assert stats is not None
    return wall, status, stats


OVERRUN_SHARE = 0.2
"""Periods of a 50 Hz run that may overrun on a loaded test machine (on a quiet one: none,
README.md, "The wire"). Beside six CPU-burning processes 6 and 26 of 370 did (each counted,
and the run's length accounts for its lateness, which the test checks to 0.1 s); a wire too
slow for the period, as 115,200 baud was, overruns every one."""
EXCESS_SHARE = 0.05
"""How much longer than planned a run may take on a loaded machine (2.0 % seen beside six
CPU-burning processes; none but its start and end on a quiet one)."""


START_AND_END = 0.1
"""Seconds a run may take beyond its periods and their reported lateness: its start and its
end (once, whatever its length; 47 ms seen with six CPU-burning processes beside the suite)."""


@pytest.mark.wallclock
def test_first_reach_at_50_hz_on_an_enforced_line_finishes_on_time() -> None:
    """``scdm device-sim --enforce-baud`` in its own process (a device is another machine)
    at the default baud: a 50 Hz run of first_reach to 15 % of its path (7.5 s, 375
    periods; the whole path is the benchmark's) finishes on time: within its start and end
    of its planned time plus the lateness it reports, and within :data:`EXCESS_SHARE` of it.

    The planned time is one period per target (the last one waited out too). A
    late period is counted and restarts the schedule, so the run is longer by
    exactly the lateness its overruns report, and by nothing else (margin
    :data:`START_AND_END`); at most :data:`OVERRUN_SHARE` of the periods
    may overrun while the rest of the test suite loads the machine.
    """
    from benchmarks.bench_wire import whole_run

    run = whole_run(enforce_baud=True, share=0.15)
    status, stats, planned, paced = run.status, run.stats, run.planned, run.wall
    assert planned > 5.0
    assert status.state == "finished", status.reason
    assert status.targets_acked == run.n_targets and not status.not_delivered
    assert stats is not None and status.overruns == stats.overruns
    assert stats.period == pytest.approx(0.02)
    assert paced >= planned - 0.005 * planned  # bytes did take their time: never early
    assert abs(paced - planned - stats.lost) <= START_AND_END, (paced, planned, str(stats))
    assert paced - planned <= EXCESS_SHARE * planned, (paced, planned, str(stats))
    assert stats.overruns <= OVERRUN_SHARE * run.n_targets, str(stats)


def test_device_sim_options(capsys) -> None:
    from scdm.hardware import emulator

    with pytest.raises(SystemExit) as stop:
        emulator.main(["--links", "2", "--baud", "0"])
    assert stop.value.code == 2
    assert "'0' is not a standard baud rate" in capsys.readouterr().err
    args = emulator.build_parser().parse_args(["--enforce-baud", "--baud", "921600"])
    assert args.enforce_baud and args.baud == 921_600
    assert not emulator.build_parser().parse_args([]).enforce_baud
