"""Scenes opened one after another on a real viser server (no browser).

Every answer the app computes for a path (the R-SCP plan, the analysis, the
Send verdict) and every drag carries the scene it belongs to: opening another
scene never leaves it unplanned, never shows the old scene's plan or verdict,
and a drag that began on the old scene never moves a point of the new one.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import viser
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import scdm_app.compute.motion
from scdm import Scene, SlidingControlPoints, demo_scene_path
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.compute.motion import Motion, uniform_motion
from scdm_app.compute.verdict import SendRequest, judge
from tests._helpers import local_server, open_app, sent_pose, wait_for

FIRST, SECOND = demo_scene_path(), app_scene_path()


class Gizmo:
    """What viser passes to the point handle's callback, from browser ``client_id``."""

    def __init__(self, target: object, phase: str, client_id: int | None) -> None:
        self.target = target
        self.phase = phase
        self.client_id = client_id
        self.client = None


@pytest.fixture()
def server() -> Iterator[viser.ViserServer]:
    with local_server() as srv:
        yield srv


@pytest.fixture()
def app(server: viser.ViserServer) -> Iterator[App]:
    a = open_app(server, Scene.load(FIRST))
    yield a
    a.close()


def path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def assert_shows_its_own_plan(app: App) -> None:
    """The plan, the plots and the verdict shown are the current scene's, current path's."""
    assert app.wait_idle(120)
    assert app.rscp is not None and app.rscp[0] == app.editor.version
    assert app.rscp_state() == "R-SCP planned"
    motion = app.motion()
    assert motion is not None and motion.source == "R-SCP"
    assert motion.head_lengths[-1] == pytest.approx(path_length(app.editor.path), rel=1e-6)
    assert app.panels.plots._motion is motion  # the plots show this plan, not constant speed
    assert app.device.wait_verdict(60)
    own = judge(SendRequest(app.edited_scene(), 0.0, None, None, False))
    assert app.device.verdict_now == own


def test_every_scene_opened_after_an_edit_is_planned_with_its_own_answers(app: App) -> None:
    app.move_point(5, app.editor.path[5] + np.array([0.0, 20.0, 0.0]))
    assert_shows_its_own_plan(app)
    edited = app.editor.version
    assert edited > 0
    old_verdict = app.device.verdict_now
    old_rscp = app.rscp
    app.open_scene(Scene.load(SECOND))
    assert app.wait_frame()
    assert app.editor.version > edited  # versions never restart with a scene
    assert app.device.verdict_now is not old_verdict  # dropped with its scene at once
    assert app.rscp is None
    assert_shows_its_own_plan(app)
    second = app.editor.version
    # A late answer for the first scene's path is discarded.
    assert old_rscp is not None
    app._rscp_done(*old_rscp)
    assert app.rscp is not None and app.rscp[0] == second
    assert app.motion() is not old_rscp[1]
    app.open_scene(Scene.load(FIRST))  # and back: planned again, as itself
    assert app.wait_frame()
    assert app.editor.version > second
    assert_shows_its_own_plan(app)


def test_a_drag_begun_before_another_scene_opened_moves_nothing_of_it(app: App) -> None:
    app.select(1)
    assert app.wait_idle(60)
    start = Gizmo(app.gizmo, "start", 7)
    app.handle_gizmo(start)  # browser 7 starts dragging point 1 of the first scene
    app.open_scene(Scene.load(SECOND))  # browser 8 opens another scene meanwhile
    assert app.wait_frame()
    second = Scene.load(SECOND)
    handle = app.gizmo
    moved = sent_pose(handle, second.path[1] + np.array([1177.0, 0.0, 0.0]))
    app.handle_gizmo(Gizmo(moved, "update", 7))  # browser 7's drag goes on
    assert app.wait_frame()
    np.testing.assert_array_equal(app.editor.path, second.path)
    assert not app.editor.in_gesture and not app.editor.can_undo
    app.handle_gizmo(Gizmo(handle, "end", 7))
    # A drag begun on this scene moves its point.
    app.handle_gizmo(Gizmo(handle, "start", 7))
    app.handle_gizmo(Gizmo(handle, "update", 7))
    app.handle_gizmo(Gizmo(handle, "end", 7))
    assert app.wait_frame()
    assert not np.array_equal(app.editor.path[1], second.path[1])


def test_a_head_target_drag_begun_before_another_scene_grows_nothing(app: App) -> None:
    tools = app.tools
    target = tools.target
    tools.handle_target(Gizmo(target, "start", 7))
    app.open_scene(Scene.load(SECOND))
    assert app.wait_frame()
    second = Scene.load(SECOND)
    target.position = tuple((second.path[-1] + np.array([0.0, 0.0, 600.0])) * MM)
    tools.handle_target(Gizmo(target, "update", 7))
    assert app.wait_frame()
    np.testing.assert_array_equal(app.editor.path, second.path)


# -- any sequence of edits and scene switches --------------------------------------------------

PLANNED: dict[int, np.ndarray] = {}


def quick_plan(scene: Scene) -> Motion:
    """A stand-in for R-SCP (constant speed, marked R-SCP) that remembers the path it planned."""
    motion = uniform_motion(
        scene, SlidingControlPoints.from_scene(scene), heads=np.linspace(0.0, 1.0, 3)
    )
    motion = Motion(motion.t, motion.head_lengths, motion.joints, motion.planning_angles, "R-SCP")
    PLANNED[id(motion)] = np.array(scene.path)
    return motion


@pytest.fixture()
def quick_app(server: viser.ViserServer, monkeypatch: pytest.MonkeyPatch) -> Iterator[App]:
    """An app whose every R-SCP plan is :func:`quick_plan`'s, from its first on."""
    monkeypatch.setattr(scdm_app.compute.motion, "plan_motion", quick_plan)
    a = open_app(server, Scene.load(FIRST))
    yield a
    a.close()


_steps = st.lists(
    st.one_of(
        st.tuples(st.just("move"), st.integers(1, 11), st.floats(-30.0, 30.0)),
        st.tuples(st.just("open"), st.sampled_from([FIRST, SECOND]), st.just(0.0)),
        st.tuples(st.just("undo"), st.just(0), st.just(0.0)),
    ),
    min_size=1,
    max_size=5,
)


@settings(
    max_examples=6,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(steps=_steps)
def test_the_shown_plan_is_always_the_current_scenes_current_path(
    quick_app: App, steps: list
) -> None:
    app = quick_app
    for kind, arg, offset in steps:
        if kind == "move":
            app.move_point(arg, app.editor.path[arg] + np.array([offset, 0.0, 0.0]))
        elif kind == "open":
            app.open_scene(Scene.load(arg))
        else:
            app.undo()
    assert app.wait_idle(120)
    assert wait_for(lambda: app.rscp is not None and app.rscp[0] == app.editor.version, 30)
    motion = app.motion()
    assert motion is not None and id(motion) in PLANNED
    np.testing.assert_array_equal(PLANNED[id(motion)], app.editor.path)
    assert app.panels.plots._motion is motion
