"""E-stop and watchdog figures over a real pty, with frame loss injected in both directions.

For each loss rate the host (pyserial) sets the emulated device moving and
presses e-stop, many times, with two settings of the link: the defaults
``scdm send``, ``scdm teleop`` and the app use (``SerialController()``: a
100 ms reply timeout and 3 retries), and a tuned link (20 ms, 60 retries)
that rides out heavy loss. A trial first needs a working connection and a
moving device: with the defaults a lossy line often kills the link (4 lost
exchanges in a row), and the trial reconnects; the trials that could not
connect, or lost the link before the device moved, are counted apart. Of
the trials with a moving device it reports how long the device took to
acknowledge (the host's ``estop_confirmed_in``), how many trials the device
stopped within the 100 ms bound (by its own clock: it runs in this process),
how many the host reported as not confirmed, and how many it wrongly called
"estopped" (the device not in e-stop; this must be 0). Then the watchdog: a
host process is killed mid-motion and the time until the device stops is
measured; and a device process is hung (SIGSTOP) or killed and the time until
the host reports a fault.

Run: ``python -m benchmarks.bench_estop`` from the repository root (about a minute).
"""

from __future__ import annotations

import contextlib
import signal
import statistics
import time

import numpy as np

from benchmarks.processes import start_device_process, start_streaming_host
from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.errors import ControllerError, ControllerFault
from scdm.hardware.protocol import (
    ESTOP_CONFIRM_TIMEOUT,
    WATCHDOG_TIMEOUT,
    Ack,
    DeviceState,
    SetTargets,
)
from scdm.hardware.serial import SerialController

LINKS = 12
LOSSES = (0.0, 0.05, 0.2, 0.5)
TRIALS = 60
KILLS = 3
SETTINGS: dict[str, dict[str, float]] = {
    "defaults": {},  # what scdm send, scdm teleop and the app use
    "tuned": {"reply_timeout": 0.02, "max_retries": 60},
}
"""The link's settings per row: SerialController's own defaults, and a tuned link."""


def _wait(condition, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.0005)
    return condition()


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def _ready(device: DeviceEmulator, settings: str) -> SerialController | None:
    """A connected controller with the device reset, or None if the lossy line did not allow it."""
    controller = SerialController(port=device.port, **SETTINGS[settings])  # type: ignore[arg-type]
    try:
        controller.connect()
        if controller.status().state == "estopped":  # left latched by a trial that lost its link
            controller.reset()
    except (ControllerError, ControllerFault):
        controller.close()
        return None
    return controller


def estop_trials(loss: float, trials: int, settings: str = "defaults") -> dict[str, float | str]:
    """E-stop ``trials`` times on a moving device over a link losing ``loss`` of frames.

    Args:
        loss: fraction of frames lost in each direction.
        trials: e-stops to attempt.
        settings: a key of :data:`SETTINGS` (the link's reply timeout and retries).
    """
    confirm, device_stop, calls = [], [], []
    within = unconfirmed = false_estopped = moving = no_connect = no_move = 0
    with DeviceEmulator(n_links=LINKS, loss_fraction=loss) as device:
        controller: SerialController | None = None
        try:
            for k in range(trials):
                link = None if controller is None else controller.link
                if controller is None or link is None or link.dead is not None:
                    if controller is not None:
                        controller.close()
                    controller = _ready(device, settings)
                    if controller is None:
                        no_connect += 1
                        continue
                    link = controller.link
                assert link is not None
                goal = device.actuators.goal
                by = 4.0 if k % 2 == 0 else -4.0
                lengths = tuple(int(v) for v in np.rint((goal[:-1] + by) * 1e3))
                try:
                    reply = link.transact(SetTargets(k, 2_000_000, lengths, 0))
                except ControllerFault:
                    no_move += 1
                    continue
                if reply != Ack(DeviceState.MOVING):
                    no_move += 1
                    continue
                moving += 1
                requested = time.monotonic()
                controller.emergency_stop("benchmark")
                calls.append(time.monotonic() - requested)
                _wait(lambda c=controller: c.status().state != "estop_pending", 2.0)
                status = controller.status()
                stopped = device.stopped_at
                if status.state == "estopped":
                    if device.state != DeviceState.ESTOP:
                        false_estopped += 1
                    assert status.estop_confirmed_in is not None
                    confirm.append(status.estop_confirmed_in)
                else:
                    unconfirmed += 1
                    _wait(lambda: device.state != DeviceState.MOVING, WATCHDOG_TIMEOUT + 0.2)
                    stopped = device.stopped_at
                if stopped is not None and stopped >= requested:
                    device_stop.append(stopped - requested)
                    within += stopped - requested <= ESTOP_CONFIRM_TIMEOUT
                # A dead link's reset fails: the next trial reconnects and resets.
                with contextlib.suppress(ControllerError, ControllerFault):
                    controller.reset()
        finally:
            if controller is not None:
                controller.close()
    return {
        "loss": loss,
        "settings": settings,
        "trials": trials,
        "moving": moving,
        "no_connect": no_connect,
        "no_move": no_move,
        "call_median_ms": 1e3 * statistics.median(calls) if calls else float("nan"),
        "call_max_ms": 1e3 * max(calls) if calls else float("nan"),
        "confirm_median_ms": 1e3 * statistics.median(confirm) if confirm else float("nan"),
        "confirm_p95_ms": 1e3 * _percentile(confirm, 0.95) if confirm else float("nan"),
        "confirm_max_ms": 1e3 * max(confirm) if confirm else float("nan"),
        "stop_max_ms": 1e3 * max(device_stop) if device_stop else float("nan"),
        "stopped_within_bound": within / moving if moving else float("nan"),
        "unconfirmed": unconfirmed,
        "false_estopped": false_estopped,
    }


def host_kill_to_device_stop(runs: int) -> list[float]:
    """Seconds from SIGKILL of a streaming host process to the device's watchdog stop."""
    out = []
    for _ in range(runs):
        with DeviceEmulator(n_links=LINKS) as device:
            host = start_streaming_host(device.port, n_links=LINKS)
            try:
                _wait(lambda: device.actuators.moving, 3.0)
                time.sleep(0.3)
                host.send_signal(signal.SIGKILL)
                killed = time.monotonic()
                host.wait()
                _wait(lambda: device.state == DeviceState.WATCHDOG, 2.0)
                stopped = device.stopped_at
                assert stopped is not None and not device.actuators.moving
                out.append(stopped - killed)
            finally:
                host.kill()
                host.wait()
    return out


def device_failure_to_host_fault(how: signal.Signals) -> float:
    """Seconds from SIGSTOP (hung) or SIGKILL (killed) of the device to the host's fault."""
    device, port = start_device_process(n_links=LINKS)
    try:
        with SerialController(port=port) as controller:
            controller.connect()
            time.sleep(0.2)
            device.send_signal(how)
            failed = time.monotonic()
            _wait(lambda: controller.status().state == "fault", 3.0)
            return time.monotonic() - failed
    finally:
        device.send_signal(signal.SIGCONT)
        device.kill()
        device.wait()


def main() -> dict[str, object]:
    """Print and return the figures."""
    print(
        f"e-stop over a real pty, {LINKS}-link device, {TRIALS} trials per loss rate "
        f"(frames lost in both directions); bound {1e3 * ESTOP_CONFIRM_TIMEOUT:.0f} ms"
    )
    print(
        "| frame loss | link | trials moving (no connection / lost before moving) "
        "| confirmed: median / p95 / max (ms) | device stopped within bound "
        "| not confirmed | false 'estopped' | e-stop call returns: median / max (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for settings in SETTINGS:
        for loss in LOSSES:
            r = estop_trials(loss, TRIALS, settings)
            rows.append(r)
            print(
                f"| {100 * loss:.0f}% | {settings} | {r['moving']} of {r['trials']} "
                f"({r['no_connect']} / {r['no_move']}) "
                f"| {r['confirm_median_ms']:.2f} / {r['confirm_p95_ms']:.2f} / "
                f"{r['confirm_max_ms']:.2f} | {100 * r['stopped_within_bound']:.0f}% "
                f"| {r['unconfirmed']} | {r['false_estopped']} | {r['call_median_ms']:.2f} / "
                f"{r['call_max_ms']:.2f} |",
                flush=True,
            )
    kills = host_kill_to_device_stop(KILLS)
    print(
        f"watchdog {WATCHDOG_TIMEOUT} s: host killed mid-motion -> device stopped after "
        + ", ".join(f"{k:.3f}" for k in kills)
        + " s"
    )
    hung = device_failure_to_host_fault(signal.SIGSTOP)
    killed = device_failure_to_host_fault(signal.SIGKILL)
    print(f"device hung -> host fault after {hung:.3f} s; device killed -> {killed:.3f} s")
    return {"estop": rows, "kill_to_stop": kills, "hung_to_fault": hung, "killed_to_fault": killed}


if __name__ == "__main__":
    main()
