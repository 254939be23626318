"""The Plots tab on a real viser server (no browser): the time cursor, its legend, seeking.

What is checked is what the handles send: the cursor axis's one split (the
vertical line), the series labels (the legend) and the Time (s) slider.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import viser
from hypothesis import given, settings
from hypothesis import strategies as st

from scdm import Scene, demo_scene_path
from scdm.hardware import SteppedClock
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app.compute.series import plot_series
from tests._helpers import loop_of, pace_until, serve, simulated_live, wait_for
from tests.test_app_server import click

NUMBER = re.compile(r"(-?\d+(?:\.\d+)?)$")
OWNER = 7


class SliderEvent:
    """What viser passes to a slider callback."""

    def __init__(self, target: object, client_id: int | None = None) -> None:
        self.target = target
        self.client = None
        self.client_id = client_id


def move(slider: Any, value: float) -> None:
    """Move a slider as a browser does: set its value, then run its callbacks."""
    slider.value = value
    for cb in list(slider._impl.update_cb):
        cb(SliderEvent(slider))


@pytest.fixture(scope="module")
def app() -> Iterator[App]:
    with serve(Scene.load(demo_scene_path()), origin_checked=False, idle=90) as a:
        motion = a.motion()
        assert motion is not None and motion.source == "R-SCP"
        yield a


def cursor_of(handle: viser.GuiUplotHandle) -> float | None:
    """The time (s) of the cursor line a chart is sent (None: not shown)."""
    axis = handle.axes[2]  # type: ignore[index]
    return float(axis["splits"][0]) if axis.get("show") else None


def legend_of(handle: viser.GuiUplotHandle) -> list[float | None]:
    """The numbers in a chart's legend labels, one per y series (None: no number)."""
    out: list[float | None] = []
    for s in handle.series[1:]:
        m = NUMBER.search(str(s.get("label", "")))
        out.append(float(m.group(1)) if m else None)
    return out


def settle(app: App, head: float | None = None, timeout: float = 10.0) -> None:
    assert app.wait_frame(timeout)
    if head is None:
        return
    deadline = time.monotonic() + timeout
    while abs(app.editor.head - head) > 1e-9 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert app.wait_frame(timeout)


def wait_still(app: App, timeout: float = 10.0) -> None:
    """Wait until the head stays put for three device poll periods, and is drawn."""
    deadline = time.monotonic() + timeout
    last = app.editor.head
    while time.monotonic() < deadline:
        time.sleep(0.3)
        assert app.wait_frame()
        if app.editor.head == last:
            return
        last = app.editor.head
    raise AssertionError("the head kept moving")


def charts(app: App) -> list[viser.GuiUplotHandle]:
    p = app.panels.plots
    return [p.speed_plot, p.angle_plot, p.head_plot]


def check_cursor_at_head(app: App) -> float:
    """Every chart's cursor is at the motion's time at the head; legends hold its values."""
    motion = app.panels.plots.motion
    assert motion is not None and motion is app.motion()
    head = app.frame.head  # type: ignore[union-attr]
    t = motion.time_at(head)
    series = plot_series(motion, app.scene)
    for handle in charts(app):
        shown = cursor_of(handle)
        assert shown == pytest.approx(t, abs=1e-9)
        data = handle.data
        # The cursor is drawn over the plotted data's time span.
        assert float(data[0][0]) <= shown <= float(data[0][-1]) + 1e-9
        want = [float(np.interp(t, data[0], column)) for column in data[1:]]
        assert legend_of(handle) == pytest.approx(want, abs=0.051)
    # The legend is the plotted series (peaks per bucket) at the cursor, not another quantity.
    joint = float(np.interp(t, series["t"], series["joint_speed"]))
    assert legend_of(app.panels.plots.speed_plot)[0] == pytest.approx(joint, abs=0.051)
    assert app.panels.plots.time.value == pytest.approx(round(t, 2), abs=1e-9)
    return t


@settings(max_examples=8, deadline=None)
@given(fraction=st.floats(0.0, 1.0))
def test_the_cursor_follows_the_head_slider(app: App, fraction: float) -> None:
    length = app.frame.path_length  # type: ignore[union-attr]
    head = round(fraction * length, 3)
    move(app.panels.head, head)
    settle(app, head)
    check_cursor_at_head(app)


def test_the_cursor_moves_with_playback(app: App) -> None:
    move(app.panels.head, 0.0)
    settle(app, 0.0)
    app.panels.speed.value = 2.0
    app.panels.loop.value = "off"
    app.panels.direction.value = "uncoil"
    seen: list[float] = []
    click(app.panels.play)
    try:
        deadline = time.monotonic() + 10.0
        while len(set(seen)) < 4 and time.monotonic() < deadline:
            t = cursor_of(app.panels.plots.speed_plot)
            if t is not None:
                seen.append(t)
            time.sleep(0.05)
    finally:
        if app.player.playing:
            click(app.panels.play)
    assert len(set(seen)) >= 4, "the cursor moved during playback"
    assert seen == sorted(seen), "uncoiling moves the cursor forward in time"
    settle(app)
    check_cursor_at_head(app)


@settings(max_examples=8, deadline=None)
@given(fraction=st.floats(0.0, 1.0))
def test_seeking_on_the_time_slider_sets_the_head(app: App, fraction: float) -> None:
    motion = app.panels.plots.motion
    assert motion is not None
    t = round(fraction * motion.duration, 2)
    move(app.panels.plots.time, t)
    head = motion.head_at(min(t, motion.duration))
    settle(app, head)
    assert app.editor.head == pytest.approx(head, abs=1e-9)
    # The cursor is where the operator sought, and the legend shows the values there.
    for handle in charts(app):
        assert cursor_of(handle) == pytest.approx(min(t, motion.duration), abs=1e-9)
        data = handle.data
        want = [float(np.interp(cursor_of(handle), data[0], column)) for column in data[1:]]
        assert legend_of(handle) == pytest.approx(want, abs=0.051)


def test_seeking_refuses_what_is_not_a_time(app: App) -> None:
    move(app.panels.head, 100.0)
    settle(app, 100.0)
    before = app.editor.head
    for bad in (float("nan"), float("inf")):
        move(app.panels.plots.time, bad)
        settle(app)
        assert app.editor.head == before
    move(app.panels.plots.time, 1e9)  # beyond the end: the end of the motion
    motion = app.panels.plots.motion
    assert motion is not None
    settle(app, motion.head_at(motion.duration))
    assert app.editor.head == pytest.approx(float(motion.head_lengths[-1]))


def test_a_new_scene_hides_the_cursor_until_its_motion_is_plotted(app: App) -> None:
    move(app.panels.head, 200.0)
    settle(app, 200.0)
    plots = app.panels.plots
    assert cursor_of(plots.speed_plot) is not None
    plots.clear()  # what a new scene does, before its motion is planned
    for handle in charts(app):
        assert cursor_of(handle) is None
        assert legend_of(handle) == [None] * (len(handle.series) - 1)
    assert plots.time.disabled and plots.motion is None
    plots.show_cursor(300.0)  # nothing to place it on
    assert cursor_of(plots.speed_plot) is None
    app.open_bundled(app.scene.name)
    assert app.wait_idle(90)
    # Plotted again for the new editing state: the cursor is back, at the new head.
    assert app.editor.head == 0.0 and not plots.time.disabled
    check_cursor_at_head(app)


def test_unchanged_cursor_sends_nothing(app: App, monkeypatch: pytest.MonkeyPatch) -> None:
    move(app.panels.head, 300.0)
    settle(app, 300.0)
    plots = app.panels.plots
    sent: list[str] = []
    original = type(plots.speed_plot).__setattr__

    def spy(self: Any, name: str, value: Any) -> None:
        if name in ("axes", "series", "data"):
            sent.append(name)
        original(self, name, value)

    monkeypatch.setattr(type(plots.speed_plot), "__setattr__", spy)
    plots.show_cursor(app.frame.head)  # type: ignore[union-attr]
    assert sent == []
    plots.show_cursor(app.frame.head + 50.0)  # type: ignore[union-attr]
    assert "axes" in sent and "series" in sent and "data" not in sent


def test_in_live_mode_the_cursor_follows_the_robots_commanded_head() -> None:
    """Live, simulated controller: the planned robot follows the stream; so does the cursor.

    The controller's periods run on a stepped clock: the robot's motion is the same on any
    machine, and the cursor is looked at between two periods.
    """
    clock = SteppedClock()
    with simulated_live(Scene.load(app_scene_path()), OWNER, clock=clock) as live_app:
        assert live_app.panels.plots.motion is not None and live_app.device.follow.value
        loop = loop_of(live_app)
        target = min(200.0, 0.5 * live_app.path_length())  # a few seconds of motion
        assert live_app.device.live_target(target, OWNER) is None
        seen = CursorTimes(live_app)
        assert pace_until(clock, lambda: seen.note(loop.head_length() == pytest.approx(target)))
        assert len(seen.times) >= 3 and seen.times == sorted(seen.times), "it moved forward"
        # At rest the planned robot (and the cursor) reach where the robot was commanded to.
        assert pace_until(clock, lambda: abs(live_app.editor.head - target) <= 1e-6)
        assert live_app.wait_frame()
        assert live_app.frame.head == pytest.approx(target)  # type: ignore[union-attr]
        check_cursor_at_head(live_app)


class CursorTimes:
    """The cursor's distinct times (s) after 0, noted each time a wait looks."""

    def __init__(self, app: App) -> None:
        self.app = app
        self.times: list[float] = []

    def note(self, done: bool) -> bool:
        """Note the time shown now; return ``done`` (a wait's condition, passed through)."""
        t = self.app.panels.plots.cursor_time
        if t is not None and t > 0.0 and (not self.times or t != self.times[-1]):
            self.times.append(t)
        return done


def test_during_a_controller_run_the_cursor_follows_the_run() -> None:
    """A sent trajectory on the simulated controller (its periods on a stepped clock): the
    planned robot follows the run, and the cursor too."""
    clock = SteppedClock()
    with serve(Scene.load(app_scene_path()), origin_checked=False) as run_app:
        assert run_app.panels.plots.motion is not None
        device = run_app.device
        assert device.follow.value
        device.simulated_clock = clock
        device.mode.value = "simulated"
        click(device.connect)
        click(device.send)
        controller = device.robot.controller
        assert controller is not None
        assert wait_for(lambda: clock.waiting() > 0, 20.0), "the run was accepted"
        seen = CursorTimes(run_app)
        assert pace_until(clock, lambda: seen.note(len(seen.times) >= 5))
        assert controller.status().state == "running"
        assert seen.times == sorted(seen.times), "the cursor moved forward with the run"
        click(device.stop)
        assert pace_until(clock, lambda: controller.status().state != "running")
        wait_still(run_app)  # the poll thread's last follow is drawn
        check_cursor_at_head(run_app)
        device.disconnect()
