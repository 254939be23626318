"""The verdict beside Send, send from anywhere, the device status, the log and the problem rows.

Driven through the app's handles on a real viser server (no browser), with
the real simulated controller and, for the serial reconnect, scdm's device
emulator on a real pty.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import viser
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scdm import Scene, SlidingControlPoints, check_body, demo_scene_path
from scdm.hardware import plan_from_current
from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.trajectory import check_trajectory
from scdm.safety import first_contact
from scdm.scene import bundled_scene_path
from scdm.scene.obstacles import Sphere
from scdm_app import App
from scdm_app._markup import md_text
from scdm_app._units import MM
from scdm_app.compute import verdict as _verdict
from scdm_app.compute.problems import point_near
from scdm_app.compute.verdict import SendRequest, VerdictRunner, judge, path_length
from scdm_app.panels.problems import NO_ROW, problem_rows
from scdm_app.state.log import LOG_ENTRIES
from tests import test_app_server as on_server
from tests._helpers import SharedApp, open_app, shared_app, wait_for


def click(button: object) -> None:
    """Fire a button's callbacks as a browser's click does."""
    event = type("Click", (), {"target": button, "client": None, "client_id": None})()
    for cb in list(button._impl.update_cb):  # type: ignore[attr-defined]
        cb(event)


server = on_server.server  # test_app_server's: a viser server on a free port


@pytest.fixture(scope="module")
def shared_demo() -> Iterator[SharedApp]:
    """One demo app for the module's tests (reset before each: :class:`SharedApp`)."""
    with shared_app(Scene.load(demo_scene_path())) as s:
        yield s


@pytest.fixture(scope="module")
def shared_feeder() -> Iterator[SharedApp]:
    with shared_app(Scene.load(bundled_scene_path("feeder_cavity"))) as s:
        yield s


@pytest.fixture()
def demo_app(shared_demo: SharedApp) -> App:
    return shared_demo.fresh()


@pytest.fixture()
def feeder_app(shared_feeder: SharedApp) -> App:
    return shared_feeder.fresh()


def first_violation(scene: Scene, start: float, stop: float):
    """The controller's own first refusal of the motion from ``start`` to ``stop``."""
    violations = check_trajectory(plan_from_current(scene, head_length=start, stop=stop))
    return min(violations, key=lambda v: (v.first_time, v.index)) if violations else None


# -- the verdict ------------------------------------------------------------------------------


def test_the_demo_verdict_names_the_first_refusal_and_where_it_is(demo_app: App) -> None:
    device = demo_app.device
    assert device.wait_verdict()
    verdict = device.verdict_now
    assert verdict is not None and not verdict.executable and not verdict.sendable
    scene = demo_app.edited_scene()
    first = first_violation(scene, 0.0, path_length(scene))
    assert first is not None and first.quantity == "joint angle"
    assert first.name in verdict.text and "joint angle" in verdict.text
    assert verdict.joint == first.index
    assert verdict.point is not None and verdict.point >= 1  # path[0] is fixed
    assert f"control point {verdict.point}" in verdict.text
    assert verdict.head is not None and 0.0 < verdict.head < 200.0  # the head leaves the drum
    assert "joint angle" in device.verdict.content and device.goto.visible
    # The button goes there: head slider, selection and a highlight cage on the point.
    click(device.goto)
    assert demo_app.wait_frame()
    assert demo_app.editor.head == pytest.approx(verdict.head)
    assert demo_app.panels.head.value == pytest.approx(verdict.head, abs=1e-3)
    assert demo_app.editor.selected == verdict.point
    cage = demo_app.highlight.nodes["point"]
    np.testing.assert_allclose(
        np.asarray(cage.position) / MM, demo_app.editor.path[verdict.point], atol=1e-3
    )


def test_the_verdict_follows_the_send_target_and_the_controller(feeder_app: App) -> None:
    device = feeder_app.device
    assert device.wait_verdict()
    verdict = device.verdict_now
    assert verdict is not None and verdict.executable and not verdict.sendable
    assert "connect a controller" in verdict.text and not device.goto.visible
    device.range.value = "to the Send target"
    assert device.send_target.visible and device.target_from_head.visible
    for head in (700.0, 1300.0):
        device.send_target.value = head
        assert device.wait_verdict()
        assert f"0.0 -> {head:.1f} mm (uncoil)" in device.verdict_now.text  # type: ignore[union-attr]
    feeder_app.set_head(400.0)  # the playback cursor is not the Send target
    assert feeder_app.wait_frame() and device.wait_verdict()
    assert "0.0 -> 1300.0 mm (uncoil)" in device.verdict_now.text  # type: ignore[union-attr]
    click(device.target_from_head)  # unless the operator says so
    assert device.send_target.value == 400.0 and device.wait_verdict()
    assert "0.0 -> 400.0 mm (uncoil)" in device.verdict_now.text  # type: ignore[union-attr]
    device.send_target.value = 0.0
    assert device.wait_verdict()
    assert "Nothing to send" in device.verdict_now.text  # type: ignore[union-attr]
    device.mode.value = "simulated"
    click(device.connect)
    try:
        device.send_target.value = 900.0
        assert device.wait_verdict()
        assert device.verdict_now.sendable  # type: ignore[union-attr]
        assert device.verdict_now.text.startswith("Executable: 0.0 -> 900.0 mm")  # type: ignore[union-attr]
        click(device.estop)
        assert wait_for(lambda: "estop" in (device.verdict_now.text if device.verdict_now else ""))
        assert "reset it first" in device.verdict_now.text  # type: ignore[union-attr]
        click(device.reset)
        assert wait_for(lambda: device.verdict_now is not None and device.verdict_now.sendable)
    finally:
        device.disconnect()


def test_judging_runs_on_its_own_thread_and_the_latest_request_wins(monkeypatch) -> None:
    scene = Scene.load(bundled_scene_path("feeder_cavity"))
    threads: list[str] = []
    real = _verdict.judge

    def recording(request: SendRequest):
        threads.append(threading.current_thread().name)
        time.sleep(0.05)  # a slow judge: requests pile up meanwhile
        return real(request)

    monkeypatch.setattr(_verdict, "judge", recording)
    got: list[tuple[float | None, str]] = []
    runner = VerdictRunner(lambda v, r: got.append((r.stop, v.text)))
    try:
        stops = [float(s) for s in range(100, 1900, 60)]
        for stop in stops:
            runner.request(SendRequest(scene, 0.0, stop, None, False))
        assert runner.wait_idle(60)
        assert threads and set(threads) == {"scdm-app-verdict"}
        assert len(threads) < len(stops), "requests that were overtaken are never judged"
        assert got and got[-1][0] == stops[-1] and f"-> {stops[-1]:.1f} mm" in got[-1][1]
        before = runner.computed
        runner.request(SendRequest(scene, 0.0, stops[-1], None, False))  # same as the last
        assert runner.wait_idle(10) and runner.computed == before
    finally:
        runner.close()


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start=st.floats(min_value=-50.0, max_value=2100.0),
    stop=st.one_of(st.none(), st.floats(min_value=-50.0, max_value=2100.0)),
)
def test_a_verdict_agrees_with_the_controllers_own_check(start: float, stop: float | None) -> None:
    """Executable exactly when the controller accepts what Send sends and the body meets nothing.

    Blocked, the verdict names whichever comes first in time: the controller's
    first refusal or the body's first contact with an obstacle.
    """
    scene = Scene.load(demo_scene_path())
    verdict = judge(SendRequest(scene, start, stop, "idle", False))
    length = path_length(scene)
    first = min(max(start, 0.0), length)
    last = length if stop is None else min(max(stop, 0.0), length)
    if abs(last - first) <= _verdict.SAME_HEAD_MM:
        assert not verdict.executable and "Nothing to send" in verdict.text
        return
    refusal = first_violation(scene, first, last)
    sent = _verdict.plan_send(scene, start=start, stop=stop)
    contact = first_contact(
        sent.trajectory.joints, scene.obstacles, diameter=scene.robot.link_diameter
    )
    assert verdict.executable == (refusal is None and contact is None)
    if verdict.executable:
        return
    contact_time = math.inf if contact is None else float(sent.trajectory.t[contact.row])
    refusal_time = math.inf if refusal is None else refusal.first_time
    if contact is not None and contact_time <= refusal_time:
        assert f"meets obstacle {contact.obstacle_index} " in verdict.text
        assert verdict.obstacle == contact.obstacle_index
    else:
        assert refusal is not None and refusal.name in verdict.text
    assert verdict.head is not None
    lo, hi = sorted((first, last))
    assert lo - 1e-6 <= verdict.head <= hi + 1e-6
    assert verdict.point is not None and verdict.point >= 1


# -- send from anywhere -------------------------------------------------------------------------


def test_send_starts_where_the_robot_is_uncoiling_or_coiling_back(feeder_app: App) -> None:
    device = feeder_app.device
    device.mode.value = "simulated"
    click(device.connect)
    try:
        solver = SlidingControlPoints.from_scene(feeder_app.edited_scene())
        device.range.value = "to the Send target"
        device.send_target.value = 60.0
        feeder_app.set_head(1500.0)  # the cursor elsewhere: the run moves it, never the target
        click(device.send)  # a short real run: 0 -> 60 mm
        assert wait_for(lambda: "in progress" in device.verdict.content, 10.0)
        assert not device.verdict_now.executable  # type: ignore[union-attr]
        assert wait_for(lambda: device.robot.controller.status().state == "finished", 30.0)
        assert device.wait_verdict()  # at rest again: the next send starts at 60 mm
        assert "60.0 -> 20.0 mm" not in device.verdict_now.text  # type: ignore[union-attr]
        assert device.verdict_now.text.startswith("Nothing to send")  # type: ignore[union-attr]
        assert wait_for(lambda: abs(device.robot.head - 60.0) < 1e-6, 5.0)
        loaded = device.robot.controller._trajectory
        np.testing.assert_allclose(loaded.joints[0], solver.follow(0.0), atol=1e-6)
        np.testing.assert_allclose(loaded.joints[-1], solver.follow(60.0), atol=1e-6)
        assert device.send_target.value == 60.0
        device.send_target.value = 20.0  # coil back from where the run ended
        click(device.send)
        assert wait_for(lambda: device.robot.controller.status().state in ("running", "finished"))
        loaded = device.robot.controller._trajectory
        np.testing.assert_allclose(loaded.joints[0], solver.follow(60.0), atol=1e-6)
        np.testing.assert_allclose(loaded.joints[-1], solver.follow(20.0), atol=1e-6)
        t, heads = device.robot.timing  # type: ignore[misc]
        np.testing.assert_allclose(t, loaded.t)
        assert heads[0] == pytest.approx(60.0) and heads[-1] == pytest.approx(20.0)
        assert np.all(np.diff(heads) <= 1e-9), "coiling back all the way"
        np.testing.assert_allclose(  # the on-screen following samples the plan sent
            np.array([solver.follow(h) for h in heads[:: max(len(heads) // 7, 1)]]),
            loaded.joints[:: max(len(heads) // 7, 1)],
            atol=1e-6,
        )
        assert wait_for(lambda: device.robot.controller.status().state == "finished", 30.0)
        assert wait_for(lambda: abs(device.robot.head - 20.0) < 1e-6, 5.0)
    finally:
        device.disconnect()


def test_a_refused_send_stays_beside_send_and_in_the_log(demo_app: App) -> None:
    device = demo_app.device
    device.mode.value = "simulated"
    click(device.connect)
    try:
        click(device.send)
        assert device.robot.controller.status().state == "idle"
        assert "joint angle" in device.verdict.content
        logged = demo_app.panels.log.texts()
        assert any(t.startswith("Trajectory refused: ") and "joint angle" in t for t in logged)
        assert "Trajectory refused" in demo_app.panels.log.view.content
        demo_app.panels.notify("Hello", "<b>bold</b> file.json")
        assert demo_app.panels.log.texts()[-1] == "Hello: <b>bold</b> file.json"
        assert "<b>" not in demo_app.panels.log.view.content  # shown as text, not markup
    finally:
        device.disconnect()


def scene_with_a_ball_on_the_path() -> tuple[Scene, int]:
    """first_reach with a 50 mm ball between path points 1 and 2, and the ball's index."""
    scene = Scene.load(bundled_scene_path("first_reach"))
    centre = (scene.path[1] + scene.path[2]) / 2
    ball = Sphere(centre, 50.0, name="on_the_path")
    return dataclasses.replace(scene, obstacles=(*scene.obstacles, ball)), len(scene.obstacles)


def test_a_send_into_an_obstacle_is_blocked_named_and_refused(server: viser.ViserServer) -> None:
    scene, index = scene_with_a_ball_on_the_path()
    app = open_app(server, scene)
    try:
        device = app.device
        assert device.wait_verdict()
        verdict = device.verdict_now
        assert verdict is not None and not verdict.executable
        assert f"meets obstacle {index} (on_the_path) at head" in verdict.text
        assert verdict.obstacle == index and verdict.point is not None and verdict.point >= 1
        joints = SlidingControlPoints.from_scene(scene).follow(verdict.head)
        report = check_body(joints, scene.obstacles, diameter=scene.robot.link_diameter)
        assert report.collision.any(), "the body meets it where the verdict says"
        click(device.goto)  # the obstacle is caged
        assert app.wait_frame()
        cage = app.highlight.nodes["obstacle"]
        np.testing.assert_allclose(np.asarray(cage.position) / MM, scene.obstacles[index].center)
        device.mode.value = "simulated"
        click(device.connect)
        try:
            click(device.send)  # pressed anyway: refused, nothing loaded or moved
            controller = device.robot.controller
            assert controller is not None and controller.status().state == "idle"
            assert controller.status().n_targets == 0
            assert f"Refused: link 11 meets obstacle {index} " in device.verdict.content
            assert any("on_the_path" in t for t in app.panels.log.texts())
        finally:
            device.disconnect()
    finally:
        app.close()


# -- the device status after a reconnect --------------------------------------------------------


def _state_shown(app: App) -> bool:
    return "**State:**" in app.device.info.content


def test_a_reconnect_shows_the_new_connections_state_simulated(feeder_app: App) -> None:
    device = feeder_app.device
    device.mode.value = "simulated"
    for _ in range(3):
        click(device.connect)
        assert device.connect.label == "Disconnect"
        assert wait_for(lambda: _state_shown(feeder_app)), device.info.content
        assert "idle" in device.info.content and "Disconnected" not in device.info.content
        time.sleep(0.3)  # several polls: it stays current
        assert _state_shown(feeder_app) and device.connect.label == "Disconnect"
        click(device.connect)
        assert device.connect.label == "Connect" and device.info.content == "Disconnected."
        time.sleep(0.3)
        assert device.info.content == "Disconnected."


def test_a_reconnect_shows_the_new_connections_state_serial(server: viser.ViserServer) -> None:
    scene = Scene.load(bundled_scene_path("feeder_cavity"))
    with DeviceEmulator(n_links=scene.robot.n_links, watchdog_timeout=2.0) as emulator:
        app = open_app(server, scene)
        try:
            device = app.device
            device.mode.value = "serial"
            device.port.value = emulator.port
            for _ in range(2):
                click(device.connect)
                assert device.connect.label == "Disconnect", app.panels.notices
                assert wait_for(lambda: _state_shown(app)), device.info.content
                assert "Disconnected" not in device.info.content
                click(device.connect)
                assert device.info.content == "Disconnected."
        finally:
            app.close()


# -- the problem rows ---------------------------------------------------------------------------


def test_problem_rows_name_the_obstacle_the_point_and_the_span(demo_app: App) -> None:
    analysis = demo_app.analysis
    assert analysis is not None and analysis.obstacle_problems and analysis.problems
    scene = demo_app.edited_scene()
    solver = SlidingControlPoints.from_scene(scene)
    for o in analysis.obstacle_problems:
        assert o.name == scene.obstacles[o.obstacle].name and 1 <= o.point < len(scene.path)
        body = check_body(
            solver.follow(o.worst_head)[None], scene.obstacles, diameter=scene.robot.link_diameter
        )
        hit = body.collision[0]
        assert hit.any() and o.obstacle in set(body.nearest[0][hit].tolist())
        assert o.first_head <= o.worst_head <= o.last_head and o.depth > 0
    joint_rows = [p for p in analysis.problems if p.kind == "joint_angle"]
    assert joint_rows and all(p.index >= 1 for p in analysis.problems)
    assert joint_rows[0].at_base  # the joints bend past the limit where they leave the drum
    rows = problem_rows(analysis)
    assert len({r.label for r in rows}) == len(rows)
    for o, row in zip(analysis.obstacle_problems, rows, strict=False):
        assert o.name in row.label and f"point {o.point}" in row.label
    text = demo_app.panels.problems.content
    for o in analysis.obstacle_problems:  # the markdown names each obstacle (escaped)
        assert md_text(o.name) in text
    listed = demo_app.panels.problem_list
    assert tuple(listed.choice.options) == (NO_ROW,) + tuple(r.label for r in rows)


def test_choosing_a_problem_row_goes_there_and_highlights_it(demo_app: App) -> None:
    listed = demo_app.panels.problem_list
    row = next(r for r in listed.rows if r.obstacle is not None)
    listed.choice.value = row.label
    for cb in list(listed.choice._impl.update_cb):  # as a browser's choice arrives
        cb(type("E", (), {"target": listed.choice, "client": None, "client_id": None})())
    assert demo_app.wait_frame()
    assert demo_app.editor.head == pytest.approx(row.head)
    assert demo_app.panels.head.value == pytest.approx(row.head, abs=1e-3)
    assert demo_app.editor.selected == row.point
    cage = demo_app.highlight.nodes["obstacle"]
    ob = demo_app.scene.obstacles[row.obstacle]  # type: ignore[index]
    np.testing.assert_allclose(np.asarray(cage.position) / MM, ob.center, atol=1e-3)
    assert not listed.go_to("not a row")  # a browser's value: only a listed row counts
    # An edit makes the highlight stale: it goes when the new path is analysed.
    demo_app.move_point(row.point, demo_app.editor.path[row.point] + np.array([0.0, 0.0, 1.0]))
    assert demo_app.wait_idle(60)
    assert not demo_app.highlight.nodes


def test_the_log_keeps_the_newest_messages_newest_first(demo_app: App) -> None:
    log = demo_app.panels.log
    log.reset()
    for i in range(LOG_ENTRIES + 5):
        demo_app.panels.notify(f"m{i}", f"body {i}", error=i % 2 == 0)
    texts = log.texts()
    assert len(texts) == LOG_ENTRIES and texts[-1] == f"m{LOG_ENTRIES + 4}: body {LOG_ENTRIES + 4}"
    assert texts[0] == "m5: body 5"  # the oldest were dropped
    content = log.view.content
    assert content.index(f"m{LOG_ENTRIES + 4}") < content.index("m5**")  # newest first


@given(
    path=st.lists(st.tuples(*[st.floats(-1e3, 1e3, allow_nan=False)] * 3), min_size=2, max_size=12),
    where=st.tuples(*[st.floats(-2e3, 2e3, allow_nan=False)] * 3),
)
def test_a_problem_is_never_placed_on_the_fixed_first_point(path, where) -> None:
    pts, w = np.asarray(path, dtype=float), np.asarray(where, dtype=float)
    index = point_near(pts, w)
    assert 1 <= index < len(pts)
    distances = np.linalg.norm(pts - w, axis=1)
    nearest = int(np.argmin(distances))
    if nearest != 0:
        assert distances[index] == distances[nearest]  # the nearest point, unless it is path[0]


def test_the_verdict_names_the_other_limits_it_counts() -> None:
    """A bare "+11 more" read as the Problems tab's count, which counts something else."""
    scene = Scene.load(demo_scene_path())
    verdict = judge(SendRequest(scene, 0.0, None, "idle", False))
    sent = _verdict.plan_send(scene, start=0.0, stop=None)
    violations = check_trajectory(sent.controller)
    assert len(violations) > 4
    others = len(violations) - 1
    assert f"(and {others} more limits of this motion: " in verdict.text
    shown = min(violations, key=lambda x: (x.first_time, x.index))
    named = [f"{x.name} {x.quantity}" for x in violations if x is not shown][:3]
    assert f"of this motion: {', '.join(named)}, ...)" in verdict.text
