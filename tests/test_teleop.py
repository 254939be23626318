"""``scdm teleop``: scripted commands on the simulated controller and over a real pty."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

from scdm import MotionLimits, Scene
from scdm.cli.teleop import DEAD_MAN, MAX_WAIT, QUOTE_CHARS, EStop, Wait, parse_line
from scdm.errors import InputError
from scdm.motion import Speed, Stop, Target, finite_differences
from scdm.scene.bundled import bundled_scene_path

SCENE = bundled_scene_path("external_maintenance")
LIMITS = MotionLimits.from_scene(Scene.load(SCENE))


def _teleop(script: str, *extra: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "scdm", "teleop", str(SCENE), *extra],
        input=script,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _records(out: str) -> list[dict]:
    return [json.loads(line) for line in out.splitlines()]


def _check_limits(records: list[dict], start: float) -> None:
    """Commanded joints within v_max and a_max by finite differences, from rest to rest."""
    joints = np.array([r["joints"] for r in records])
    v, a = finite_differences(joints, LIMITS.period)
    assert v.max() <= LIMITS.v_max * (1 + 1e-9)
    assert a[1:].max() <= LIMITS.a_max * (1 + 1e-9)
    times = np.array([r["t"] for r in records])
    np.testing.assert_allclose(np.diff(times), LIMITS.period, rtol=1e-9)
    assert records[0]["head_length"] == pytest.approx(start, abs=LIMITS.v_max * LIMITS.period)


def test_parse_line() -> None:
    assert parse_line("target 1200", 1) == Target(1200.0)
    assert parse_line("  speed -0.5  # back", 2) == Speed(-0.5)
    assert parse_line("STOP", 3) == Stop()
    assert parse_line("estop", 4) == EStop()
    assert parse_line("wait 1.5", 5) == Wait(1.5)
    assert parse_line("   # a comment", 6) is None and parse_line("", 7) is None
    for text, message in [
        ("jump 3", "line 9: unknown command 'jump'"),
        ("target", "line 9: target takes 1 value"),
        ("speed fast", "line 9: speed: 'fast' is not a number"),
        ("speed 1.5", "line 9: speed 1.5 is outside -1 .. 1"),
        ("target nan", "line 9: target: 'nan' is not a finite number"),
        ("wait -1", "line 9: wait -1: seconds must not be negative"),
        ("stop now", "line 9: stop takes 0 value"),
    ]:
        with pytest.raises(InputError) as info:
            parse_line(text, 9)
        assert message in str(info.value)


def test_numbers_are_ascii_decimals_and_waits_are_bounded() -> None:
    """``float`` takes Arabic-Indic and fullwidth digits, underscores and "infinity"; we do not."""
    assert parse_line(f"wait {MAX_WAIT:g}", 1) == Wait(600.0)
    assert parse_line("speed -.5", 1) == Speed(-0.5) and parse_line("target 1e3", 1) == Target(1e3)
    ascii_only = "is not a number; write numbers in ASCII digits 0-9"
    for text, message in [
        (
            "target \u0663\u0660",
            f"line 4: target: '\\u0663\\u0660' {ascii_only}",
        ),  # Arabic-Indic 30
        ("target \uff13\uff10", f"line 4: target: '\\uff13\\uff10' {ascii_only}"),  # fullwidth 30
        ("wait \u0661", f"line 4: wait: '\\u0661' {ascii_only}"),
        ("speed 0_5", "line 4: speed: '0_5' is not a number"),
        ("target infinity", "line 4: target: 'infinity' is not a finite number"),
        ("target 1e999", "line 4: target: '1e999' is not a finite number"),
        ("wait 1e300", "line 4: wait 1e+300: at most 600 s"),
        ("wait 600.5", "line 4: wait 600.5: at most 600 s"),
    ]:
        with pytest.raises(InputError) as info:
            parse_line(text, 4)
        assert str(info.value) == message


def test_a_huge_bad_line_is_quoted_cut_to_200_characters() -> None:
    for text in ("x" * 20_000_000, "target " + "9" * 20_000_000, "speed " + "\u0663" * 3_000_000):
        with pytest.raises(InputError) as info:
            parse_line(text, 12)
        message = str(info.value)
        assert message.startswith("line 12: ") and "..." in message  # cut, and says so
        assert QUOTE_CHARS < len(message) < QUOTE_CHARS + 80  # the rest is a fixed text


def test_an_endless_wait_is_refused_after_braking() -> None:
    """``wait 1e300`` used to wait for ever; now it is a bad line: brake, exit 2."""
    done = _teleop("speed 1\nwait 0.2\nspeed 1\nwait 1e300\n", "--fast", "--from", "50")
    assert done.returncode == 2, done.stderr
    assert "error: line 4: wait 1e+300: at most 600 s" in done.stderr
    records = _records(done.stdout)
    assert records[-1]["state"] != "moving" and records[-1]["head_speed"] == 0.0


def test_a_script_ends_at_its_target_within_the_limits() -> None:
    done = _teleop(
        "target 140\nwait 0.3\nspeed -0.8\nwait 0.3\ntarget 120\n", "--fast", "--from", "100"
    )
    assert done.returncode == 0, done.stderr
    records = _records(done.stdout)
    assert records[-1]["head_length"] == 120.0 and records[-1]["state"] == "at_target"
    assert {r["command"] for r in records} >= {"target 140", "speed -0.8", "target 120"}
    assert all(len(r["joints"]) == 13 for r in records)
    assert records[-1]["tracking_error_mm"] is not None
    _check_limits(records, 100.0)
    # The run says what its periods cost; on the virtual clock none is late.
    periods = [line for line in done.stderr.splitlines() if line.startswith("periods: ")]
    assert len(periods) == 1 and periods[0].endswith("; 0 overruns"), done.stderr
    assert " periods of 20 ms: host work median " in periods[0]


def test_a_bad_line_brakes_to_rest_and_names_the_line() -> None:
    done = _teleop("speed 1\nwait 0.5\nspeed 1\nfly away\ntarget 10\n", "--fast", "--from", "50")
    assert done.returncode == 2
    assert "line 4: unknown command 'fly'" in done.stderr
    records = _records(done.stdout)
    assert records[-1]["state"] == "stopped" and records[-1]["head_speed"] == 0.0
    assert all(r["command"] != "target 10" for r in records)  # nothing after the bad line
    _check_limits(records, 50.0)


def test_dead_man_brakes_a_speed_motion_half_a_second_after_the_last_command() -> None:
    done = _teleop("speed 1\n", "--fast", "--from", "50")
    assert done.returncode == 0, done.stderr
    records = _records(done.stdout)
    first_speed = next(r["t"] for r in records if r["command"] == "speed 1")
    first_brake = next(r["t"] for r in records if "dead man" in r["command"])
    assert first_brake - first_speed == pytest.approx(DEAD_MAN, abs=1e-9)
    assert records[-1]["state"] == "stopped"
    _check_limits(records, 50.0)


def test_estop_is_exit_1() -> None:
    done = _teleop("speed 1\nwait 0.2\nestop\n", "--fast", "--from", "50")
    assert done.returncode == 1
    assert "line 3: emergency stop" in done.stderr


def test_unusable_options_are_exit_2() -> None:
    done = _teleop("", "--controller", "serial")
    assert done.returncode == 2 and "--port: is required" in done.stderr
    done = _teleop("", "--from", "-3")
    assert done.returncode == 2 and "head_length" in done.stderr


def _device_sim(links: int = 12, *options: str) -> tuple[subprocess.Popen, str]:
    """``scdm device-sim`` in a process: ``--links links``, or ``options`` (e.g. ``--scene``)."""
    device = subprocess.Popen(
        [sys.executable, "-m", "scdm", "device-sim", *(options or ("--links", str(links)))],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert device.stdout is not None
    port = device.stdout.readline().strip()
    assert port.startswith("/dev/pts/"), port
    return device, port


def at_30_mm() -> tuple[subprocess.Popen, str]:
    """The emulated robot where the scripts start it (30 mm): within the start tolerance."""
    return _device_sim(0, "--scene", str(SCENE), "--head", "30")


def test_teleop_over_a_pty_ends_at_the_target(tmp_path: pathlib.Path) -> None:
    device, port = at_30_mm()
    try:
        script = tmp_path / "script.txt"
        script.write_text("# a scripted move\ntarget 60\nwait 0.2\ntarget 40\n")
        with script.open() as stdin:
            done = subprocess.run(
                [sys.executable, "-m", "scdm", "teleop", str(SCENE), "--controller", "serial",
                 "--port", port, "--baud", "1000000", "--from", "30"],
                stdin=stdin, capture_output=True, text=True, timeout=120,
            )  # fmt: skip
        assert done.returncode == 0, done.stderr
        records = _records(done.stdout)
        assert records[-1]["head_length"] == 40.0 and records[-1]["state"] == "at_target"
        assert records[-1]["tracking_error_mm"] is not None
        _check_limits(records, 30.0)
    finally:
        device.kill()
        device.wait()


def test_a_killed_emulator_is_a_fault_within_a_second() -> None:
    device, port = at_30_mm()
    teleop = subprocess.Popen(
        [sys.executable, "-m", "scdm", "teleop", str(SCENE), "--controller", "serial",
         "--port", port, "--baud", "1000000", "--from", "30"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert teleop.stdin is not None and teleop.stdout is not None
        teleop.stdin.write("target 400\n")
        teleop.stdin.flush()
        for _ in range(20):  # a moving robot: the stream is on
            record = json.loads(teleop.stdout.readline())
        assert record["state"] == "moving"
        device.kill()
        killed = time.monotonic()
        device.wait()
        code = teleop.wait(timeout=10)
        assert time.monotonic() - killed < 1.0
        assert code == 1
        assert teleop.stderr is not None and "fault" in teleop.stderr.read()
    finally:
        teleop.kill()
        teleop.wait()
        device.kill()
        device.wait()
