"""Framing, snapping and the head target: the pure parts and the app on a real server.

Framing is checked as its defining property: after :func:`frame_points`,
every point projects (by the same pinhole model three.js uses) inside the
rectangle the control panel leaves free, and no closer camera on the same
view axis would do. The head target's growth is checked against
``PathEditor.step_move`` itself: every appended point is one step move of
the step length with alpha and beta within the sliders' range.
"""

from __future__ import annotations

import math
import types
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scdm import Scene, demo_scene_path
from scdm.scene import bundled_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.server.ordered import Pose
from scdm_app.state.drag import (
    MAX_TURN_DEG,
    drag_gain,
    extend_toward,
    snap_point,
    tangent_at,
    turn_toward,
)
from scdm_app.state.editing import PathEditor
from scdm_app.view.camera import (
    MAX_COVERED,
    MAX_GEOMETRY_CHARS,
    MIN_COVERED,
    PANEL_CSS_PX,
    Cameras,
    ViewGeometry,
    Viewport,
    frame_points,
    parse_view_geometry,
    project,
    uncovered_viewport,
    with_radius,
)
from scdm_app.view.tools import frame_points_mm
from tests._helpers import SharedApp, call_back, sent_pose, shared_app, wait_for

finite = st.floats(-50.0, 50.0, allow_nan=False)
vectors = st.tuples(finite, finite, finite).map(np.array)
directions = vectors.filter(
    lambda v: np.linalg.norm(v) > 0.1 and abs(v[2]) < 0.95 * np.linalg.norm(v)
)


# -- framing ---------------------------------------------------------------------------------


@given(
    points=st.lists(vectors, min_size=1, max_size=40).map(np.array),
    back=directions,
    fov=st.floats(math.radians(20), math.radians(100)),
    aspect=st.floats(0.4, 3.0),
    x1=st.floats(0.3, 1.0),
    y0=st.floats(0.0, 0.3),
)
def test_framed_points_project_inside_the_viewport_and_the_camera_is_closest(
    points: np.ndarray, back: np.ndarray, fov: float, aspect: float, x1: float, y0: float
) -> None:
    vp = Viewport(0.05, x1, y0, 1.0)
    position, look_at = frame_points(points, back=back, fov=fov, aspect=aspect, viewport=vp)
    xy, depth = project(points, position=position, look_at=look_at, fov=fov, aspect=aspect)
    assert (depth >= 0.05 - 1e-9).all()
    eps = 1e-7
    assert (xy[:, 0] >= vp.x0 - eps).all() and (xy[:, 0] <= vp.x1 + eps).all()
    assert (xy[:, 1] >= vp.y0 - eps).all() and (xy[:, 1] <= vp.y1 + eps).all()
    forward = -back / np.linalg.norm(back)
    np.testing.assert_allclose(
        (look_at - position) / np.linalg.norm(look_at - position), forward, atol=1e-9
    )
    # A camera moved closer along the view axis loses a point (or comes too near one).
    span = float(np.ptp(points, axis=0).max())
    if span > 1e-3:
        closer = position + forward * span * 0.02
        xy2, depth2 = project(points, position=closer, look_at=look_at, fov=fov, aspect=aspect)
        inside = (
            (depth2 >= 0.05)
            & (xy2[:, 0] >= vp.x0 - eps)
            & (xy2[:, 0] <= vp.x1 + eps)
            & (xy2[:, 1] >= vp.y0 - eps)
            & (xy2[:, 1] <= vp.y1 + eps)
        )
        assert not inside.all()


def test_a_reported_panel_gives_the_uncovered_part_exactly() -> None:
    geometry = parse_view_geometry("[1000, 700, 601, 15, 985, 675]")
    assert geometry == ViewGeometry(1000.0, 700.0, (601.0, 15.0, 985.0, 675.0))
    assert geometry.uncovered() == Viewport(0.0, 0.601, 0.0, 1.0)
    minimised = ViewGeometry(1000.0, 700.0, (601.0, 15.0, 985.0, 60.0))  # a strip on top
    assert minimised.uncovered() == Viewport(0.0, 1.0, 60.0 / 700.0, 1.0)
    assert ViewGeometry(800.0, 600.0, None).uncovered() == Viewport(0.0, 1.0, 0.0, 1.0)
    off = ViewGeometry(800.0, 600.0, (900.0, 0.0, 1200.0, 600.0))  # beside the canvas
    assert off.uncovered() == Viewport(0.0, 1.0, 0.0, 1.0)
    narrow = ViewGeometry(420.0, 700.0, (20.0, 15.0, 405.0, 675.0)).uncovered()
    assert narrow.x1 == pytest.approx(1 - MAX_COVERED)  # some view is always kept


@pytest.mark.parametrize(
    "text",
    [
        None,
        17,
        "",
        "[1000, 700",
        "{}",
        "[1000]",
        "[1000, 700, 1, 2, 3]",
        '[1000, "700"]',
        "[1000, true]",
        "[NaN, 700]",
        "[1e309, 700]",
        "[1e6, 700]",
        "[0, 700]",
        "[1000, 700, 600, 15, 500, 675]",
        "[1000, 700, 600, 15, 985, 15]",
        "[" + "1," * MAX_GEOMETRY_CHARS + "1]",
    ],
)
def test_a_malformed_geometry_report_is_ignored(text: object) -> None:
    assert parse_view_geometry(text) is None


def test_the_uncovered_part_leaves_the_panel_out() -> None:
    vp = uncovered_viewport(1000, 700)
    assert vp.x0 == 0.0 and vp.x1 == pytest.approx(1 - PANEL_CSS_PX / 1000)
    assert uncovered_viewport(3000, 1600).x1 <= 1 - MIN_COVERED  # a HiDPI canvas
    assert uncovered_viewport(400, 300).x1 >= 0.25  # a narrow one keeps some view
    with pytest.raises(ValueError, match="rectangle"):
        Viewport(0.5, 0.4, 0.0, 1.0)


def test_a_minimum_frame_around_a_point() -> None:
    pts = with_radius(np.zeros((1, 3)), np.zeros(3), 2.0)
    assert np.ptp(pts, axis=0).tolist() == [4.0, 4.0, 4.0]


def test_frame_all_includes_nearby_obstacles_but_clips_huge_ones() -> None:
    scene = Scene.load(bundled_scene_path("feeder_cavity"))
    pts = frame_points_mm(scene, scene.path)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert lo[2] <= 80.0 + 1e-9 and hi[2] >= 550.0 - 1e-9  # the cavity's floor and roof
    huge = Scene.from_dict(
        {
            **scene.to_dict(),
            "obstacles": [{"type": "box", "center": [0, 0, -5e4], "size": [1e6, 1e6, 10]}],
        }
    )
    core = np.vstack([huge.path, huge.robot.base_points(huge.path[0])])
    span = float(np.linalg.norm(np.ptp(core, axis=0)))
    assert float(np.ptp(frame_points_mm(huge, huge.path), axis=0).max()) < 2 * span


# -- snapping ---------------------------------------------------------------------------------


@given(point=vectors, start=vectors, tangent=directions, step=st.floats(0.5, 20.0))
def test_snapping(point: np.ndarray, start: np.ndarray, tangent: np.ndarray, step: float) -> None:
    t = tangent / np.linalg.norm(tangent)
    grid = snap_point(point, mode="grid", step=step, start=start, tangent=t)
    assert np.abs(grid / step - np.round(grid / step)).max() < 1e-6
    assert np.abs(grid - point).max() <= step / 2 + 1e-9
    along = snap_point(point, mode="tangent", step=step, start=start, tangent=tangent)
    d = along - start
    assert np.linalg.norm(d - (d @ t) * t) < 1e-6  # on the tangent line
    assert abs(d @ t / step - round(d @ t / step)) < 1e-6
    assert abs(d @ t - (point - start) @ t) <= step / 2 + 1e-9
    normal = snap_point(point, mode="normal", step=step, start=start, tangent=tangent)
    assert abs((normal - start) @ t) < 1e-6  # in the normal plane
    length = float(np.linalg.norm(normal - start))
    assert abs(length / step - round(length / step)) < 1e-6
    assert np.array_equal(snap_point(point, mode="off", step=step, start=start, tangent=t), point)
    free = snap_point(point, mode="tangent", step=0.0, start=start, tangent=t)
    assert abs((free - start) @ t - (point - start) @ t) < 1e-9


def test_tangent_at_is_the_neighbours_chord() -> None:
    path = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    np.testing.assert_allclose(tangent_at(path, 1), np.array([1, 1, 0]) / math.sqrt(2))
    np.testing.assert_allclose(tangent_at(path, 2), [0, 1, 0])


# -- the head target ----------------------------------------------------------------------


def _replay(path: np.ndarray, grown: np.ndarray, step: float, up: np.ndarray) -> None:
    """Every grown point is a step move of ``step`` within the turn limits."""
    editor = PathEditor(path)
    for point in grown:
        last = editor.path[-1]
        alpha, beta = turn_toward(last - editor.path[-2], up, point - last, max_turn_deg=180)
        assert abs(alpha) <= MAX_TURN_DEG + 1e-6 and abs(beta) <= MAX_TURN_DEG + 1e-6
        new = editor.step_move(step=step, alpha_deg=alpha, beta_deg=beta, up=up)
        np.testing.assert_allclose(new, point, atol=1e-6)
        assert np.linalg.norm(point - last) == pytest.approx(step)


@given(
    target=st.tuples(finite, finite, finite).map(lambda v: np.array(v) * 40),
    step=st.floats(50, 400),
)
def test_growth_toward_a_target_is_step_moves_within_the_turn_limits(
    target: np.ndarray, step: float
) -> None:
    path = np.array([[0.0, 0, 0], [200.0, 0, 0], [400.0, 50.0, 0]])
    up = np.array([0.0, 0.0, 1.0])
    grown = extend_toward(path, target, step=step, up=up)
    _replay(path, grown, step, up)
    before = float(np.linalg.norm(target - path[-1]))
    after = float(np.linalg.norm(target - (grown[-1] if len(grown) else path[-1])))
    assert after <= before + 1e-9  # it never ends farther than it began
    if len(grown):
        assert after < before


def test_a_target_straight_ahead_gets_one_line_per_step() -> None:
    path = np.array([[0.0, 0, 0], [100.0, 0, 0]])
    grown = extend_toward(path, np.array([1050.0, 0, 0]), step=200.0, up=np.array([0, 0, 1.0]))
    np.testing.assert_allclose(grown, [[300, 0, 0], [500, 0, 0], [700, 0, 0], [900, 0, 0]])
    with pytest.raises(ValueError, match="step length"):
        extend_toward(path, np.array([1.0, 0, 0]), step=0.0, up=np.array([0, 0, 1.0]))
    with pytest.raises(ValueError, match="finite"):
        extend_toward(path, np.array([np.nan, 0, 0]), step=10.0, up=np.array([0, 0, 1.0]))


def test_a_target_behind_turns_around_by_at_most_sixty_degrees_a_step() -> None:
    path = np.array([[0.0, 0, 0], [200.0, 0, 0]])
    up = np.array([0.0, 0.0, 1.0])
    grown = extend_toward(path, np.array([-2000.0, 10.0, 0]), step=200.0, up=up)
    _replay(path, grown, 200.0, up)
    assert len(grown) >= 4 and grown[-1][0] < 0


def test_grow_is_one_undo_step_and_frees_drags_past_the_kept_points() -> None:
    editor = PathEditor(np.array([[0.0, 0, 0], [100.0, 0, 0], [200.0, 0, 0]]))
    editor.select(2)
    editor.begin_gesture("other")
    assert editor.grow(3, np.array([[300.0, 0, 0]]), record=True)
    assert editor.grow(3, np.array([[300.0, 0, 0], [400.0, 0, 0]]), record=False)
    assert editor.selected == 4 and len(editor.path) == 5
    assert editor.dragged("other") == 2  # before the kept end: still its point
    assert not editor.grow(3, np.array([[300.0, 0, 0], [400.0, 0, 0]]), record=False)
    assert not editor.grow(3, np.array([[np.inf, 0, 0]]), record=False)
    assert editor.grow(2, np.zeros((0, 3)), record=False)
    assert editor.dragged("other") is None
    editor.end_gesture("other")
    editor.undo()  # the whole growth at once
    assert len(editor.path) == 3
    editor.undo()  # the other drag's own step
    assert not editor.can_undo


edit_op = st.tuples(
    st.sampled_from(["insert", "delete", "move", "step", "grow"]), st.integers(0, 9)
)


@given(ops=st.lists(edit_op, max_size=12), grabbed=st.integers(1, 5))
def test_a_point_keeps_its_handle_id_through_inserts_and_deletes_of_others(
    ops: list[tuple[str, int]], grabbed: int
) -> None:
    # The gizmo jumps when the handle's id changes; a shift of the dragged point's
    # index by another browser's edit must not change it, nor may two points share one.
    editor = PathEditor(np.array([[100.0 * i, 10.0 * (i % 2), 0.0] for i in range(6)]))
    editor.select(grabbed)
    editor.begin_gesture("hand")
    held = editor.snapshot().handle_id
    tags = list(range(len(editor.path)))  # the model: which original point sits where
    for op, at in ops:
        k = len(editor.path)
        index = 1 + at % (k - 1)
        if op == "insert":
            editor.insert_after(index)
            tags.insert(index + 1, -1)
        elif op == "delete" and editor.delete(index):
            del tags[index]
        elif op == "move":
            editor.move(index, editor.path[index] + 3.0)
        elif op == "step":
            editor.step_move(step=50.0, alpha_deg=10.0, beta_deg=0.0, up=np.array([0, 0, 1.0]))
            tags.append(-1)
        elif op == "grow":
            keep = max(2, k - 1)
            if editor.grow(keep, editor.path[keep - 1 : keep] + [0.0, 50.0, 30.0], record=True):
                tags = tags[:keep] + [-1]
        snap = editor.snapshot()
        assert len(set(editor._ids.tolist())) == len(editor.path)
        if grabbed in tags:
            assert snap.handle == tags.index(grabbed) and snap.handle_id == held
        else:  # the dragged point is gone: the gizmo goes to the selection, another point
            assert editor.dragged("hand") is None and snap.handle_id != held


# -- the app on a real server -----------------------------------------------------------------


class Event:
    """What viser passes to gizmo and GUI callbacks."""

    def __init__(self, target: object, phase: str = "update", client: object = None) -> None:
        self.target = target
        self.phase = phase
        self.client = client
        self.client_id = None


def fire(handle: Any, phase: str, pose: Pose | None = None) -> None:
    """Run the handle's callbacks on one phase; an update carries the pose it was sent with."""
    for cb in list(handle._impl_aux.update_cb):
        call_back(cb, Event(handle if pose is None else pose, phase))


@pytest.fixture(scope="module")
def shared() -> Iterator[SharedApp]:
    """One demo app for the module's tests (reset before each: :class:`SharedApp`)."""
    with shared_app(Scene.load(demo_scene_path())) as s:
        yield s


@pytest.fixture
def app(shared: SharedApp) -> App:
    return shared.fresh()


def test_dragging_the_head_target_grows_the_path_and_the_snake_follows(app: App) -> None:
    tools = app.tools
    path0 = app.editor.path.copy()
    assert tools.target.visible
    end, last = path0[-1], path0[-1] - path0[-2]
    ahead = end + last / np.linalg.norm(last) * app.step_length()
    np.testing.assert_allclose(np.asarray(tools.target.position) / MM, ahead, atol=0.05)
    target = tools.target
    fire(target, "start")
    goal = end + np.array([700.0, 300.0, 150.0])
    for f in np.linspace(0.3, 1.0, 5):
        target.position = tuple((end + f * (goal - end)) * MM)
        fire(target, "update")
    assert app.wait_idle(60)
    fire(target, "end")
    assert app.wait_idle(60)
    path = app.editor.path
    np.testing.assert_array_equal(path[: len(path0)], path0)
    grown = path[len(path0) :]
    assert len(grown) >= 2
    _replay(path0, grown, app.step_length(), app.up_hint())
    assert np.linalg.norm(goal - path[-1]) < app.step_length()
    frame = app.frame
    assert frame is not None and frame.joints is not None
    assert np.linalg.norm(frame.joints[-1] - path[-1]) < 1.0  # the head slid to the new end
    app.undo()  # one drag, one undo step
    np.testing.assert_array_equal(app.editor.path, path0)


def test_snapped_point_drags(app: App) -> None:
    app.select(5)
    assert app.wait_idle(60)
    tools = app.tools
    tools.snap.value = "to a grid"
    tools.snap_step.value = 25.0
    start = app.editor.path[5].copy()
    gizmo = app.gizmo
    fire(gizmo, "start")
    fire(gizmo, "update", sent_pose(gizmo, start + np.array([13.0, -31.0, 7.0])))
    fire(gizmo, "end")
    p = app.editor.path[5]
    np.testing.assert_allclose(p / 25.0, np.round(p / 25.0), atol=1e-9)
    tools.snap.value = "along the path tangent"
    tools.snap_step.value = 0.0
    start = app.editor.path[5].copy()
    t = tangent_at(app.editor.path, 5)
    fire(gizmo, "start")
    fire(gizmo, "update", sent_pose(gizmo, start + np.array([40.0, 60.0, -20.0])))
    fire(gizmo, "end")
    d = app.editor.path[5] - start
    assert np.linalg.norm(d) > 1.0
    assert np.linalg.norm(d - (d @ t) * t) < 1e-6


def test_frame_buttons_move_only_the_clicking_browsers_camera(app: App) -> None:
    moved: list[str] = []

    class Camera:
        def __init__(self, name: str) -> None:
            self.name = name
            self.image_width, self.image_height = 1000, 700
            self.fov = math.radians(50)
            self.position = np.array([5.0, -5.0, 3.0])
            self.look_at = np.zeros(3)
            self.up_direction = np.array([0.0, 0, 1])
            self.far = 100.0

        def __setattr__(self, key: str, value: Any) -> None:
            if key == "look_at" and hasattr(self, "look_at"):
                moved.append(self.name)
            object.__setattr__(self, key, np.asarray(value) if key != "name" else value)

    import contextlib

    client = types.SimpleNamespace(camera=Camera("a"), atomic=contextlib.nullcontext)
    app.tools.frame_all(client)
    assert moved == ["a"]
    cam = client.camera
    xy, depth = project(
        app.editor.path * MM,
        position=cam.position,
        look_at=cam.look_at,
        fov=cam.fov,
        aspect=1000 / 700,
    )
    vp = uncovered_viewport(1000, 700)
    assert (depth > 0).all() and (xy[:, 0] <= vp.x1).all() and (xy[:, 0] >= 0).all()
    app.select(4)
    app.tools.frame_selection(client)
    xy, _ = project(
        app.editor.path[4] * MM,
        position=cam.position,
        look_at=cam.look_at,
        fov=cam.fov,
        aspect=1000 / 700,
    )
    assert 0 < xy[0, 0] < vp.x1 and 0 < xy[0, 1] < 1
    assert np.linalg.norm(cam.position - cam.look_at) < 2.0  # zoomed in: ~1 mm a pixel


class FakeCamera:
    """A client camera as viser's server holds it (set attributes are what it sends)."""

    def __init__(self, position: Any = (5.0, -5.0, 3.0), look_at: Any = (0.0, 0.0, 0.0)) -> None:
        self.image_width, self.image_height = 1000, 700
        self.fov = math.radians(50)
        self.position = np.asarray(position, dtype=float)
        self.look_at = np.asarray(look_at, dtype=float)
        self.up_direction = np.array([0.0, 0, 1])
        self.far = 100.0
        self.callbacks: list[Any] = []

    def __setattr__(self, key: str, value: Any) -> None:
        if key in ("position", "look_at", "up_direction"):
            value = np.asarray(value, dtype=float)  # as viser's camera handle holds them
        object.__setattr__(self, key, value)

    def on_update(self, callback: Any) -> None:
        self.callbacks.append(callback)


def fake_client(client_id: int, camera: FakeCamera) -> Any:
    import contextlib

    return types.SimpleNamespace(client_id=client_id, camera=camera, atomic=contextlib.nullcontext)


def test_drag_gain() -> None:
    assert drag_gain(0.5, 3.0) == 1.0  # zoomed in: the point follows the mouse
    assert drag_gain(30.0, 3.0) == pytest.approx(0.1)
    assert drag_gain(30.0, 0.0) == 1.0 and drag_gain(float("nan"), 3.0) == 1.0


def test_a_zoomed_out_drag_moves_the_point_at_most_the_set_distance_per_pixel(
    app: App, monkeypatch: pytest.MonkeyPatch
) -> None:
    app.select(5)
    assert app.wait_idle(60)
    start = app.editor.path[5].copy()
    far = FakeCamera(position=start * MM + np.array([0.0, -40.0, 0.0]), look_at=start * MM)
    client = fake_client(7, far)
    monkeypatch.setattr(app.server, "get_clients", lambda: {7: client})
    px_mm = 2 * 40.0 * math.tan(far.fov / 2) / 700 / MM  # one pixel at the point: ~82 mm
    gizmo = app.gizmo
    offset = np.array([0.0, 0.0, 30 * px_mm])  # a 30 px drag up
    for phase in ("start", "update", "end"):
        target = sent_pose(gizmo, start + offset) if phase == "update" else gizmo
        for cb in list(gizmo._impl_aux.update_cb):
            event = Event(target, phase)
            event.client_id = 7  # type: ignore[assignment]
            call_back(cb, event)
    moved = app.editor.path[5] - start
    limit = float(app.tools.drag_scale.value)
    np.testing.assert_allclose(moved, [0.0, 0.0, 30 * limit], rtol=1e-6, atol=1e-6)


def test_following_cameras_move_with_the_head_and_others_stay() -> None:
    cams = {1: FakeCamera(), 2: FakeCamera()}
    clients = {i: fake_client(i, c) for i, c in cams.items()}
    server = types.SimpleNamespace(get_clients=lambda: clients)
    radii: list[float] = []
    cameras = Cameras(server, on_point_radius=radii.append)
    cameras.set_following(1, True)
    cameras.head_moved(np.array([1.0, 0.0, 0.0]))
    before = {i: (c.position.copy(), c.look_at.copy()) for i, c in cams.items()}
    cameras.head_moved(np.array([1.5, 0.25, 0.0]))
    np.testing.assert_allclose(cams[1].position - before[1][0], [0.5, 0.25, 0.0])
    np.testing.assert_array_equal(cams[2].position, before[2][0])
    cameras.set_following(1, False)
    cameras.head_moved(np.array([9.0, 0.0, 0.0]))
    np.testing.assert_allclose(cams[1].position - before[1][0], [0.5, 0.25, 0.0])
    cameras.camera_moved(cams[1])
    assert radii and radii[-1] > 0
    cameras.camera_moved(cams[1])  # the same camera again: no new size
    assert len(radii) == 1


def test_keep_in_view_reframes_only_browsers_that_lost_the_point() -> None:
    cams = {1: FakeCamera(), 2: FakeCamera(position=(50.0, 50.0, 5.0), look_at=(60.0, 60.0, 0))}
    clients = {i: fake_client(i, c) for i, c in cams.items()}
    cameras = Cameras(types.SimpleNamespace(get_clients=lambda: clients), on_point_radius=print)
    reframed: list[int] = []
    cameras.keep_in_view(np.zeros(3), lambda c: reframed.append(c.client_id))
    assert reframed == [2]


def test_the_geometry_script_is_filled_with_its_field_and_nothing_else() -> None:
    from scdm_app.view.camera import VIEW_GEOMETRY_JS

    source = VIEW_GEOMETRY_JS % {"field": '"f-1"'}
    assert 'const field = "f-1";' in source and "%" in source  # the modulo survives
    assert "%(" not in source


def test_a_settling_panel_reframes_an_untouched_view_and_never_a_turned_one() -> None:
    camera = FakeCamera()
    client = fake_client(4, camera)
    cameras = Cameras(types.SimpleNamespace(get_clients=lambda: {4: client}), on_point_radius=print)
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.2]])
    assert cameras.report_geometry(4, "[1000, 700, 665, 0, 985, 700]", camera=camera)
    cameras.frame(client, points)
    # The same report again (the browser repeats it) or a malformed one: nothing to do.
    assert not cameras.report_geometry(4, "[1000, 700, 665, 0, 985, 700]", camera=camera)
    assert not cameras.report_geometry(4, "[1000, 700, 985, 0, 665, 700]", camera=camera)
    # The panel settled wider while the camera is where the app put it: frame again.
    assert cameras.report_geometry(4, "[1000, 700, 601, 0, 985, 700]", camera=camera)
    cameras.frame(client, points)
    camera.position = camera.position + np.array([0.0, 0.0, 0.01])  # the person turned it
    assert not cameras.report_geometry(4, "[1000, 700, 640, 0, 985, 700]", camera=camera)
    cameras.forget(4)
    assert cameras.report_geometry(4, "[1000, 700, 640, 0, 985, 700]", camera=camera)


@pytest.mark.parametrize("browser_first", [(3.0, 3.0, 3.0), (-3.0, -3.0, 3.0), (0.0, 4.0, 1.0)])
def test_a_new_browser_is_framed_from_the_default_direction_whatever_its_first_camera(
    app: App, monkeypatch: pytest.MonkeyPatch, browser_first: tuple[float, float, float]
) -> None:
    """A browser's own first camera can reach the server after the app framed it; the reframe
    for its first geometry report took that camera's side, so a new view came from either
    side of the scene (the drum left or right). Now every new view is the default's."""
    from scdm_app.view.camera import DEFAULT_BACK

    camera = FakeCamera()
    client = fake_client(11, camera)
    monkeypatch.setattr(app.server, "get_clients", lambda: {11: client})
    tools = app.tools
    tools.cameras.connect(client, tools.frame_all)
    camera.position, camera.look_at = np.array(browser_first), np.zeros(3)  # its own, late
    tools.geometry_reported(client, "[1000, 700, 665, 0, 985, 700]")
    back = camera.position - camera.look_at
    np.testing.assert_allclose(back / np.linalg.norm(back), DEFAULT_BACK, atol=1e-9)
    assert outside_the_free_view(app, client, app.editor.path * MM) == []
    tools.cameras.forget(11)


def test_follow_the_head_frames_it_then_moves_with_it(
    app: App, monkeypatch: pytest.MonkeyPatch
) -> None:
    camera = FakeCamera()
    client = fake_client(3, camera)
    monkeypatch.setattr(app.server, "get_clients", lambda: {3: client})
    app.set_head(600.0)
    assert app.wait_idle(60)
    app.tools.follow(client, True)
    frame = app.frame
    assert frame is not None and frame.joints is not None
    head = frame.joints[-1] * MM
    xy, depth = project(
        head, position=camera.position, look_at=camera.look_at, fov=camera.fov, aspect=1000 / 700
    )
    assert depth[0] > 0 and 0 < xy[0, 0] < uncovered_viewport(1000, 700).x1
    before = camera.position.copy()
    app.set_head(1400.0)
    assert app.wait_idle(60)
    frame = app.frame
    assert frame is not None and frame.joints is not None
    np.testing.assert_allclose(camera.position - before, frame.joints[-1] * MM - head, atol=1e-9)
    app.tools.follow(client, False)
    before = camera.position.copy()
    app.set_head(200.0)
    assert app.wait_idle(60)
    np.testing.assert_array_equal(camera.position, before)


def test_a_step_move_out_of_view_reframes_that_browser(
    app: App, monkeypatch: pytest.MonkeyPatch
) -> None:
    camera = FakeCamera()
    client = fake_client(4, camera)
    monkeypatch.setattr(app.server, "get_clients", lambda: {4: client})
    app.tools.frame_all(client)
    framed = camera.position.copy()
    app.step_move(step=10.0, alpha_deg=0.0, beta_deg=0.0)  # still in view: nothing moves
    np.testing.assert_array_equal(camera.position, framed)
    app.step_move(step=4000.0, alpha_deg=0.0, beta_deg=-60.0)  # far up, out of the view
    assert not np.array_equal(camera.position, framed)
    xy, depth = project(
        app.editor.path[-1] * MM,
        position=camera.position,
        look_at=camera.look_at,
        fov=camera.fov,
        aspect=1000 / 700,
    )
    vp = uncovered_viewport(1000, 700)
    assert depth[0] > 0 and 0 <= xy[0, 0] <= vp.x1 and 0 <= xy[0, 1] <= 1


def outside_the_free_view(app: App, client: Any, world: np.ndarray) -> list[str]:
    """The points of ``world`` (m) that ``client``'s camera shows behind it or outside the
    part of its view the panel leaves free (empty: all are seen)."""
    from scdm_app.view.camera import project

    camera = client.camera
    screen, depth = project(
        world,
        position=camera.position,
        look_at=camera.look_at,
        fov=camera.fov,
        aspect=camera.image_width / camera.image_height,
    )
    free = app.tools.cameras.viewport(client)
    tol = 1e-6
    return [
        f"point {i} at {tuple(xy)} (depth {d:.3f})"
        for i, (xy, d) in enumerate(zip(screen, depth, strict=True))
        if not (
            d > 0
            and free.x0 - tol <= xy[0] <= free.x1 + tol
            and free.y0 - tol <= xy[1] <= free.y1 + tol
        )
    ]


@pytest.mark.parametrize("uploaded", [None, "feeder_cavity", "first_reach"])
def test_frame_all_leaves_room_for_the_head_targets_arrows(app: App, uploaded: str | None) -> None:
    """Its arrows are a fixed 80 px long: the first view, Frame all and the view of an
    uploaded scene (framed from the default direction) cut them (issue 18)."""
    from scdm_app.view.camera import DEFAULT_BACK
    from scdm_app.view.tools import TARGET_GIZMO_PX

    if uploaded is not None:
        text = bundled_scene_path(uploaded).read_text(encoding="utf-8")
        assert app.load_scene_text(text, name=uploaded)
        assert wait_for(lambda: app.scene.name == uploaded, 30.0)
        assert app.wait_idle(60)
    camera = FakeCamera()
    client = fake_client(9, camera)
    tools = app.tools
    tools.frame_all(client, None if uploaded is None else DEFAULT_BACK)
    ahead = tools._ahead(app.editor.path)
    assert ahead is not None
    target = ahead * MM
    depth = float(np.linalg.norm(camera.position - target))
    arrow = TARGET_GIZMO_PX * tools.cameras.px_size(client, depth)
    tips = target + np.vstack([np.eye(3), -np.eye(3)]) * arrow
    assert outside_the_free_view(app, client, tips) == []


def test_go_to_the_problem_frames_its_point_and_obstacle_in_the_asking_browser(app: App) -> None:
    """Go to the problem did not move the camera (issue 18, defect 9): now the asking browser
    sees the point and the obstacle, zoomed in from the whole view; another browser is kept."""
    camera, other = FakeCamera(), FakeCamera()
    client = fake_client(9, camera)
    app.tools.frame_all(client)
    whole = float(np.linalg.norm(camera.position - camera.look_at))
    kept = (other.position.copy(), other.look_at.copy())
    point = len(app.editor.path) // 2
    ob = int(
        np.argmin([np.linalg.norm(o.center - app.editor.path[point]) for o in app.scene.obstacles])
    )
    app.go_to_problem(head=None, point=point, obstacle=ob, client=client)
    assert app.wait_frame()
    assert float(np.linalg.norm(camera.position - camera.look_at)) < whole
    shown = np.vstack([app.editor.path[point], app.scene.obstacles[ob].center]) * MM
    assert outside_the_free_view(app, client, shown) == []
    np.testing.assert_array_equal(other.position, kept[0])
    np.testing.assert_array_equal(other.look_at, kept[1])
