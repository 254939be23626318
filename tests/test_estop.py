"""E-stop over a lossy link, on a real pty: it reaches the device or ends in a stated, safe outcome.

Frames are lost in both directions by the emulator (``loss_fraction``): a lost
frame is one the device never sees or a reply the host never gets.
"""

from __future__ import annotations

import functools
import time

import numpy as np
import pytest

from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.protocol import ESTOP_CONFIRM_TIMEOUT, Ack, DeviceState, SetTargets
from scdm.hardware.serial import SerialController
from tests import _helpers as helpers

LINKS = 4
TRIALS = 25


wait_for = functools.partial(helpers.wait_for, interval=0.001)
"""Polls every millisecond: e-stop latencies are measured to the millisecond."""


def start_moving(device: DeviceEmulator, controller: SerialController, trial: int) -> None:
    """Send the device a slow 4 mm move (away and back on alternate trials)."""
    link = controller.link
    assert link is not None
    goal = device.actuators.goal
    by = 4.0 if trial % 2 == 0 else -4.0
    lengths = tuple(int(v) for v in np.rint((goal[:-1] + by) * 1e3))
    reply = link.transact(SetTargets(trial, 2_000_000, lengths, int(np.rint(goal[-1] * 1e6))))
    assert reply == Ack(DeviceState.MOVING)


@pytest.mark.parametrize("loss", [0.0, 0.05, 0.2, 0.5])
def test_estop_reaches_the_device_or_says_it_did_not(loss: float) -> None:
    with DeviceEmulator(n_links=LINKS, loss_fraction=loss, seed=None) as device:
        controller = SerialController(port=device.port, reply_timeout=0.02, max_retries=60)
        with controller:
            controller.connect()
            outcomes = []
            for trial in range(TRIALS):
                start_moving(device, controller, trial)
                requested = time.monotonic()
                controller.emergency_stop(f"trial {trial}")
                assert wait_for(lambda: controller.status().state != "estop_pending", 1.0)
                status = controller.status()
                outcomes.append(status.state)
                stopped = device.stopped_at
                if status.state == "estopped":
                    # The host says "estopped" only on the device's word.
                    assert device.state == DeviceState.ESTOP
                    assert status.estop_confirmed_in is not None
                    assert status.estop_confirmed_in <= ESTOP_CONFIRM_TIMEOUT
                    assert stopped is not None and requested <= stopped
                    # The device stopped within the stated bound of the request (the host's
                    # own clock starts inside emergency_stop(), a little after `requested`).
                    assert stopped - requested <= ESTOP_CONFIRM_TIMEOUT
                else:
                    assert status.state == "estop_unconfirmed"
                    assert "E-STOP NOT CONFIRMED" in (status.reason or "")
                    assert wait_for(
                        lambda: device.state in (DeviceState.ESTOP, DeviceState.WATCHDOG),
                        device.watchdog_timeout + 0.2,
                    )
                assert np.all(device.actuators.velocities == 0.0)
                controller.reset()
                assert controller.status().state == "idle"
            assert len(outcomes) == TRIALS
            if loss == 0.0:
                assert outcomes == ["estopped"] * TRIALS


def test_estop_returns_at_once_and_a_cut_line_is_not_confirmed() -> None:
    device = DeviceEmulator(n_links=LINKS)
    with device, SerialController(port=device.port) as controller:
        controller.connect()
        start_moving(device, controller, 0)
        device.loss_fraction = 1.0  # cut the line: nothing gets through either way
        cut = time.monotonic()
        controller.emergency_stop("operator")
        # It returned before any confirmation could have come: still pending.
        assert controller.status().state == "estop_pending"
        assert wait_for(lambda: controller.status().state != "estop_pending", 1.0)
        status = controller.status()
        assert status.state == "estop_unconfirmed" and status.estop_confirmed_in is None
        assert status.reason is not None and "E-STOP NOT CONFIRMED" in status.reason
        assert "watchdog" in status.reason and "operator" in status.reason
        # The device never heard it; the host's silence lets its watchdog stop it.
        assert wait_for(lambda: device.state == DeviceState.WATCHDOG, 1.0)
        stopped = device.stopped_at
        assert stopped is not None and stopped - cut <= device.watchdog_timeout + 0.05
        assert np.all(device.actuators.velocities == 0.0)
        assert controller.status().state == "estop_unconfirmed"
        # The host keeps repeating: once the line is back, the device confirms.
        targets = device.stats.targets
        device.loss_fraction = 0.0
        assert wait_for(lambda: controller.status().state == "estopped", 1.0)
        assert device.state == DeviceState.ESTOP
        assert "confirmed late" in (controller.status().reason or "")
        assert device.stats.targets == targets  # no motion was sent meanwhile
        controller.reset()
        assert device.state == DeviceState.IDLE


def test_estop_heard_but_not_acknowledged_is_reported_unconfirmed() -> None:
    device = DeviceEmulator(n_links=LINKS)
    with device, SerialController(port=device.port) as controller:
        controller.connect()
        start_moving(device, controller, 0)
        device.drop_fraction = 1.0  # the device hears everything, the host hears nothing
        controller.emergency_stop("operator")
        assert wait_for(lambda: controller.status().state != "estop_pending", 1.0)
        assert device.state == DeviceState.ESTOP
        assert controller.status().state == "estop_unconfirmed"  # what the device confirmed


def test_estop_on_a_dead_port_is_not_reported_as_estopped() -> None:
    device = DeviceEmulator(n_links=LINKS).start()
    controller = SerialController(port=device.port)
    try:
        controller.connect()
        device.stop()  # the device side of the pty is gone
        assert wait_for(lambda: controller.status().state == "fault", 2.0)
        controller.emergency_stop("operator e-stop")
        assert wait_for(lambda: controller.status().state != "estop_pending", 1.0)
        status = controller.status()
        assert status.state == "estop_unconfirmed", status
        assert "E-STOP NOT CONFIRMED" in (status.reason or "")
        assert "after a fault" in (status.reason or "")
    finally:
        controller.close()
        device.stop()


def test_a_streamed_run_stops_on_a_lossy_link_and_sends_no_motion_after() -> None:
    from tests.test_serial_link import accounted, wave

    with DeviceEmulator(n_links=LINKS, loss_fraction=0.2, seed=4) as device:
        controller = SerialController(port=device.port, reply_timeout=0.02, max_retries=40)
        with controller:
            controller.connect()
            controller.load(wave(samples=400, links=LINKS))
            controller.start()
            assert wait_for(lambda: device.stats.targets > 20, 5.0)
            controller.emergency_stop("operator")
            assert wait_for(lambda: controller.status().state != "estop_pending", 1.0)
            status = controller.wait(2.0)
            assert status.state in ("estopped", "estop_unconfirmed")
            if status.state == "estopped":
                assert device.state == DeviceState.ESTOP
            targets = device.stats.targets
            time.sleep(0.3)
            assert device.stats.targets == targets
            assert accounted(status) and status.not_sent > 0
