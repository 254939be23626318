"""One browser controls the robot; the others watch (a real viser server, no browser).

Two browsers are faked the way viser calls the app: an event with a client id
and a client handle that takes notifications. The browser that connected the
controller (or holds control in Live) is the only one whose actions reach the
robot, its settings or the path it is to follow; a watcher is told why and
its control snaps back. The emergency stop stays open to every browser.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from scdm import Scene
from scdm.hardware import SimController, SteppedClock
from scdm.motion import Speed
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.robot.live import DEAD_MAN
from tests._helpers import loop_of, run_until, sent_pose, serve, simulated_live, wait_for

HOLDER, WATCHER = 11, 22


class Browser:
    """A browser's handle as far as notifications go."""

    def __init__(self, client_id: int) -> None:
        self.client_id = client_id
        self.notes: list[tuple[str, str]] = []

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notes.append((title, body))


class Event:
    """What viser passes to a GUI or gizmo callback from a browser."""

    def __init__(self, browser: Browser, target: object = None, phase: str = "") -> None:
        self.client_id = browser.client_id
        self.client = browser
        self.target = target
        self.phase = phase


def sets(handle: Any, value: Any, browser: Browser) -> None:
    """One GUI update from ``browser``: viser stores the value, then calls back."""
    handle._impl.value = value
    for cb in list(handle._impl.update_cb):
        cb(Event(browser, handle))


def clicks(button: Any, browser: Browser) -> None:
    for cb in list(button._impl.update_cb):
        cb(Event(browser, button))


def told_watching(browser: Browser) -> bool:
    return any("you are watching" in body for _, body in browser.notes)


@pytest.fixture()
def holder() -> Browser:
    return Browser(HOLDER)


@pytest.fixture()
def watcher() -> Browser:
    return Browser(WATCHER)


@pytest.fixture()
def connected(holder: Browser) -> Iterator[App]:
    """The holder's browser connected the simulated controller (virtual clock)."""
    with serve(Scene.load(app_scene_path()), origin_checked=False) as app:
        device = app.device
        device._make_controller = lambda: SimController(  # type: ignore[method-assign]
            realtime=False, approach_check=device._approach_check
        )
        sets(device.mode, "simulated", holder)
        clicks(device.connect, holder)
        assert device.robot.controller is not None and device.robot.holder() == HOLDER
        yield app


def test_a_watcher_cannot_disconnect_send_reset_or_change_the_settings(
    connected: App, holder: Browser, watcher: Browser
) -> None:
    device = connected.device
    controller = device.robot.controller
    assert controller is not None
    clicks(device.connect, watcher)  # Disconnect
    assert device.robot.controller is controller and told_watching(watcher)
    watcher.notes.clear()
    clicks(device.send, watcher)
    assert controller.status().n_targets == 0 and told_watching(watcher)
    resets: list[bool] = []
    controller.reset = lambda: resets.append(True)  # type: ignore[method-assign]
    clicks(device.reset, watcher)
    assert resets == []
    for handle, value in (
        (device.port, "/dev/ttyS9"),
        (device.baud, "9600"),  # one of the dropdown's rates
        (device.live_speed, 1.0),
        (device.range, "to the Send target"),  # would change what the holder's Send sends
        (device.send_target, 321.0),
    ):
        before = handle.value
        watcher.notes.clear()
        sets(handle, value, watcher)
        assert handle.value == before and told_watching(watcher)  # snapped back
    sets(device.mode, "serial", watcher)
    assert device.mode.value == "simulated" and device.robot.controller is controller
    sets(device.mode, "off", holder)  # even the holder disconnects first
    assert device.mode.value == "simulated"
    assert any("Disconnect the controller first" in b for _, b in holder.notes)
    # The holder's own changes stand.
    sets(device.port, "/dev/ttyS9", holder)
    assert device.port.value == "/dev/ttyS9"
    clicks(device.reset, holder)
    assert resets == [True]
    # The emergency stop is every browser's, and the Log says whose press it was.
    clicks(device.estop, watcher)
    assert controller.status().state.startswith("estop")
    pressed = [e.body for e in connected.panels.log.entries if e.title == "EMERGENCY STOP"]
    assert pressed == [f"Pressed by browser {watcher.client_id}: the robot is stopped."]
    clicks(device.connect, holder)
    assert device.robot.controller is None and device.robot.holder() is None


def test_a_watcher_cannot_edit_the_path_or_open_a_scene(
    connected: App, holder: Browser, watcher: Browser
) -> None:
    app = connected
    path = app.editor.path.copy()
    scene = app.scene
    up = np.array([0.0, 0.0, 40.0])
    handle = app.gizmo
    app.select(3)
    assert app.wait_frame()
    app.handle_gizmo(Event(watcher, handle, "start"))
    app.handle_gizmo(Event(watcher, sent_pose(handle, path[3] + up), "update"))
    app.handle_gizmo(Event(watcher, handle, "end"))
    app.move_point(3, path[3] + up, client=watcher)  # a typed position
    app.insert_after_selected(client=watcher)
    app.delete_selected(client=watcher)
    app.step_move(step=100.0, alpha_deg=5.0, beta_deg=0.0, client=watcher)
    target = app.tools.target
    app.tools.handle_target(Event(watcher, target, "start"))
    target.position = tuple((path[-1] + np.array([400.0, 0.0, 0.0])) * MM)
    app.tools.handle_target(Event(watcher, target, "update"))
    app.tools.handle_target(Event(watcher, target, "end"))
    np.testing.assert_array_equal(app.editor.path, path)
    assert not app.editor.can_undo
    assert app.wait_frame()
    shown = np.asarray(app.view.nodes["points"].batched_positions, dtype=float) / MM
    np.testing.assert_allclose(shown, path, atol=1e-3)  # the handle and points snapped back
    text = Scene.load(app_scene_path()).to_json()
    assert not app.load_scene_text(text, name="no_obstacle", client=watcher)
    sets(app.panels.scene_picker, "ccdhrm_demo", watcher)
    assert app.wait_frame()
    assert app.scene is scene and app.panels.scene_picker.value == scene.name
    # typed, insert, delete, step, upload, picker: told that browser
    assert sum("you are watching" in b for _, b in watcher.notes) == 6, watcher.notes
    notices = [b for _, b in app.panels.notices]  # a gizmo's browser is found by its id
    assert any("edit the path (drag)" in b for b in notices)
    assert any("edit the path (head target)" in b for b in notices)
    # The holder edits, undoes and redoes.
    app.move_point(3, path[3] + up, client=holder)
    assert not np.array_equal(app.editor.path, path)
    app.undo(client=watcher)
    assert not np.array_equal(app.editor.path, path)
    app.undo(client=holder)
    np.testing.assert_array_equal(app.editor.path, path)
    app.redo(client=watcher)
    np.testing.assert_array_equal(app.editor.path, path)
    # Once the controller is disconnected, nobody watches: anyone edits.
    clicks(app.device.connect, holder)
    app.move_point(3, path[3] + up, client=watcher)
    assert not np.array_equal(app.editor.path, path)


def test_in_live_only_the_holder_drives_and_nobody_opens_another_scene(
    holder: Browser, watcher: Browser
) -> None:
    with simulated_live(Scene.load(app_scene_path()), HOLDER) as app:
        device = app.device
        loop = loop_of(app)
        sets(device.live_speed, 0.25, holder)
        sets(device.live_speed, 1.0, watcher)  # would set the holder's jog speed
        assert device.live_speed.value == 0.25 and told_watching(watcher)
        assert wait_for(lambda: loop.view().sample is not None)
        sent: list[float] = []
        real = loop.command

        def command(cmd: Any, *, client: int | None) -> str | None:
            if isinstance(cmd, Speed):
                sent.append(cmd.fraction)
            return real(cmd, client=client)

        loop.command = command  # type: ignore[method-assign]
        clicks(device.forward, holder)
        assert sent == [0.25]  # the holder's speed, not the watcher's
        watcher.notes.clear()
        sets(device.live, False, watcher)  # Live off
        assert device.live_loop is loop and device.live.value
        assert any("holds control" in b for _, b in watcher.notes)
        app.move_point(3, app.editor.path[3] + 30.0, client=watcher)
        assert not app.editor.can_undo
        before = app.scene
        text = Scene.load(app_scene_path()).to_json()
        assert not app.load_scene_text(text, name="no_obstacle", client=watcher)
        assert not app.load_scene_text(text, name="no_obstacle", client=holder)
        assert any("turn Live off first" in b for _, b in holder.notes)
        assert app.wait_frame() and app.scene is before
        clicks(device.estop, watcher)  # still every browser's
        assert loop.join(10)


def test_a_watcher_cannot_scrub_or_play_what_the_holder_sends(
    connected: App, holder: Browser, watcher: Browser
) -> None:
    """The head slider is every browser's view: a watcher's scrub or Play moves the holder's."""
    app = connected
    panels = app.panels
    length = app.path_length()
    app.head_slider(0.5 * length, client=HOLDER)
    assert app.editor.head == pytest.approx(0.5 * length)
    app.preview_head(0.1 * length, client=WATCHER)  # a watcher's drag is not drawn
    app.head_slider(0.1 * length, client=WATCHER)  # nor is its commit taken
    assert app.editor.head == pytest.approx(0.5 * length)
    assert any("move the head slider" in b for _, b in panels.notices)  # found by its id
    clicks(panels.play, watcher)
    assert not app.playing and told_watching(watcher)
    assert panels.play.label == "Play"
    clicks(panels.play, holder)
    assert app.playing
    clicks(panels.play, holder)  # pause
    assert not app.playing


def test_take_over_stops_the_run_moves_control_and_is_logged(
    connected: App, holder: Browser, watcher: Browser
) -> None:
    device = connected.device
    controller = device.robot.controller
    assert controller is not None
    stops: list[bool] = []
    real_stop = controller.stop
    controller.stop = lambda: (stops.append(True), real_stop())[-1]  # type: ignore[method-assign]
    clicks(device.take, watcher)  # the ordinary way needs the holder's release
    assert device.robot.holder() == HOLDER
    clicks(device.take_over_button, watcher)
    assert device.robot.holder() == WATCHER and stops == [True]
    logged = [e.body for e in connected.panels.log.entries if e.title == "Control taken over"]
    assert logged == [
        f"Browser {WATCHER} took control of the robot from browser {HOLDER}; the robot was stopped."
    ]
    holder.notes.clear()
    clicks(device.send, holder)  # the former holder now watches
    assert controller.status().n_targets == 0 and told_watching(holder)
    clicks(device.take_over_button, watcher)  # its own control: nothing to stop, nothing logged
    assert stops == [True]
    assert [e.title for e in connected.panels.log.entries].count("Control taken over") == 1


def test_take_over_in_live_brakes_the_robot_and_hands_the_loop_over(
    holder: Browser, watcher: Browser
) -> None:
    with simulated_live(Scene.load(app_scene_path()), HOLDER) as app:
        device = app.device
        loop = loop_of(app)
        assert wait_for(lambda: loop.view().sample is not None)
        clicks(device.forward, holder)
        assert wait_for(lambda: loop.view().sample.head_speed > 0.0)
        clicks(device.take_over_button, watcher)
        assert device.robot.holder() == WATCHER
        assert wait_for(lambda: loop.view().sample.head_speed == 0.0)  # braked to rest
        assert "took over" in loop.view().command
        holder.notes.clear()
        clicks(device.forward, holder)
        assert any("holds control" in b for _, b in holder.notes)
        clicks(device.forward, watcher)  # the new holder drives
        assert wait_for(lambda: loop.view().sample.head_speed > 0.0)
        logged = [e.body for e in app.panels.log.entries if e.title == "Control taken over"]
        assert logged and f"from browser {HOLDER}" in logged[0]
        clicks(device.estop, holder)
        assert loop.join(10)


def test_the_drive_buttons_act_only_in_live(connected: App, holder: Browser) -> None:
    """Forward, Back and Stop motion need a Live follower: disabled without one (issue 18)."""
    device = connected.device
    drive = (device.forward, device.back, device.live_stop)
    assert all(b.disabled for b in drive)
    assert not device.take_over_button.disabled  # it acts on a connected robot, Live or not
    assert device.start_live(HOLDER) is None
    assert not any(b.disabled for b in drive)
    assert device.stop_live(HOLDER) is None
    assert wait_for(lambda: all(b.disabled for b in drive))
    clicks(device.connect, holder)  # Disconnect
    assert all(b.disabled for b in drive) and device.take_over_button.disabled


def test_jog_repeats_with_the_heartbeat_stops_without_it_and_is_the_holder_s_only(
    holder: Browser, watcher: Browser
) -> None:
    """Hold-to-jog: each heartbeat renews the speed; silence is the dead man (issue 18).

    On a virtual clock: the heartbeat's pace and the dead man's delay are the robot's time.
    """
    clock = SteppedClock()
    with simulated_live(Scene.load(app_scene_path()), HOLDER, clock=clock) as app:
        try:
            device = app.device
            loop = loop_of(app)
            jog = device.jog
            assert wait_for(lambda: clock.waiting() > 0, 60.0)  # the loop waits for a period
            assert run_until(clock, lambda: loop.view().sample is not None)
            jog.switched(WATCHER, 1, True)  # a watcher's switch goes back off, with the reason
            assert jog.jogging(WATCHER) == 0
            assert any("holds control" in b for _, b in app.panels.notices)
            jog.switched(HOLDER, 1, True)
            assert jog.jogging(HOLDER) == 1
            start, last_beat = loop.head_length(), clock.now()
            for _ in range(10):  # the page's heartbeat, 1.5 s of it
                jog.beat(HOLDER)
                last_beat = clock.now()
                clock.advance(0.15)
                sample = loop.view().sample
                assert sample is not None and sample.head_speed > 0.0  # never braked
            assert loop.head_length() > start
            # Silence (a frozen page): the loop's dead man brakes and the Log says why.
            assert run_until(clock, lambda: loop.view().sample.head_speed == 0.0, limit=10.0)
            assert clock.now() - last_beat >= DEAD_MAN  # not before the dead man's delay
            braked = [e.body for e in app.panels.log.entries if "no command from browser" in e.body]
            assert braked and f"browser {HOLDER}" in braked[-1]
            jog.switched(HOLDER, 1, False)
            jog.switched(HOLDER, -1, True)  # back, then off: a Stop
            jog.beat(HOLDER)
            assert run_until(clock, lambda: loop.view().sample.head_speed < 0.0, limit=10.0)
            jog.switched(HOLDER, -1, False)
            assert jog.jogging(HOLDER) == 0 and "stop" in loop.view().command
            assert run_until(clock, lambda: loop.view().sample.head_speed == 0.0, limit=10.0)
        finally:
            clock.close()
