"""The path editor's own rules on a real viser server, driven through its handles (no browser).

Typed numbers commit once (:mod:`scdm_app.state.commit`), a point that cannot
move is not selected and the browser that clicked it is told, undo and redo
go back to what was computed for a path before, the head reaches the path's
end exactly, "Look at the head" never zooms out, a scene file's angles are
written as they were read, and notifications go to the browser that acted.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import viser
from hypothesis import given, settings
from hypothesis import strategies as st

import scdm_app.compute.motion
from scdm import Scene, SlidingControlPoints, demo_scene_path
from scdm.hardware import SteppedClock
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.compute.planner import Planner
from scdm_app.panels.control import head_view
from scdm_app.state.commit import QUIET_S, Commits
from scdm_app.view.selection import NODE
from tests import test_app_server as on_server
from tests._helpers import open_app, recorded_moves, sent_pose, simulated_live, wait_for

TOL = 2e-5  # m; the scene is sent as float32
BROWSER = 7


class FakeClient:
    """A browser as far as notifications and the camera go."""

    def __init__(self, client_id: int = BROWSER) -> None:
        self.client_id = client_id
        self.notes: list[tuple[str, str]] = []
        self.camera = type("Camera", (), {})()
        self.camera.position = (3.0, -3.0, 2.0)
        self.camera.look_at = (0.0, 0.0, 0.0)

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notes.append((title, body))


class InputEvent:
    """What viser passes to a GUI input's callback when a browser changed it."""

    def __init__(self, target: object, client_id: int | None, client: object = None) -> None:
        self.target = target
        self.client_id = client_id
        self.client = client


def browser_sets(handle: Any, value: Any, client_id: int | None = BROWSER) -> None:
    """One GUI update message from a browser: viser stores the value, then calls back."""
    handle._impl.value = value
    for cb in list(handle._impl.update_cb):
        cb(InputEvent(handle, client_id))


def click(button: Any, client: object = None) -> None:
    for cb in list(button._impl.update_cb):
        cb(InputEvent(button, None if client is None else BROWSER, client))


def drag(app: App, points_mm: list[np.ndarray]) -> None:
    """Drag the handle through ``points_mm`` like a browser: start, updates, end."""
    handle = app.gizmo
    for phase, point in [("start", None)] + [("update", p) for p in points_mm] + [("end", None)]:
        target = handle if point is None else sent_pose(handle, point)
        app.handle_gizmo(type("Gizmo", (), {"phase": phase, "target": target})())


# The viser server, the demo scene and the app on them are test_app_server's fixtures.
server = on_server.server
demo = on_server.demo
shared = on_server.shared
app = on_server.app


# -- the commit rule ------------------------------------------------------------------------


def advance(clock: SteppedClock, seconds: float, *, waiters: int = 1) -> None:
    """Move ``clock`` once the commit thread waits on it (it starts at the first value),
    beside the ``waiters - 1`` other loops the clock paces."""
    assert wait_for(lambda: clock.waiting() >= waiters, 30.0)
    clock.advance(seconds)


@settings(max_examples=20)
@given(
    values=st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=1, max_size=8),
    pause=st.floats(0.0, 0.49),
)
def test_a_burst_of_values_commits_once_with_the_last(values: list[float], pause: float) -> None:
    """Values less than the quiet apart commit once, the last, a quiet after it."""
    clock = SteppedClock()
    applied: list[float] = []
    commits = Commits(quiet=0.5, clock=clock)
    try:
        for v in values:
            commits.submit("x", 1, v, applied.append)
            advance(clock, pause)  # the next key comes before the field went quiet
        assert not applied and commits.pending("x")
        advance(clock, 0.5 - pause - 1e-6)  # just before the quiet after the last
        assert not applied and commits.pending("x")
        advance(clock, 2e-6)
        assert applied == [values[-1]] and not commits.pending("x")
        clock.advance(10.0)
        assert applied == [values[-1]]  # once
    finally:
        commits.close()
        clock.close()


def test_a_flush_commits_at_once_and_only_once() -> None:
    clock = SteppedClock()
    applied: list[tuple[str, float]] = []
    commits = Commits(quiet=1.0, clock=clock)
    try:
        commits.submit("x", 1, 1.0, lambda v: applied.append(("x1", v)))
        commits.submit("x", 2, 2.0, lambda v: applied.append(("x2", v)))  # another browser
        commits.submit("y", 1, 3.0, lambda v: applied.append(("y1", v)))
        commits.flush("x")
        assert sorted(applied) == [("x1", 1.0), ("x2", 2.0)]
        assert commits.pending("y") and not commits.pending("x")
        advance(clock, 1.0)
        assert sorted(applied) == [("x1", 1.0), ("x2", 2.0), ("y1", 3.0)]
        clock.advance(5.0)
        assert len(applied) == 3
    finally:
        commits.close()
        clock.close()


def test_values_a_drag_streams_are_told_apart_from_typed_ones() -> None:
    clock = SteppedClock()
    commits = Commits(quiet=5.0, clock=clock)
    try:
        assert not commits.submit("h", 1, 1.0, lambda v: None)  # a first value: no stream
        advance(clock, 0.05)
        assert commits.submit("h", 1, 2.0, lambda v: None)  # 50 ms later in a drag
        assert not commits.submit("h", 2, 2.0, lambda v: None)  # another browser's first
        advance(clock, 0.1)  # exactly STREAM_GAP_S: no longer a stream
        assert not commits.submit("h", 1, 3.0, lambda v: None)  # a typing pace
    finally:
        commits.close()
        clock.close()


def test_a_failing_commit_is_reported_and_the_next_still_applies() -> None:
    clock = SteppedClock()
    errors: list[Exception] = []
    applied: list[float] = []
    commits = Commits(quiet=0.05, on_error=errors.append, clock=clock)
    try:

        def fail(_: float) -> None:
            raise RuntimeError("boom")

        commits.submit("x", 1, 1.0, fail)
        advance(clock, 0.05)
        assert [str(e) for e in errors] == ["boom"]
        commits.submit("x", 1, 2.0, applied.append)
        advance(clock, 0.05)
        assert applied == [2.0]
    finally:
        commits.close()
        clock.close()


def test_the_wall_clock_commits_after_the_quiet() -> None:
    """As ``scdm-app`` runs (no virtual clock): committed, not before the quiet."""
    applied: list[float] = []
    commits = Commits(quiet=0.2)
    try:
        t0 = time.monotonic()
        commits.submit("x", 1, 1.0, applied.append)
        commits.submit("x", 1, 2.0, applied.append)
        assert wait_for(lambda: bool(applied), 30.0)
        assert time.monotonic() - t0 >= 0.2 - 1e-3
        assert applied == [2.0]
    finally:
        commits.close()


def test_a_shortened_quiet_applies_to_the_next_value_on_the_wall_clock() -> None:
    """The thread waiting out a long quiet takes a later value's shorter one (10 s margin)."""
    applied: list[str] = []
    commits = Commits(quiet=20.0)
    try:
        commits.submit("x", 1, "slow", applied.append)
        time.sleep(0.2)  # its thread now waits out x's quiet
        commits.quiet = 0.05
        commits.submit("y", 1, "quick", applied.append)
        assert wait_for(lambda: bool(applied), 10.0)
        assert applied == ["quick"] and commits.pending("x")
    finally:
        commits.close()


@pytest.fixture()
def clock() -> Iterator[SteppedClock]:
    c = SteppedClock()
    yield c
    c.close()


@pytest.fixture()
def typed_app(server: viser.ViserServer, demo: Scene, clock: SteppedClock) -> Iterator[App]:
    """The demo app with its timers on ``clock``: a typed value commits when the test says."""
    a = open_app(server, demo, clock=clock)
    yield a
    a.close()


# -- Position (mm) --------------------------------------------------------------------------


def test_typing_a_position_moves_the_point_once_as_one_undo_step(
    typed_app: App, clock: SteppedClock
) -> None:
    app = typed_app
    app.select(4)
    assert app.wait_idle()
    before = app.editor.path.copy()
    undo_steps = len(app.editor._undo)
    moves = recorded_moves(app)
    y, z = (float(v) for v in before[4, 1:])
    for typed in ("1", "10", "105", "1050"):
        browser_sets(app.panels.position, (float(typed), y, z))
        app.redraw()  # a redraw meanwhile must not overwrite what is being typed
        assert app.wait_frame()
        assert app.panels.position.value == (float(typed), y, z)
        advance(clock, 0.2)  # typing pace
    np.testing.assert_array_equal(app.editor.path, before)  # nothing applied yet
    advance(clock, QUIET_S)
    assert app.wait_idle()
    assert len(moves) == 1 and moves[0][0] == 4
    np.testing.assert_array_equal(app.editor.path[4], [1050.0, y, z])
    assert len(app.editor._undo) == undo_steps + 1
    shown = np.asarray(app.view.nodes["points"].batched_positions, dtype=float)[4] / MM
    np.testing.assert_allclose(shown, [1050.0, y, z], atol=TOL / MM)
    app.undo()
    assert app.wait_idle()
    np.testing.assert_array_equal(app.editor.path, before)  # one undo takes it all back


def test_another_request_commits_the_typed_position_first(typed_app: App, demo: Scene) -> None:
    app = typed_app
    app.select(3)
    assert app.wait_idle()
    target = demo.path[3] + np.array([0.0, 0.0, 40.0])
    browser_sets(app.panels.position, tuple(float(v) for v in target))
    app.select(6)  # a click elsewhere, before the field went quiet: as a blur, it commits
    np.testing.assert_array_equal(app.editor.path[3], target)
    assert app.editor.selected == 6
    assert app.wait_idle()
    np.testing.assert_array_equal(app.editor.path[3], target)  # and nothing applies it again
    app.panels.commits.flush()
    assert len(app.editor._undo) == 1 and not app.panels.commits.pending("position")


def test_a_value_the_server_sets_applies_at_once(app: App, demo: Scene) -> None:
    app.select(2)
    assert app.wait_idle()
    app.panels.position.value = (1.0, 2.0, 3.0)
    np.testing.assert_array_equal(app.editor.path[2], [1.0, 2.0, 3.0])


# -- the head slider and its box ------------------------------------------------------------


def test_a_typed_head_is_drawn_once_it_commits_and_a_drag_at_once(
    typed_app: App, clock: SteppedClock
) -> None:
    app = typed_app
    heads: list[float] = []
    real = app.set_head
    app.set_head = lambda head: (heads.append(head), real(head))[-1]  # type: ignore[method-assign]
    for typed in (2.0, 23.0, 239.0, 2399.0):
        browser_sets(app.panels.head, typed)
        advance(clock, 0.15)  # typing pace: slower than a drag's stream
    assert heads == []
    advance(clock, QUIET_S)
    assert heads == [2399.0]
    heads.clear()
    streamed = [100.0 * step for step in range(1, 6)]
    for head in streamed:  # a slider drag: a value every 20 ms
        browser_sets(app.panels.head, head)
        advance(clock, 0.02)
    assert app.panels.commits.pending("head")
    assert heads and set(heads) <= set(streamed[1:])  # shown while dragging (edit mode)
    advance(clock, QUIET_S)
    assert not app.panels.commits.pending("head")
    assert app.editor.head == 500.0


def test_the_path_end_is_reachable_exactly(app: App) -> None:
    length = app.path_length()
    assert app.panels.head.precision >= 1  # the box takes a decimal
    assert app.panels.head.max >= length
    app.panels.head.value = math.ceil(length * 10.0) / 10.0  # the end mark, as typed
    assert app.wait_frame()
    assert app.frame is not None and app.frame.head == length
    end = SlidingControlPoints.from_scene(app.edited_scene()).follow(length)
    shown = np.asarray(app.view.nodes["joints"].batched_positions, dtype=float) / MM
    np.testing.assert_allclose(shown, end, atol=TOL / MM)


@pytest.fixture()
def live_app(clock: SteppedClock) -> Iterator[App]:
    with simulated_live(Scene.load(app_scene_path()), BROWSER, clock=clock) as app:
        yield app
        clock.close()  # first: the Live loop's braking at close then runs at once


def test_live_targets_are_only_committed_values(live_app: App, clock: SteppedClock) -> None:
    targets: list[float] = []
    real = live_app.device.live_target

    def live_target(head: float, client: int) -> str | None:
        targets.append(head)
        return real(head, client)

    def later(seconds: float) -> None:  # the Live loop waits on the clock too
        advance(clock, seconds, waiters=2)

    live_app.device.live_target = live_target  # type: ignore[method-assign]
    for step in range(1, 8):  # a slider drag streaming values
        browser_sets(live_app.panels.head, 5.0 * step)
        later(0.02)
    for typed in (6.0, 60.0):  # then a typed number
        browser_sets(live_app.panels.head, typed)
        later(0.15)
    assert targets == []
    later(QUIET_S)
    assert not live_app.panels.commits.pending("head")
    assert targets == [60.0]  # never an intermediate value
    length = live_app.path_length()
    browser_sets(live_app.panels.head, math.ceil(length * 10.0) / 10.0 + 0.1)
    later(QUIET_S)
    assert len(targets) == 2
    assert targets[1] == length  # past the end is the end, exactly


# -- selection --------------------------------------------------------------------------------


def test_clicking_path0_selects_nothing_and_tells_that_browser(app: App, demo: Scene) -> None:
    app.select(5)
    assert app.wait_idle()
    clicker, other = FakeClient(7), FakeClient(8)
    app.view._clicked(type("Click", (), {"instance_index": 0, "client": clicker})())
    assert app.wait_idle()
    assert app.editor.selected == 5
    assert [t for t, _ in clicker.notes] == ["path[0] is fixed"] and other.notes == []
    np.testing.assert_allclose(np.asarray(app.marker.handle.position) / MM, demo.path[5])
    app.select(len(demo.path) + 3, client=clicker)  # a hostile index: nothing either
    assert app.editor.selected == 5 and clicker.notes[-1][0] == "No such point"


def test_the_selected_point_is_highlighted_whatever_its_status(app: App, demo: Scene) -> None:
    from scdm_app.compute.frames import FINE

    assert app.frame is not None
    status = app.frame.point_status
    worst = int(np.argmax(status[1:])) + 1
    for index in (1, worst, len(demo.path) - 1):
        app.select(index)
        assert app.wait_idle()
        marker = app.marker.handle
        assert marker is not None and marker.visible and marker.name == NODE
        np.testing.assert_allclose(np.asarray(marker.position) / MM, demo.path[index], atol=0.1)
    assert int(status[worst]) > FINE, "the demo has a point that is not fine"


# -- undo and redo ----------------------------------------------------------------------------


def fresh_frame(scene: Scene, path: np.ndarray, head: float) -> Any:
    """The frame, region included, that a planner new to ``path`` computes."""
    planner = Planner(scene)
    return planner.with_region(planner.frame(path, head, version=0))


def surface_area(chunk: Any) -> float:
    tri = chunk.vertices[chunk.faces]
    return 0.5 * float(
        np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    )


def assert_same_region(mine: Any, theirs: Any) -> None:
    """The same shells: the same corners and surfaces (a shell's triangulation may differ)."""
    assert len(mine.region) == len(theirs.region)
    for a, b in zip(mine.region, theirs.region, strict=True):
        np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-6)
        assert surface_area(a) == pytest.approx(surface_area(b), rel=1e-6)
    assert mine.region_points == theirs.region_points
    np.testing.assert_array_equal(mine.region_hit, theirs.region_hit)


def test_a_drag_checks_only_new_cores_and_finds_every_contact(demo: Scene) -> None:
    """A drag frame keeps each grown block's and piece's contacts by its content; what it
    reports equals grown_contacts of the whole region at every frame, the blocks the point
    moves (into and out of obstacles) included."""
    from scdm.safety import grown_contacts

    planner = Planner(demo)
    path = np.asarray(demo.path, dtype=float).copy()
    planner.with_region(planner.frame(path, 900.0, version=0))
    rng = np.random.default_rng(8)
    for version, index in enumerate([7, 7, 7, 3, 3, 12], start=1):
        path = path.copy()
        path[index] += rng.normal(scale=60.0, size=3)
        planner.with_region(planner.frame(path, 900.0, version=version), dragging=True)
        region = planner._region
        assert region is not None and np.array_equal(
            region.control_points[-len(path) + 1 :], path[1:]
        )
        assert planner._piece_contacts(region) == grown_contacts(region, demo.obstacles)
        kept = planner._core_contacts
        assert kept is not None and len(kept[2]) <= len(region.cores)  # the current cores only


@settings(max_examples=10, deadline=None)
@given(moves=st.lists(st.tuples(st.integers(1, 119), st.floats(0.0, 1.0)), min_size=1, max_size=8))
def test_a_drag_frame_solves_up_to_the_head_as_the_whole_path_does(
    moves: list[tuple[int, float]],
) -> None:
    """A drag frame solves the path only up to the head; its snake, verdict, length and
    window count are the whole path's, wherever the point and the head are."""
    from benchmarks.bench_app import long_scene

    scene = long_scene(n_links=30, n_points=120, seed=3)
    planner = Planner(scene)
    path = np.asarray(scene.path, dtype=float).copy()
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    planner.with_region(planner.frame(path, length / 2, version=0))
    rng = np.random.default_rng(len(moves))
    for version, (index, where) in enumerate(moves, start=1):
        path = path.copy()
        path[index] += rng.normal(scale=8.0, size=3)
        head = where * length
        drag = planner.with_region(
            planner.frame(path, head, version=version, dragging=True), dragging=True
        )
        whole = Planner(scene).frame(path, head, version=version)
        assert (drag.valid, drag.problem) == (whole.valid, whole.problem)
        assert drag.path_length == pytest.approx(whole.path_length, rel=1e-12)
        assert drag.n_windows == whole.n_windows and drag.region_current
        if whole.valid:
            np.testing.assert_allclose(drag.joints, whole.joints, rtol=0, atol=1e-9 * length)
    end = planner.with_region(planner.frame(path, length / 2, version=99))  # the drag ended
    assert planner._region_held and planner._path is path and end.region_current


def test_undo_and_redo_restore_exactly_what_was_computed(app: App, demo: Scene) -> None:
    app.panels.head.value = 1500.0
    app.select(7)
    assert app.wait_idle()
    solver_before = app.planner._scp
    assert app.frame is not None and app.frame.region_current
    chunks_before = [id(c) for c in app.frame.region]
    drag(app, [demo.path[7] + np.array([0.0, 25.0, 10.0])])
    assert app.wait_idle(60)
    after = app.editor.path.copy()
    solver_after = app.planner._scp
    # Once the drag ends its region is the one that holds the new body, as if built afresh.
    assert app.frame is not None and app.frame.region_current and app.planner._region_held
    assert_same_region(app.frame, fresh_frame(demo, after, 1500.0))
    app.undo()
    assert app.wait_frame()
    assert app.planner._scp is solver_before  # reused, not recomputed
    assert app.frame is not None and app.frame.region_current
    assert [id(c) for c in app.frame.region] == chunks_before
    # ... and what it shows is what a fresh planner computes for the undone path
    frame = fresh_frame(demo, demo.path, 1500.0)
    np.testing.assert_allclose(app.frame.joints, frame.joints)
    assert [c.key for c in app.frame.region] == [c.key for c in frame.region]
    assert_same_region(app.frame, frame)
    assert app.wait_idle(60)
    assert app.analysis is not None and app.analysis.version == app.editor.version
    app.redo()
    assert app.wait_frame()
    np.testing.assert_array_equal(app.editor.path, after)
    assert app.planner._scp is solver_after and app.frame.region_current


def test_undo_and_redo_show_the_kept_rscp_plan_without_planning_again(
    app: App, demo: Scene, monkeypatch: pytest.MonkeyPatch
) -> None:
    app.select(7)
    assert app.wait_idle(60)
    motion_before = app.motion()
    assert motion_before is not None and motion_before.source == "R-SCP"
    drag(app, [demo.path[7] + np.array([0.0, 25.0, 10.0])])
    assert app.wait_idle(60)
    motion_after = app.motion()
    assert motion_after is not None and motion_after.source == "R-SCP"
    assert motion_after is not motion_before
    planned: list[Scene] = []
    real = scdm_app.compute.motion.plan_motion

    def counting(scene: Scene) -> object:
        planned.append(scene)
        return real(scene)

    monkeypatch.setattr(scdm_app.compute.motion, "plan_motion", counting)
    for step, expected in ((app.undo, motion_before), (app.redo, motion_after)):
        step()
        assert app.wait_idle(60)
        assert app.motion() is expected  # the plots and playback use R-SCP's timing at once
        assert app.rscp_state() == "R-SCP planned"
    assert planned == [], "nothing was planned again"
    drag(app, [demo.path[7] + np.array([0.0, -25.0, 5.0])])  # a new path is planned
    assert app.wait_idle(60)
    assert len(planned) == 1


# -- Look at the head -------------------------------------------------------------------------

coordinate = st.floats(-5.0, 5.0, allow_nan=False)
point = st.tuples(coordinate, coordinate, coordinate).map(np.array)


@given(position=point, look_at=point)
def test_look_at_the_head_never_zooms_out(position: np.ndarray, look_at: np.ndarray) -> None:
    joints = SlidingControlPoints.from_scene(Scene.load(demo_scene_path())).follow(1200.0) * MM
    diameter = 0.04
    target, camera = head_view(joints, position, look_at, diameter=diameter)
    np.testing.assert_array_equal(target, joints[-1])
    before = float(np.linalg.norm(position - look_at))
    after = float(np.linalg.norm(camera - target))
    span = 2.5 * float(np.linalg.norm(joints[-1] - joints[-6]))
    if before >= 4 * diameter:
        assert after <= before + 1e-9  # closer or as far, never farther
    assert 4 * diameter - 1e-9 <= after <= max(span, 4 * diameter) + 1e-9
    if before > 1e-6:  # it looks along the same direction as before
        d0 = (position - look_at) / before
        d1 = (camera - target) / after
        np.testing.assert_allclose(d0, d1, atol=1e-9)


def test_look_at_the_head_turns_only_the_clicking_browser(app: App) -> None:
    app.panels.head.value = 1000.0
    assert app.wait_frame()
    client = FakeClient()
    client.camera.position = (0.5, -0.2, 0.4)  # close to the scene already
    before = np.linalg.norm(np.subtract(client.camera.position, client.camera.look_at))
    click(app.panels.focus, client)
    assert app.frame is not None and app.frame.joints is not None
    np.testing.assert_allclose(client.camera.look_at, app.frame.joints[-1] * MM)
    after = np.linalg.norm(np.subtract(client.camera.position, client.camera.look_at))
    assert after <= before + 1e-9


# -- scene files --------------------------------------------------------------------------------


def test_a_saved_scene_says_the_limits_the_file_said(app: App) -> None:
    robot = json.loads(app.scene_json())["robot"]
    assert robot["joint_limit_deg"] == 30.0 and robot["planning_limit_deg"] == 30.0
    assert '"joint_limit_deg": 30.0' in app.scene_json()


# -- notifications ------------------------------------------------------------------------------


def test_notifications_go_to_the_browser_that_acted(server: viser.ViserServer) -> None:
    scene = Scene.load(demo_scene_path())
    short = Scene.from_dict({**scene.to_dict(), "path": scene.path[:2].tolist()})
    app = App(server, short)
    try:
        assert app.wait_idle(60)
        acting = FakeClient(7)
        app.delete_selected(client=acting)
        app.step_move(step=-1.0, alpha_deg=0.0, beta_deg=0.0, client=acting)
        assert not app.open_bundled("../nope", client=acting)
        assert not app.load_scene_text("{", name="broken", client=acting)
        titles = [t for t, _ in acting.notes]
        assert titles == ["Cannot delete", "Step move", "Cannot open", "Cannot open broken"]
        click(app.panels.delete, acting)  # through the button, too
        assert acting.notes[-1][0] == "Cannot delete"
    finally:
        app.close()


def test_two_browsers_typing_at_once_commit_once_each(
    typed_app: App, demo: Scene, clock: SteppedClock
) -> None:
    app = typed_app
    app.select(2)
    assert app.wait_idle()
    moves = recorded_moves(app)
    y, z = (float(v) for v in demo.path[2, 1:])
    for one, two in (("3", "4"), ("32", "45"), ("321", None)):
        browser_sets(app.panels.position, (float(one), y, z), 1)
        if two is not None:
            browser_sets(app.panels.position, (float(two), y, z), 2)
        advance(clock, 0.2)
    assert not moves
    advance(clock, QUIET_S)
    assert app.wait_idle()
    assert len(moves) == 2
    assert not app.panels.commits.pending("position")
    assert sorted(float(m[1][0]) for m in moves) == [45.0, 321.0]


def test_a_gizmo_pressed_and_let_go_leaves_no_undo_step() -> None:
    """Its pose comes back through metres a few ulps off: no edit (issue 18, defect 7)."""
    from scdm_app.state.editing import PathEditor

    rng = np.random.default_rng(7)
    base = Scene.load(demo_scene_path()).path
    tried = 0
    for _ in range(2000):
        index = int(rng.integers(1, len(base)))
        where = rng.uniform(-5000.0, 5000.0, 3)
        back = (where * MM) / MM  # the gizmo's round trip
        if np.array_equal(back, where):
            continue  # exact for this point: nothing to show
        tried += 1
        path = base.copy()
        path[index] = where
        editor = PathEditor(path)
        editor.select(index)
        version = editor.version
        editor.begin_gesture("browser")
        assert editor.move_dragged("browser", back)
        editor.end_gesture("browser")
        assert not editor.can_undo and editor.version == version
        np.testing.assert_array_equal(editor.path, path)
        editor.begin_gesture("browser")
        editor.move_dragged("browser", where + np.array([0.0, 0.0, 1e-3]))  # a real move
        editor.end_gesture("browser")
        assert editor.can_undo
    assert tried > 50
