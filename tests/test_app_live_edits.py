"""Every kind of path edit in Live mode reaches the robot, or is refused and taken back.

A real viser server, the simulated controller on a stepped clock (the robot's
time moves as the test says, on any machine) and the app's own requests (the
ones its GUI and gizmo callbacks make). The path's control
lines are 200 mm long. The robot first holds the head at 40 mm, on the line
from path[0] to path[1]; the tests that edit behind the head drive it on to
250 mm, on the line from path[1] to path[2], so that moving, deleting or
inserting after point 1 changes a control line the body lies on.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scdm import Scene
from scdm.hardware import SteppedClock
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.robot.live import LiveLoop, _edit_refusal
from tests._helpers import (
    loop_of,
    pace_until,
    run_until,
    sent_pose,
    serve,
    simulated_live,
    wait_for,
)

OWNER = 11
HEAD = 40.0
BEYOND = 250.0


class Browser:
    """A browser as far as notifications go."""

    def __init__(self, client_id: int = OWNER) -> None:
        self.client_id = client_id
        self.notes: list[tuple[str, str]] = []

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notes.append((title, body))


class Gizmo:
    def __init__(self, target: object, phase: str, client_id: int | None = None) -> None:
        self.target, self.phase, self.client_id, self.client = target, phase, client_id, None


@pytest.fixture()
def live_app() -> Iterator[App]:
    clock = SteppedClock()
    with simulated_live(Scene.load(app_scene_path()), OWNER, clock=clock) as app:
        try:
            assert wait_for(lambda: clock.waiting() > 0, 60.0)  # the follower is built
            drive_to(app, HEAD)
            yield app
        finally:
            clock.close()


def drive_to(app: App, head: float) -> None:
    loop = loop_of(app)
    clock = app.device.simulated_clock
    assert clock is not None
    assert app.device.live_target(head, OWNER) is None
    assert run_until(clock, lambda: at_rest(loop) and loop.head_length() == head, limit=60.0)


def at_rest(loop: LiveLoop) -> bool:
    sample = loop.view().sample
    return sample is not None and sample.state != "moving"


def followed(loop: LiveLoop) -> np.ndarray:
    follower = loop._follower
    assert follower is not None
    return follower.model.solver.path


def reaches_the_follower(app: App) -> bool:
    """The loop follows the path on screen: its thread built the path's follower (in wall
    time) and a period took it (on the stepped clock when there is one)."""
    loop = loop_of(app)
    clock = app.device.simulated_clock
    return pace_until(clock, lambda: np.array_equal(followed(loop), app.editor.path))


def drag(app: App, index: int, offset: np.ndarray) -> None:
    app.select(index)
    assert app.wait_frame()
    start = app.editor.path[index].copy()
    handle = app.gizmo
    app.handle_gizmo(Gizmo(handle, "start"))
    app.handle_gizmo(Gizmo(sent_pose(handle, start + offset), "update"))
    app.handle_gizmo(Gizmo(handle, "end"))


UP = np.array([0.0, 0.0, 30.0])
EDITS: dict[str, Callable[[App, int], None]] = {
    "drag": lambda app, i: drag(app, i, UP),
    "typed position": lambda app, i: app.move_point(i, app.editor.path[i] + UP),
    "insert": lambda app, i: (app.select(i), app.insert_after_selected()),  # type: ignore[func-returns-value]
    "delete": lambda app, i: (app.select(i), app.delete_selected()),  # type: ignore[func-returns-value]
}


@pytest.mark.parametrize("kind", list(EDITS))
def test_an_edit_ahead_of_the_head_reaches_the_follower(live_app: App, kind: str) -> None:
    before = live_app.editor.path.copy()
    EDITS[kind](live_app, 3)
    assert not np.array_equal(live_app.editor.path, before)
    assert reaches_the_follower(live_app)


def test_undo_and_redo_ahead_of_the_head_reach_the_follower(live_app: App) -> None:
    before = live_app.editor.path.copy()
    live_app.move_point(4, before[4] + UP)
    edited = live_app.editor.path.copy()
    assert reaches_the_follower(live_app)
    live_app.undo()
    np.testing.assert_array_equal(live_app.editor.path, before)
    assert reaches_the_follower(live_app)
    live_app.redo()
    np.testing.assert_array_equal(live_app.editor.path, edited)
    assert reaches_the_follower(live_app)


@pytest.mark.parametrize("kind", list(EDITS))
def test_an_edit_behind_the_head_is_refused_taken_back_and_said(live_app: App, kind: str) -> None:
    browser = Browser()
    live_app.panels.notify = _recording(live_app.panels.notify, browser)  # type: ignore[method-assign]
    drive_to(live_app, BEYOND)
    before = live_app.editor.path.copy()
    can_undo = live_app.editor.can_undo
    EDITS[kind](live_app, 1)
    np.testing.assert_array_equal(live_app.editor.path, before)  # rolled back on screen
    assert live_app.editor.can_undo == can_undo  # as if it never happened
    assert live_app.wait_frame()
    shown = np.asarray(live_app.view.nodes["points"].batched_positions, dtype=float) / MM
    np.testing.assert_allclose(shown, before, atol=1e-3)
    assert any("refused" in t and "where the body already is" in b for t, b in browser.notes)
    assert np.array_equal(followed(loop_of(live_app)), before)
    # A later edit ahead of the head is not refused because of it.
    live_app.step_move(step=150.0, alpha_deg=5.0, beta_deg=0.0)
    assert len(live_app.editor.path) == len(before) + 1
    assert reaches_the_follower(live_app)


def test_undo_and_redo_behind_the_head_are_refused(live_app: App) -> None:
    """Edits made while point 2 was ahead; the head then passes it: neither comes back."""
    before = live_app.editor.path.copy()
    live_app.move_point(2, before[2] + UP)
    first = live_app.editor.path.copy()
    live_app.move_point(2, first[2] + UP)
    live_app.undo()  # redo would bring the second edit back
    np.testing.assert_array_equal(live_app.editor.path, first)
    assert reaches_the_follower(live_app)
    drive_to(live_app, BEYOND)
    for step in (live_app.undo, live_app.redo):
        step()
        np.testing.assert_array_equal(live_app.editor.path, first)
        assert live_app.editor.can_undo and live_app.editor.can_redo  # history kept
        assert np.array_equal(followed(loop_of(live_app)), first)
    assert sum("refused" in t for t, _ in live_app.panels.notices) >= 2


def test_a_head_target_drag_reaches_the_follower(live_app: App) -> None:
    """The head target grows the path by step moves: handed to Live like every edit."""
    before = live_app.editor.path.copy()
    target = live_app.tools.target
    live_app.tools.handle_target(Gizmo(target, "start"))
    target.position = tuple((before[-1] + np.array([500.0, 0.0, 0.0])) * MM)
    live_app.tools.handle_target(Gizmo(target, "update"))
    live_app.tools.handle_target(Gizmo(target, "end"))
    assert len(live_app.editor.path) > len(before)
    assert reaches_the_follower(live_app)
    assert loop_of(live_app).head_length() == HEAD  # in Live the head stays the robot's


def test_a_refusal_of_the_follower_itself_puts_the_screen_back(live_app: App) -> None:
    """An edit the quick check lets through but ``with_path`` refuses is taken back too."""
    loop = loop_of(live_app)
    before = live_app.editor.path.copy()
    bad = before.copy()
    bad[1] = bad[1] + UP
    loop._refuse(live_app.scene.with_path(bad), "kept out")  # not the handed path: ignored
    assert not loop.refusals
    live_app.move_point(3, before[3] + UP)
    handed = live_app.scene.with_path(live_app.editor.path)
    loop._refuse(handed, "the follower said no")
    assert wait_for(lambda: np.array_equal(live_app.editor.path, before), 10)
    assert any("the follower said no" in b for _, b in live_app.panels.notices)


def test_a_step_made_before_the_head_leaves_keeps_ahead_of_a_moving_head() -> None:
    """The quick check keeps the braking distance and the build time ahead of a moving head."""
    scene = Scene.load(app_scene_path())
    path = scene.path
    moved = path.copy()
    moved[2] = moved[2] + UP  # its control line starts at 200 mm
    limits = scene.limits
    assert _edit_refusal(path, moved, 100.0, 0.0, limits) is None
    # at 50 mm/s the head gets 25 mm farther in the build time, and brakes in 2.5 mm
    assert _edit_refusal(path, moved, 170.0, 50.0, limits) is None
    refusal = _edit_refusal(path, moved, 175.0, 50.0, limits)
    assert refusal is not None and "control point 2" in refusal and "200.0 mm" in refusal
    assert _edit_refusal(path, path, 1e9, 50.0, limits) is None  # no change, nothing refused


def _recording(notify: Callable[..., None], browser: Browser) -> Callable[..., None]:
    def record(title: str, body: str, *, error: bool = False, client: Any = None) -> None:
        browser.notes.append((title, body))
        notify(title, body, error=error, client=client)

    return record


_edit_steps = st.lists(
    st.tuples(
        st.sampled_from(["move", "insert", "delete", "undo", "redo", "step"]),
        st.integers(1, 12),
        st.floats(-40.0, 40.0),
    ),
    min_size=1,
    max_size=6,
)


@settings(
    max_examples=5,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(steps=_edit_steps)
def test_any_edits_leave_the_screen_on_the_path_the_robot_follows(
    live_app: App, steps: list
) -> None:
    """Whatever is accepted or refused, at rest the screen shows the followed path."""
    if loop_of(live_app).head_length() != BEYOND:
        drive_to(live_app, BEYOND)
    for kind, index, offset in steps:
        index = min(index, len(live_app.editor.path) - 1)
        if kind == "move":
            live_app.move_point(index, live_app.editor.path[index] + np.array([0.0, 0.0, offset]))
        elif kind in ("insert", "delete"):
            live_app.select(index)
            (live_app.insert_after_selected if kind == "insert" else live_app.delete_selected)()
        elif kind == "undo":
            live_app.undo()
        elif kind == "redo":
            live_app.redo()
        else:
            live_app.step_move(step=120.0, alpha_deg=offset / 2.0, beta_deg=0.0)
    assert reaches_the_follower(live_app)
    path = live_app.editor.path
    # the control lines up to the head (path[1] to path[2] holds it) are the ones it started on
    np.testing.assert_array_equal(path[:3], Scene.load(app_scene_path()).path[:3])


def test_an_edit_made_while_live_starts_reaches_the_follower(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The edit lands between Live reading the path and Live being on: it must be in the
    path the loop starts on, or be handed to the loop, never only on screen."""
    with serve(Scene.load(app_scene_path()), origin_checked=False) as app:
        app.device.mode.value = "simulated"
        app.device._toggle_connect(None)
        assert app.device.robot.controller is not None
        last = len(app.editor.path) - 1
        moved = app.editor.path[last] + UP
        editing = threading.Thread(target=lambda: app.move_point(last, moved))
        real = app.edited_scene

        def edited_scene_then_an_edit() -> Scene:
            scene = real()
            editing.start()  # another browser's typed position, at the worst moment
            editing.join(0.5)  # it waits for Live to be on (with the race it went through)
            return scene

        monkeypatch.setattr(app, "edited_scene", edited_scene_then_an_edit)
        assert app.device.start_live(OWNER) is None
        monkeypatch.undo()
        editing.join(30.0)
        np.testing.assert_array_equal(app.editor.path[last], moved)
        assert wait_for(lambda: loop_of(app)._follower is not None, 60)  # built on its thread
        assert reaches_the_follower(app)


def test_no_scene_opens_under_live_even_past_the_callers_check(live_app: App) -> None:
    """open_scene itself refuses while Live runs: a browser's open that passed its check just
    before Live started must not swap the scene the robot follows."""
    followed_path = live_app.editor.path.copy()
    browser = Browser(OWNER)
    assert not live_app.open_scene(Scene.load(app_scene_path()), client=browser)
    assert live_app.wait_idle(60)
    np.testing.assert_array_equal(live_app.editor.path, followed_path)
    assert [t for t, _ in browser.notes] == ["Scene not opened"]


def test_live_does_not_start_while_another_scene_is_opening() -> None:
    with serve(Scene.load(app_scene_path()), origin_checked=False) as app:
        app.device.mode.value = "simulated"
        app.device._toggle_connect(None)
        with app.lock:  # an open accepted, not drawn yet (the worker takes it under this lock)
            app._pending_scene = Scene.load(app_scene_path())
            refusal = app.device.start_live(OWNER)
        assert refusal == "Another scene is opening; turn Live on once it is shown."
        assert app.device.live_loop is None
        app.redraw()
        assert app.wait_idle(60) and not app.scene_pending()
        assert app.device.start_live(OWNER) is None
