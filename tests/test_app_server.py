"""The web app on a real viser server, driven through its handles (no browser).

Each test drives the app the way a browser would (a gizmo's pose and its
update callbacks, slider values, button clicks) and checks that the scene
nodes show exactly what :mod:`scdm` computes for the edited state.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import viser

from scdm import Scene, SlidingControlPoints, demo_scene_path
from scdm.hardware import SteppedClock
from scdm.scene import bundled_scene_path
from scdm_app import App
from scdm_app._main import main
from scdm_app._units import MM
from scdm_app.compute.player import TICK
from scdm_app.server.ordered import Pose
from tests._helpers import (
    SharedApp,
    call_back,
    local_server,
    open_app,
    run_until,
    sent_pose,
    shared_app,
    wait_for,
)

TOL = 2e-5  # m; the scene is sent as float32


class GizmoEvent:
    """What viser passes to a transform-controls callback."""

    def __init__(self, target: object, phase: str, client: object = None) -> None:
        self.target = target
        self.phase = phase
        self.client = client
        self.client_id = None


class ClickEvent:
    """What viser passes to a GUI button callback."""

    def __init__(self, target: object) -> None:
        self.target = target
        self.client = None
        self.client_id = None


def drag(app: App, points_mm: list[np.ndarray]) -> None:
    """Drag the handle through ``points_mm`` like a browser: start, updates, end."""
    handle = app.gizmo
    fire(handle, "start")
    for p in points_mm:
        fire(handle, "update", sent_pose(handle, p))
    fire(handle, "end")


def fire(handle: viser.TransformControlsHandle, phase: str, pose: Pose | None = None) -> None:
    """Run the handle's callbacks on one phase; an update carries the pose it was sent with."""
    for cb in list(handle._impl_aux.update_cb):
        call_back(cb, GizmoEvent(handle if pose is None else pose, phase))


def click(button: object) -> None:
    for cb in list(button._impl.update_cb):  # type: ignore[attr-defined]
        cb(ClickEvent(button))


@pytest.fixture()
def server() -> Iterator[viser.ViserServer]:
    with local_server() as srv:
        yield srv


@pytest.fixture()
def demo() -> Scene:
    return Scene.load(demo_scene_path())


@pytest.fixture(scope="module")
def shared() -> Iterator[SharedApp]:
    """One demo app for the module's tests (reset before each: :class:`SharedApp`)."""
    with shared_app(Scene.load(demo_scene_path())) as s:
        yield s


@pytest.fixture()
def app(shared: SharedApp) -> App:
    return shared.fresh()


def shown_joints(app: App) -> np.ndarray:
    """Joint points (mm) as the scene nodes hold them."""
    return np.asarray(app.view.nodes["joints"].batched_positions, dtype=float) / MM


def solver_for(app: App) -> SlidingControlPoints:
    return SlidingControlPoints.from_scene(app.scene.with_path(app.editor.path))


def test_opens_with_the_snake_at_the_start(app: App, demo: Scene) -> None:
    expected = SlidingControlPoints.from_scene(demo).follow(0.0)
    np.testing.assert_allclose(shown_joints(app), expected, atol=TOL / MM)
    links = np.asarray(app.view.nodes["links"].batched_positions) / MM
    np.testing.assert_allclose(links, (expected[:-1] + expected[1:]) / 2, atol=TOL / MM)
    assert app.frame is not None and app.frame.valid
    assert app.frame.n_windows == SlidingControlPoints.from_scene(demo).n_windows
    assert app.view.nodes["points"].batched_positions.shape == (len(demo.path), 3)
    assert app.view._chunks, "the safety region is drawn"


def test_the_header_counts_what_the_user_sees_not_the_solvers_windows(app: App) -> None:
    """Path lines longer than a link are split into more sliding windows; that is the
    solver's business, so the header's counts change only when the user's scene does."""
    first = app.panels.status.content.splitlines()[0]
    n_links, k = app.scene.robot.n_links, len(app.editor.path)
    assert f"{k} control points, {n_links} links" in first
    windows = app.frame.n_windows if app.frame else 0
    far = app.editor.path[-1] + np.array([0.0, 0.0, 20.0 * app.scene.robot.link_length])
    app.move_point(len(app.editor.path) - 1, far)
    assert app.wait_idle()
    assert app.frame is not None and app.frame.n_windows > windows  # the solver did change
    assert (
        app.panels.status.content.splitlines()[0].split(": path ")[1].split(", ", 1)[1]
        == (first.split(": path ")[1].split(", ", 1)[1])
    )


def test_head_slider_moves_the_snake(app: App, demo: Scene) -> None:
    scp = SlidingControlPoints.from_scene(demo)
    for head in (350.0, 1234.5, scp.path_length):
        app.panels.head.value = head
        assert app.wait_frame()
        np.testing.assert_allclose(shown_joints(app), scp.follow(head), atol=TOL / MM)
        head_node = np.asarray(app.view.nodes["head"].position) / MM
        np.testing.assert_allclose(head_node, scp.follow(head)[-1], atol=TOL / MM)
    assert app.panels.head.max == pytest.approx(scp.path_length, abs=0.1)


def test_dragging_a_point_moves_path_region_and_snake(app: App, demo: Scene) -> None:
    app.panels.head.value = 1500.0
    app.panels.selected.value = 7
    assert app.wait_idle()
    chunk_keys = [c.key for c in app.view._chunks]
    start = demo.path[7].copy()
    moves = [start + np.array([0.0, 3.0 * i, 2.0 * i]) for i in range(1, 11)]
    drag(app, moves)
    assert app.wait_idle()
    assert app.frame is not None and app.frame.valid
    np.testing.assert_allclose(app.editor.path[7], moves[-1], atol=1e-6)
    shown_path = np.asarray(app.view.nodes["points"].batched_positions) / MM
    np.testing.assert_allclose(shown_path, app.editor.path, atol=TOL / MM)
    np.testing.assert_allclose(shown_joints(app), solver_for(app).follow(1500.0), atol=TOL / MM)
    assert [c.key for c in app.view._chunks] != chunk_keys, "the region followed"
    app.undo()  # one undo takes the whole drag back
    assert app.wait_idle()
    np.testing.assert_array_equal(app.editor.path, demo.path)
    np.testing.assert_allclose(
        shown_joints(app), SlidingControlPoints.from_scene(demo).follow(1500.0), atol=TOL / MM
    )
    app.redo()
    assert app.wait_idle()
    np.testing.assert_allclose(app.editor.path[7], moves[-1], atol=1e-6)


def test_invalid_position_keeps_the_last_valid_snake(app: App, demo: Scene) -> None:
    app.panels.head.value = 2000.0
    app.panels.selected.value = 9
    assert app.wait_idle()
    before = shown_joints(app).copy()
    bad = demo.path[8].copy()  # on top of the previous point: no path
    drag(app, [bad])
    assert app.wait_idle()
    frame = app.frame
    assert frame is not None and not frame.valid
    assert "path[9]" in (frame.problem or "")
    assert frame.problem_point == 9
    np.testing.assert_allclose(shown_joints(app), before, atol=TOL / MM)
    label = app.view.nodes["problem"]
    assert label.visible and "repeats" in label.text
    assert "repeats" in app.panels.status.content
    sharp = demo.path[9] + np.array([0.0, 0.0, -400.0])  # a hairpin: control angle far off
    drag(app, [sharp])
    assert app.wait_idle()
    assert app.frame is not None
    if not app.frame.valid:
        np.testing.assert_allclose(shown_joints(app), before, atol=TOL / MM)
    app.undo()
    app.undo()
    assert app.wait_idle()
    assert app.frame is not None and app.frame.valid
    assert not app.view.nodes["problem"].visible


def test_control_angle_outside_working_range_is_shown_not_drawn(app: App, demo: Scene) -> None:
    path = demo.path.copy()
    path[7] += np.array([0.0, 60.0, 40.0])
    sol = SlidingControlPoints.from_scene(demo.with_path(path)).solve(1500.0)
    assert sol.ok[0], "a configuration exists ..."
    bad = [v for v in sol.violations if v.kind == "control_angle" and v.excess > 1.0]
    assert bad, "... but a control angle is well outside the working range"
    app.panels.head.value = 1500.0
    app.panels.selected.value = 7
    assert app.wait_idle()
    before = shown_joints(app).copy()
    drag(app, [path[7]])
    assert app.wait_idle()
    frame = app.frame
    assert frame is not None and not frame.valid
    assert "control angle" in (frame.problem or "")
    np.testing.assert_allclose(shown_joints(app), before, atol=TOL / MM)
    assert frame.point_status[bad[0].index] >= 2
    assert app.view.nodes["problem"].visible
    np.testing.assert_allclose(app.editor.path[7], path[7])  # the edit itself is kept


def test_insert_delete_undo_redo(app: App, demo: Scene) -> None:
    k = len(demo.path)
    app.panels.selected.value = 4
    click(app.panels.insert)
    assert app.wait_idle()
    assert len(app.editor.path) == k + 1 and app.editor.selected == 5
    np.testing.assert_allclose(app.editor.path[5], (demo.path[4] + demo.path[5]) / 2)
    assert app.view.nodes["points"].batched_positions.shape == (k + 1, 3)
    assert app.panels.selected.max == k
    click(app.panels.delete)
    assert app.wait_idle()
    np.testing.assert_array_equal(app.editor.path, demo.path)
    click(app.panels.undo)
    assert app.wait_idle()
    assert len(app.editor.path) == k + 1
    click(app.panels.redo)
    assert app.wait_idle()
    assert len(app.editor.path) == k
    assert app.panels.redo.disabled == (not app.editor.can_redo)


def test_step_move_appends_a_turned_control_line(app: App, demo: Scene) -> None:
    app.panels.step.value = 150.0
    app.panels.alpha.value = 0
    app.panels.beta.value = 0
    click(app.panels.step_button)
    assert app.wait_idle()
    path = app.editor.path
    assert len(path) == len(demo.path) + 1
    last = demo.path[-1] - demo.path[-2]
    np.testing.assert_allclose(path[-1], demo.path[-1] + 150.0 * last / np.linalg.norm(last))
    app.panels.alpha.value = 20
    click(app.panels.step_button)
    assert app.wait_idle()
    d1 = path[-1] - path[-2]
    d2 = app.editor.path[-1] - app.editor.path[-2]
    angle = np.degrees(np.arccos(d1 @ d2 / np.linalg.norm(d1) / np.linalg.norm(d2)))
    assert angle == pytest.approx(20.0, abs=1e-6)
    assert app.frame is not None
    assert app.frame.path_length == pytest.approx(solver_for(app).path_length)
    assert app.panels.head.max == pytest.approx(solver_for(app).path_length, abs=0.1)


def test_a_fast_drag_never_queues_work(app: App, demo: Scene) -> None:
    app.panels.selected.value = 10
    assert app.wait_idle()
    frames = app.worker.frames
    handle = app.gizmo
    fire(handle, "start")
    last = demo.path[10]
    for i in range(300):  # far faster than the worker can draw
        last = demo.path[10] + np.array([0.0, 0.2 * i, 0.0])
        fire(handle, "update", sent_pose(handle, last))
    fire(handle, "end")
    assert app.wait_idle()
    assert app.worker.frames - frames < 150
    np.testing.assert_allclose(app.editor.path[10], last, atol=1e-6)
    shown_path = np.asarray(app.view.nodes["points"].batched_positions) / MM
    np.testing.assert_allclose(shown_path[10], last, atol=TOL / MM)
    np.testing.assert_allclose(
        shown_joints(app), solver_for(app).follow(app.frame.head), atol=TOL / MM
    )


def test_analysis_fills_plots_and_problems(app: App, demo: Scene) -> None:
    analysis = app.analysis
    assert analysis is not None and analysis.version == app.editor.version
    motion = app.motion()
    assert motion is not None and motion.source == "R-SCP"
    t = app.panels.plots.speed_plot.data[0]
    assert 10 < len(t) <= 700 and t[-1] == pytest.approx(motion.duration)
    peak = np.asarray(app.panels.plots.speed_plot.data[1]).max()
    assert peak == pytest.approx(motion.trajectory.joint_speeds().max())
    assert peak <= demo.limits.v_max * (1 + 1e-6), "R-SCP holds v_max"
    assert len(app.panels.plots.angle_plot.data) == 3
    assert np.all(app.panels.plots.angle_plot.data[2] == pytest.approx(30.0))
    # The demo path's planning angles pass 30 degrees at its corners (README).
    assert any(p.kind == "planning_angle" for p in analysis.problems)
    assert "planning angle" in app.panels.problems.content
    assert "duration" in app.panels.motion_info.content
    assert "R-SCP planned" in app.panels.motion_info.content


def test_playback_moves_the_head_in_the_motions_time_and_stops_at_the_end(
    server: viser.ViserServer, demo: Scene
) -> None:
    """On a virtual clock: 18 ticks at speed 5 move the head 3 s along R-SCP's timing."""
    clock = SteppedClock()
    app = open_app(server, demo, clock=clock)
    try:
        assert wait_for(lambda: (m := app.motion()) is not None and m.source == "R-SCP", 60.0)
        motion = app.motion()
        assert motion is not None
        app.panels.speed.value = 5.0
        app.panels.loop.value = "off"
        click(app.panels.play)
        assert app.player.playing
        assert wait_for(lambda: clock.waiting() > 0)  # the player ticks on the clock
        clock.advance(18.5 * TICK)
        expected = motion.head_at(float(motion.t[0]) + 18 * TICK * 5.0)
        assert 0.0 < expected < motion.head_lengths[-1]
        assert app.editor.head == pytest.approx(expected, abs=1e-6)
        click(app.panels.play)  # pause
        assert not app.player.playing
        clock.advance(1.0)
        assert app.editor.head == pytest.approx(expected, abs=1e-6)  # paused: stays
        assert app.wait_frame()
        head = app.editor.head
        np.testing.assert_allclose(shown_joints(app), solver_for(app).follow(head), atol=TOL / MM)
        app.panels.direction.value = "coil back"
        click(app.panels.play)
        assert wait_for(lambda: clock.waiting() > 0)
        back_from = clock.now()
        assert run_until(clock, lambda: not app.player.playing, limit=5.0, step=TICK)
        assert app.editor.head == pytest.approx(0.0)
        # The 3 s of motion back at speed 5 take the 18 ticks the way out took.
        assert abs((clock.now() - back_from) - 18 * TICK) <= 2 * TICK
    finally:
        clock.close()
        app.close()


def test_save_export_and_load(app: App, demo: Scene, scenes_dir) -> None:
    app.panels.selected.value = 3
    drag(app, [demo.path[3] + np.array([0.0, 30.0, 0.0])])
    assert app.wait_idle()
    saved = Scene.from_json(app.scene_json())
    np.testing.assert_allclose(saved.path, app.editor.path)
    csv = app.export_motion("csv").decode()
    assert csv.splitlines()[0].startswith("t,")
    data = json.loads(app.export_motion("json"))
    assert len(data["t"]) > 10
    assert not app.load_scene_text('{"robot": 1}', name="broken")
    assert "path: is missing" in app.panels.notices[-1][1]
    assert len(app.editor.path) == len(demo.path)
    feeder = (scenes_dir / "feeder_cavity.json").read_text()
    assert app.load_scene_text(feeder, name="feeder_cavity")
    assert app.wait_idle(60)
    other = Scene.load(scenes_dir / "feeder_cavity.json")
    assert app.scene.name == "feeder_cavity"
    np.testing.assert_allclose(
        shown_joints(app), SlidingControlPoints.from_scene(other).follow(0.0), atol=TOL / MM
    )
    assert app.view.nodes["links"].batched_positions.shape == (other.robot.n_links, 3)


def test_callbacks_never_raise(app: App) -> None:
    handle = app.gizmo
    fire(
        handle, "update", sent_pose(handle, (float("nan"), 0.0, 0.0))
    )  # refused with a located notification, not raised
    app.select(0)  # path[0] is fixed: notified, not raised
    app.panels.position.value = (1.0, 2.0, 3.0)
    assert app.wait_idle()
    assert app.frame is not None
    app.step_move(step=-5.0, alpha_deg=0.0, beta_deg=0.0)  # refused with a notification
    assert app.wait_idle()
    assert [t for t, _ in app.panels.notices] == ["Drag refused", "path[0] is fixed", "Step move"]


def test_cli_serves_and_stops(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--scene", "/nonexistent/scene.json"]) == 2
    assert "cannot be read" in capsys.readouterr().err
    stop = threading.Event()
    threading.Timer(3.0, stop.set).start()
    assert main(["--port", "0"], stop=stop) == 0
    out = capsys.readouterr().out
    assert "first_reach at http://127.0.0.1:" in out  # the app opens on its own scene


def test_simulated_controller_sends_and_shows_the_actual_robot(
    server: viser.ViserServer, scenes_dir
) -> None:
    scene = Scene.load(scenes_dir / "feeder_cavity.json")
    app = App(server, scene)
    try:
        assert app.wait_idle(60)
        device = app.device
        device.mode.value = "simulated"
        assert not device.connect.disabled
        click(device.connect)
        assert device.connect.label == "Disconnect" and not device.send.disabled
        click(device.send)
        deadline = time.monotonic() + 10.0
        while "actual" not in app.view.nodes and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "actual" in app.view.nodes, "telemetry draws the actual robot"
        time.sleep(0.5)
        status = device.robot.controller.status()
        assert status.state == "running" and status.targets_acked > 0
        telemetry = device.robot.controller.telemetry()
        actual = np.asarray(app.view.nodes["actual"].batched_positions) / MM
        mids = (telemetry.joints[:-1] + telemetry.joints[1:]) / 2
        assert np.abs(actual - mids).max() < 50.0  # drawn from a recent measurement
        assert telemetry.tracking_error < 5.0
        assert "running" in device.info.content
        time.sleep(0.3)  # the planned robot follows the run
        assert app.wait_frame()
        np.testing.assert_allclose(
            shown_joints(app), device.robot.controller.telemetry().planned_joints, atol=30.0
        )
        click(device.estop)
        assert device.robot.controller.status().state == "estopped"
        click(device.reset)
        assert device.robot.controller.status().state == "idle"
        click(device.connect)  # disconnect
        assert device.robot.controller is None and not app.view.nodes["actual"].visible
    finally:
        app.close()


def test_a_refused_trajectory_is_reported(app: App) -> None:
    app.device.mode.value = "simulated"
    click(app.device.connect)
    click(app.device.send)  # the demo's joints pass 30 degrees leaving the drum: refused
    assert app.device.robot.controller.status().state == "idle"
    title, body = app.panels.notices[-1]
    assert title == "Trajectory refused" and "joint angle" in body
    app.device.disconnect()


def test_index_labels_on_demand(app: App, demo: Scene) -> None:
    assert not app.view._labels
    app.panels.labels.value = True
    assert app.wait_idle()
    texts = [label.text for label in app.view._labels]
    assert texts == [str(i) for i in range(len(demo.path))]
    np.testing.assert_allclose(
        np.asarray(app.view._labels[5].position) / MM, demo.path[5], atol=TOL / MM
    )
    app.panels.region.value = False
    assert app.wait_idle()
    assert not app.view._chunks
    app.panels.labels.value = False
    app.panels.region.value = True
    assert app.wait_idle()
    assert not app.view._labels and app.view._chunks


def test_opens_on_the_app_scene_and_the_picker_opens_every_bundled_scene(
    server: viser.ViserServer,
) -> None:
    from scdm.scene import APP_SCENE, bundled_scene_names
    from scdm_app._app import load_scene

    app = App(server, load_scene(None))
    try:
        assert app.wait_idle(60)
        picker = app.panels.scene_picker
        assert picker.value == APP_SCENE and tuple(picker.options) == tuple(bundled_scene_names())
        for name in ("ccdhrm_demo", APP_SCENE):
            assert app.open_bundled(name)
            assert app.wait_idle(60)
            assert app.scene.name == name and picker.value == name
        before = app.scene.name
        assert not app.open_bundled("../../../etc/passwd")  # a browser's value is hostile
        assert app.scene.name == before and "no bundled scene" in app.panels.notices[-1][1]
        # An uploaded scene is named in the picker, not the bundled one it replaced.
        text = Scene.load(bundled_scene_path("first_reach")).to_json()
        assert app.load_scene_text(text, name="my_cell.json")
        assert app.wait_idle(60)
        assert picker.value == "open: " + app.scene.name
        assert picker.options[0] == picker.value and tuple(picker.options[1:]) == tuple(
            bundled_scene_names()
        )
        picker.value = picker.value  # choosing the open scene opens nothing
        assert app.wait_idle(60) and picker.value.startswith("open: ")
        assert app.open_bundled("ccdhrm_demo") and app.wait_idle(60)
        assert picker.value == "ccdhrm_demo" and tuple(picker.options) == tuple(
            bundled_scene_names()
        )
    finally:
        app.close()


def test_obstacles_have_distinct_colours_and_few_of_them_are_named_in_3d(
    server: viser.ViserServer,
) -> None:
    """The crate was pale grey and nearly invisible, and no obstacle was named (issue 18)."""
    from scdm_app.view.scene import (
        MAX_OBSTACLE_LABELS,
        OBSTACLE_HIT,
        OBSTACLE_OPACITY,
        obstacle_color,
    )

    colours = {obstacle_color(i) for i in range(8)}
    assert len(colours) == 8 and OBSTACLE_HIT not in colours and OBSTACLE_OPACITY >= 0.5
    scene = Scene.load(bundled_scene_path("first_reach"))
    app = App(server, scene)
    try:
        assert app.wait_idle(60)
        labels = {k: v for k, v in app.view.nodes.items() if k.startswith("obstacle_label")}
        assert sorted(h.text for h in labels.values()) == sorted(o.name for o in scene.obstacles)
        assert app.open_bundled("ccdhrm_demo") and app.wait_idle(60)
        assert len(app.scene.obstacles) > MAX_OBSTACLE_LABELS
        assert not any(k.startswith("obstacle_label") for k in app.view.nodes)
        spheres = app.view.nodes["spheres"]
        shown = np.asarray(spheres.batched_colors).reshape(-1, 3)
        ids = app.view._sphere_ids
        hit = app.view._obstacle_hit
        for row, i in zip(shown, ids, strict=True):
            assert tuple(row) == (OBSTACLE_HIT if hit[i] else obstacle_color(i, len(hit)))
    finally:
        app.close()
