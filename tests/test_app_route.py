"""The app's *Route* folder on a real viser server (no browser): preview, accept, undo, control.

A route or a repair is computed off the GUI thread and shown as a candidate
beside the path; *Accept* makes it the path as one undo step, *Discard* drops
it. Only the browser in control of a connected robot may route, move the goal
or accept: a watcher is told why and nothing changes.
"""

from __future__ import annotations

import threading

import numpy as np

import scdm_app.compute.routing as routing
from scdm.route import assess
from scdm_app import App
from scdm_app._units import MM
from scdm_app.server.ordered import GizmoEvent, Pose
from tests._helpers import wait_for
from tests.test_app_control import Browser, clicks, connected, holder, told_watching, watcher
from tests.test_app_server import app, demo, server, shared

__all__ = ["app", "connected", "demo", "holder", "server", "shared", "watcher"]


def _goal_event(app: App, point_mm: np.ndarray, browser: Browser | None) -> GizmoEvent:
    pose = Pose("/route/goal", tuple(float(v) for v in np.asarray(point_mm) * MM), (1, 0, 0, 0))
    client_id = None if browser is None else browser.client_id
    return GizmoEvent("update", client_id, browser, pose)


def _candidate(app: App, timeout: float = 60.0):
    assert wait_for(lambda: app.candidate is not None and app.routes.busy() is None, timeout)
    assert app.wait_idle(30.0)
    return app.candidate


def test_a_route_is_previewed_then_accepted_as_one_undo_step(app: App) -> None:
    before = app.editor.path.copy()
    goal = before[-1] + np.array([0.0, 150.0, -100.0])
    app.move_goal(_goal_event(app, goal, None))
    assert np.allclose(app.route_goal, goal, atol=1e-6)
    clicks(app.route_panel.route_button, Browser(1))
    candidate = _candidate(app)
    assert candidate.path is not None, candidate.text
    assert np.linalg.norm(candidate.path[-1] - goal) <= 1.0
    # The preview is drawn beside the path, which has not changed.
    assert len(app.route_panel._nodes) == 3 and np.array_equal(app.editor.path, before)
    assert not app.route_panel.accept_button.disabled and "Route:" in app.route_panel.status.content
    clicks(app.route_panel.accept_button, Browser(1))
    assert app.wait_idle(30.0)
    assert np.array_equal(app.editor.path, candidate.path) and app.candidate is None
    assert app.route_panel._nodes == [] and app.route_panel.accept_button.disabled
    assert assess(app.edited_scene(), margin=10.0).ok
    app.undo()
    assert np.array_equal(app.editor.path, before)


def test_a_repair_of_the_demo_passes_and_discard_drops_it(app: App, monkeypatch) -> None:
    before = app.editor.path.copy()
    assert not assess(app.edited_scene(), margin=10.0).ok
    release = threading.Event()
    real = routing.repair

    def held(scene):  # the repair waits until the editor has drawn a head move
        assert release.wait(30.0)
        return real(scene)

    monkeypatch.setattr(routing, "repair", held)
    clicks(app.route_panel.repair_button, Browser(1))
    assert wait_for(lambda: app.routes.busy() == "repair", 10.0)
    app.set_head(300.0)  # the editor stays usable while the repair computes
    assert app.wait_frame(10.0) and app.editor.head == 300.0
    assert app.routes.busy() == "repair" and app.route_panel.progress.visible
    assert "Repairing the path" in app.route_panel.status.content
    release.set()
    candidate = _candidate(app)
    assert candidate.path is not None and candidate.text.startswith("Repair: moved path[")
    clicks(app.route_panel.discard_button, Browser(1))
    assert app.wait_idle(30.0)
    assert app.candidate is None and app.route_panel._nodes == []
    assert np.array_equal(app.editor.path, before)


def test_a_goal_out_of_bounds_or_inside_an_obstacle_is_refused(app: App) -> None:
    browser = Browser(1)
    goal = app.route_goal.copy()
    app.move_goal(_goal_event(app, np.array([2e6, 0.0, 0.0]), browser))
    assert np.array_equal(app.route_goal, goal) and browser.notes[-1][0] == "Goal not moved"
    ball = app.scene.obstacles[23]
    app.move_goal(_goal_event(app, ball.center, browser))  # type: ignore[union-attr]
    clicks(app.route_panel.route_button, browser)
    candidate = _candidate(app)
    assert candidate.path is None and "is inside obstacle[23]" in candidate.text
    assert app.route_panel.accept_button.disabled


def test_a_watcher_cannot_route_move_the_goal_or_accept(
    connected: App, holder: Browser, watcher: Browser
) -> None:
    app = connected
    goal = app.route_goal.copy()
    app.move_goal(_goal_event(app, goal + 100.0, watcher))
    assert np.array_equal(app.route_goal, goal) and told_watching(watcher)
    watcher.notes.clear()
    clicks(app.route_panel.route_button, watcher)
    assert told_watching(watcher) and app.routes.busy() is None and app.candidate is None
    clicks(app.route_panel.route_button, holder)
    candidate = _candidate(app)
    assert candidate.path is not None, candidate.text
    path = app.editor.path.copy()
    watcher.notes.clear()
    clicks(app.route_panel.accept_button, watcher)
    clicks(app.route_panel.discard_button, watcher)
    assert told_watching(watcher) and np.array_equal(app.editor.path, path)
    assert app.candidate is candidate
    clicks(app.route_panel.accept_button, holder)
    assert app.wait_idle(30.0) and np.array_equal(app.editor.path, candidate.path)


def test_a_repair_of_an_edited_path_is_not_accepted(app: App) -> None:
    clicks(app.route_panel.repair_button, Browser(1))
    candidate = _candidate(app)
    assert candidate.path is not None
    edited = app.editor.path[3] + np.array([0.0, 0.0, 5.0])
    app.move_point(3, edited)  # an edit after the repair was computed
    assert app.wait_idle(30.0)
    # The repair is shown as outdated, and Accept does not overwrite the edit.
    assert app.route_panel.accept_button.disabled and app.route_panel._nodes == []
    assert "edited after this repair" in app.route_panel.status.content
    browser = Browser(1)
    app.accept_candidate(client=browser)
    assert np.array_equal(app.editor.path[3], edited)


def test_a_candidate_of_another_scene_is_dropped(app: App) -> None:
    clicks(app.route_panel.route_button, Browser(1))
    candidate = _candidate(app)
    assert candidate.path is not None
    assert app.open_bundled("first_reach", confirmed=True)
    assert app.wait_idle(30.0)
    assert app.candidate is None and app.route_panel._nodes == []
    assert np.allclose(app.route_goal, app.scene.path[-1])
    app.accept_candidate(client=Browser(1))
    assert np.array_equal(app.editor.path, app.scene.path)
