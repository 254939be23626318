"""Live mode over a real pseudo-terminal: the app's controller panel, pyserial and the emulator.

The app connects its serial controller to a :class:`DeviceEmulator` serving
the protocol on a pty (what ``scdm device-sim`` runs), turns Live on and is
driven through the panel's requests, as its GUI callbacks drive it. What
the emulated drives do is read from the emulator itself: they move while
the operator drives, come to rest after the browser disconnects within the
time a_max needs (plus the drives' lag), and a device that vanishes ends
Live as a fault within a second.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import viser

from scdm import Scene, SlidingControlPoints
from scdm.hardware import DeviceEmulator, SerialController
from scdm.motion import Speed, Stop
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app.robot.live import DEAD_MAN
from tests._helpers import loop_of, wait_for
from tests.test_locate import measured

OWNER = 11
BAUD = 1_000_000
LAG = 0.3
"""Seconds the drives may trail the commanded stop: one poll of the loop, the link and the
drives' own lag (LAG_ALLOWANCE) with room for a loaded 2-core machine."""


@pytest.fixture()
def scene() -> Scene:
    return Scene.load(app_scene_path())


@pytest.fixture()
def rig(scene: Scene) -> Iterator[tuple[App, DeviceEmulator]]:
    # The device coiled where Live starts (a straight one is beyond the start tolerance).
    coiled = measured(SlidingControlPoints.from_scene(scene), 0.0)
    emulator = DeviceEmulator(n_links=scene.robot.n_links, initial=coiled).start()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = App(server, scene)
    try:
        assert app.wait_idle(60)
        device = app.device
        device.mode.value = "serial"
        device.port.value = emulator.port
        device.baud.value = str(BAUD)
        device._toggle_connect(None)
        assert isinstance(device.robot.controller, SerialController)
        assert device.start_live(OWNER) is None
        yield app, emulator
    finally:
        app.close()
        server.stop()
        emulator.stop()


class DriveRecorder:
    """Samples the emulated drives' positions (3N cables, drum) every 5 ms on a thread."""

    def __init__(self, emulator: DeviceEmulator) -> None:
        self.emulator = emulator
        self.t: list[float] = []
        self.x: list[np.ndarray] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.005):
            self.t.append(time.monotonic())
            self.x.append(self.emulator.actuators.joint_side())

    def stop(self) -> tuple[np.ndarray, np.ndarray]:
        self._stop.set()
        self._thread.join(1.0)
        return np.array(self.t), np.array(self.x)


def drive(app: App, seconds: float) -> None:
    """Hold Forward: repeat the speed command faster than the dead man."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        assert app.device.live_command(Speed(1.0), OWNER) is None
        time.sleep(DEAD_MAN / 4)


def drive_until(app: App, done: Callable[[], bool], timeout: float = 30.0) -> bool:
    """Hold Forward until ``done()`` (True) or ``timeout`` seconds (False).

    How far the robot gets in a second depends on how many periods a loaded
    machine runs; what is checked is where it gets to.
    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert app.device.live_command(Speed(1.0), OWNER) is None
        if done():
            return True
        time.sleep(DEAD_MAN / 4)
    return False


def test_live_over_a_pty_moves_the_drives_and_stop_brings_them_to_rest(rig) -> None:
    app, emulator = rig
    loop = loop_of(app)
    assert wait_for(lambda: loop.view().sample is not None)
    before = emulator.actuators.joint_side()

    def moved() -> float:
        return float(np.abs(emulator.actuators.joint_side() - before).max())

    assert drive_until(app, lambda: loop.head_length() > 20.0 and moved() > 0.1), moved()
    view = loop.view()
    assert view.telemetry is not None and view.telemetry.tracking_error < 5.0
    assert app.device.live_command(Stop(), OWNER) is None
    assert wait_for(lambda: loop.view().sample.state != "moving")
    assert wait_for(lambda: not emulator.actuators.moving, 2.0)
    assert wait_for(lambda: "actual" in app.view.nodes)  # the measured snake is drawn


def test_a_browser_disconnect_over_a_pty_brings_the_drives_to_rest_within_a_max(
    rig, scene: Scene
) -> None:
    app, emulator = rig
    loop = loop_of(app)
    assert wait_for(lambda: loop.view().sample is not None)
    drive(app, 1.0)
    sample = loop.view().sample
    assert sample.state == "moving"
    recorder = DriveRecorder(emulator)
    time.sleep(0.1)
    gone = time.monotonic()
    at_gone = loop.view().sample
    loop.client_gone(OWNER)  # what the server's disconnect hook calls
    brake = abs(sample.head_speed) / scene.limits.a_max  # the follower brakes within a_max
    assert wait_for(lambda: loop.view().sample.state != "moving", 5.0)
    time.sleep(brake + LAG + 0.2)
    t, x = recorder.stop()
    speed = np.abs(np.diff(x, axis=0)).max(axis=1) / np.diff(t)
    moving = t[1:][speed > 1e-3]
    assert moving.size and moving.max() <= gone + brake + LAG, (moving.max() - gone, brake)
    # It only slows down: the commanded head speed never rises after the disconnect. (The
    # drives' sampled speeds are not compared: a 5 ms sampler on a loaded machine sees the
    # emulator's updates in bursts, and a cable's speed also follows the path's shape.)
    settled = at_gone.t + 2 * scene.limits.period  # a step already under way may use Forward
    speeds = np.array([abs(s.head_speed) for s in list(loop.samples) if s.t >= settled])
    assert speeds.size > 1 and np.all(np.diff(speeds) <= 1e-9), speeds


def test_a_robot_found_mid_path_is_located_on_connecting_and_live_starts_there(
    scene: Scene,
) -> None:
    """A device left at 300 mm by another program: Live goes on from 300, not from 0."""
    solver = SlidingControlPoints.from_scene(scene)
    emulator = DeviceEmulator(n_links=scene.robot.n_links, initial=measured(solver, 300.0)).start()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = App(server, scene)
    try:
        assert app.wait_idle(60)
        device = app.device
        device.mode.value, device.port.value, device.baud.value = "serial", emulator.port, str(BAUD)
        device._toggle_connect(None)
        assert wait_for(lambda: "located at head 300.0 mm" in device.info.content, 5.0)
        assert device.start_live(OWNER) is None
        loop = loop_of(app)
        assert wait_for(lambda: loop.view().sample is not None)
        assert loop.view().sample.head_length == pytest.approx(300.0, abs=0.05)  # um encoders
        assert loop.view().telemetry is None or loop.view().telemetry.tracking_error < 1.0
    finally:
        app.close()
        server.stop()
        emulator.stop()


def test_a_vanished_device_ends_live_as_a_fault_within_a_second(rig) -> None:
    app, emulator = rig
    loop = loop_of(app)
    assert wait_for(lambda: loop.view().sample is not None)
    drive(app, 0.5)
    app.device.live_command(Speed(1.0), OWNER)
    emulator.stop()  # the pty closes: the device is gone
    killed = time.monotonic()
    assert loop.join(5.0)
    assert time.monotonic() - killed < 1.0
    assert loop.view().error is not None
    assert wait_for(lambda: "Live ended" in app.device.live_info.content, 5.0)


def test_live_on_a_device_far_from_the_start_is_refused_before_anything_moves(
    scene: Scene,
) -> None:
    """A fresh device lies straight, far from the coiled start: Live ends saying why."""
    emulator = DeviceEmulator(n_links=scene.robot.n_links).start()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = App(server, scene)
    try:
        assert app.wait_idle(60)
        device = app.device
        device.mode.value, device.port.value, device.baud.value = "serial", emulator.port, str(BAUD)
        device._toggle_connect(None)
        before = emulator.actuators.positions
        assert device.start_live(OWNER) is None
        assert wait_for(lambda: "Live ended" in device.live_info.content, 10.0)
        assert "refused before moving" in device.live_info.content
        assert "start tolerance" in device.live_info.content
        np.testing.assert_array_equal(emulator.actuators.positions, before)  # nothing moved
    finally:
        app.close()
        server.stop()
        emulator.stop()
