"""Framing in a real browser: the scene lands in the part of the canvas the panel leaves free.

The control panel's rectangle is measured from the DOM (the floating pane
holding the "Frame all" button), each control point's screen position is
projected with the browser's own three.js camera, and both are polled
until they agree or a deadline passes (software rendering under load is slow).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from scdm.scene import bundled_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.server.origin import make_server
from tests import test_app_e2e as e2e
from tests._helpers import (
    TIMEOUT_MS,
    VIEWPORT,
    client_array,
    drag_mouse,
    gizmo_arrow,
    open_page,
    plainly_lit,
    wait_for,
    wait_framed,
)

POINTS_ON_SCREEN = """() => {
  const m = window.__viserMutable;
  const node = window.__viserSceneTree.getState()['/path/points'];
  if (!node || !m.camera || !m.canvas) return null;
  const p = node.message.props.batched_positions;
  const root = m.nodeRefFromName['/path/points'];
  if (!root) return null;
  root.updateWorldMatrix(true, false);
  const rect = m.canvas.getBoundingClientRect();
  const out = [];
  for (let i = 0; i < p.length / 3; i++) {
    const v = new m.camera.position.constructor(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
    root.localToWorld(v);
    const q = v.project(m.camera);
    out.push([rect.left + (q.x + 1) / 2 * rect.width, rect.top + (1 - q.y) / 2 * rect.height,
              q.z]);
  }
  return {points: out, canvas: [rect.left, rect.top, rect.right, rect.bottom]};
}"""

PANEL_RECT = """() => {
  const button = [...document.querySelectorAll('button')].find(
    (b) => b.textContent.trim() === 'Frame all');
  if (!button) return null;
  let el = button.parentElement;
  while (el && el !== document.body) {
    const style = getComputedStyle(el);
    const r = el.getBoundingClientRect();
    if ((style.position === 'absolute' || style.position === 'fixed') && r.width >= 250) {
      return [r.left, r.top, r.right, r.bottom];
    }
    el = el.parentElement;
  }
  return null;
}"""


def _screen_problems(page: Any, named: list[tuple[str, float, float, float]]) -> list[str]:
    """Which of ``named`` (name, x, y, depth in -1..1) are clipped, off the canvas or under
    the panel (empty: all are seen)."""
    shown = page.evaluate(POINTS_ON_SCREEN)
    panel = page.evaluate(PANEL_RECT)
    if shown is None or panel is None:
        return ["the scene or the panel is not there yet"]
    left, top, right, bottom = shown["canvas"]
    problems = []
    for name, x, y, z in named:
        if not (-1 < z < 1):
            problems.append(f"{name} is behind the camera or clipped (z={z:.3f})")
        elif not (left <= x <= right and top <= y <= bottom):
            problems.append(f"{name} at ({x:.0f}, {y:.0f}) is off the canvas")
        elif x >= panel[0] and panel[1] <= y <= panel[3]:
            problems.append(f"{name} at ({x:.0f}, {y:.0f}) is under the panel {panel}")
    return problems


def uncovered_problems(page: Any) -> list[str]:
    """What is wrong with the view now: points off the canvas or under the panel (empty: fine)."""
    shown = page.evaluate(POINTS_ON_SCREEN)
    if shown is None:
        return ["the scene is not there yet"]
    return _screen_problems(
        page, [(f"point {i}", x, y, z) for i, (x, y, z) in enumerate(shown["points"])]
    )


def wait_uncovered(page: Any, timeout: float = 20.0) -> list[str]:
    deadline = time.monotonic() + timeout
    while True:
        problems = uncovered_problems(page)
        if not problems or time.monotonic() > deadline:
            return problems
        time.sleep(0.2)


served = e2e.served  # the demo as scdm-app serves it, one app per test module


@pytest.fixture(scope="module")
def page(browser: Any, served: App) -> Iterator[Any]:
    pg = open_page(browser, served, nodes=("/path/points",))
    pg.get_by_role("button", name="Frame all").wait_for(timeout=TIMEOUT_MS)
    yield pg
    pg.close()


def test_a_new_browser_sees_the_whole_path_left_of_the_panel(page: Any) -> None:
    assert wait_uncovered(page) == []
    panel = page.evaluate(PANEL_RECT)
    assert panel[2] - panel[0] >= 300, "the measured panel is the control panel"


def test_the_browser_reports_its_canvas_and_panel_and_framing_uses_them(
    browser: Any,
    served: App,
) -> None:
    """At half a device pixel per CSS pixel (as the other browser tests render), the
    framing still fills exactly the part left of the panel the browser measured."""
    pg = browser.new_page(viewport=VIEWPORT)
    pg.set_default_timeout(TIMEOUT_MS)
    try:
        before = set(served.server.get_clients())
        pg.goto(f"http://127.0.0.1:{served.server.get_port()}/?fixedDpr=0.5")
        pg.wait_for_function(
            "() => window.__viserSceneTree && window.__viserSceneTree.getState()['/path/points']",
            timeout=TIMEOUT_MS,
        )
        # The page's report arrives a moment after it loads and again whenever the panel
        # settles (it lays out over a few frames; a busy machine draws them slowly): wait
        # until the server holds the report of what the page shows now.
        deadline = time.monotonic() + 60.0
        matched = None
        while matched is None and time.monotonic() < deadline:
            panel = pg.evaluate(PANEL_RECT)
            canvas = pg.evaluate("() => window.__viserMutable.canvas.getBoundingClientRect().width")
            for cid in set(served.server.get_clients()) - before:
                geometry = served.tools.cameras.geometry(cid)
                if (
                    geometry is not None
                    and geometry.panel is not None
                    and abs(geometry.width - canvas) <= 1.0
                    and abs(geometry.panel[0] - panel[0]) <= 1.0
                ):
                    matched = geometry
            time.sleep(0.2)
        assert matched is not None, "the server holds the browser's report of its view"
        assert wait_uncovered(pg) == []
        shown = pg.evaluate(POINTS_ON_SCREEN)
        xs = [p[0] for p in shown["points"]]
        assert max(xs) >= 0.5 * panel[0], "the scene fills the free part, not a corner of it"
    finally:
        pg.close()
        deadline = time.monotonic() + 20.0  # the other tests expect one browser
        while len(served.server.get_clients()) > len(before) and time.monotonic() < deadline:
            time.sleep(0.1)


def test_frame_all_after_the_view_moved_away(page: Any, served: App) -> None:
    (client,) = served.server.get_clients().values()
    client.camera.position = (30.0, 30.0, 10.0)  # far off: the path is a few pixels ...
    client.camera.look_at = (40.0, 40.0, 0.0)  # ... and looked away from
    deadline = time.monotonic() + 20.0
    while not uncovered_problems(page) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert uncovered_problems(page), "the view moved away"
    page.get_by_role("button", name="Frame all").click()
    assert wait_uncovered(page) == []


@pytest.mark.parametrize("name", ["Top", "Front", "Side"])
def test_a_standard_view_looks_from_its_side_and_shows_the_whole_path(
    page: Any, served: App, name: str
) -> None:
    from scdm_app.view.tools import STANDARD_VIEWS

    (client,) = served.server.get_clients().values()
    page.get_by_role("button", name=name, exact=True).click()

    def from_its_side() -> bool:
        back = np.asarray(client.camera.position) - np.asarray(client.camera.look_at)
        return float(np.dot(back / np.linalg.norm(back), STANDARD_VIEWS[name])) > 0.999

    assert wait_for(from_its_side), (name, client.camera.position, client.camera.look_at)
    assert wait_uncovered(page) == []


def along(
    origin: tuple[float, float], arrow: tuple[float, float], px: float
) -> tuple[float, float]:
    """A step of ``px`` pixels on the screen from a gizmo's centre toward its arrow."""
    dx, dy = arrow[0] - origin[0], arrow[1] - origin[1]
    norm = max((dx * dx + dy * dy) ** 0.5, 1e-9)
    return dx / norm * px, dy / norm * px


def test_dragging_the_head_target_with_the_mouse_grows_the_path(page: Any, served: App) -> None:
    """The head target's arrow dragged away from the path's end: the path grows by steps."""
    path0 = served.editor.path.copy()
    step = served.step_length()
    page.get_by_role("button", name="Frame all").click()
    assert wait_uncovered(page) == []
    wait_framed(page, served)
    deadline = time.monotonic() + 20.0
    arrows = None
    while time.monotonic() < deadline:  # the target sits a step past the end, drawn
        arrows = gizmo_arrow(page, 0, "/path/head_target")
        if arrows is not None:
            break
        time.sleep(0.2)
    assert arrows is not None
    drag_mouse(page, arrows[1], along(*arrows, 20.0), 5)  # 100 px outward along the arrow
    deadline = time.monotonic() + 20.0
    while len(served.editor.path) == len(path0) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert served.wait_idle(60)
    path = served.editor.path
    assert len(path) > len(path0), "the path grew"
    np.testing.assert_array_equal(path[: len(path0)], path0)
    lines = np.linalg.norm(np.diff(path[len(path0) - 1 :], axis=0), axis=1)
    np.testing.assert_allclose(lines, step, rtol=1e-9)  # one control line per step length
    shown = client_array(page, "/path/points", "batched_positions") / MM
    deadline = time.monotonic() + 20.0
    while len(shown) != len(path) and time.monotonic() < deadline:
        time.sleep(0.2)
        shown = client_array(page, "/path/points", "batched_positions") / MM
    np.testing.assert_allclose(shown, path, atol=0.05)
    served.undo()
    assert served.wait_idle(60)


def test_follow_the_head_moves_this_browsers_camera_with_the_head(page: Any, served: App) -> None:
    served.set_head(400.0)
    assert served.wait_idle(60)
    (client,) = served.server.get_clients().values()
    page.get_by_role("button", name="Frame all").click()
    assert wait_uncovered(page) == []
    page.get_by_role("checkbox", name="Follow the head").check()
    deadline = time.monotonic() + 20.0
    while not served.tools.cameras.following(client.client_id) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert served.tools.cameras.following(client.client_id)
    time.sleep(1.0)  # the framing onto the head reaches the browser and comes back
    frame = served.frame
    assert frame is not None and frame.joints is not None
    head0, camera0 = frame.joints[-1] * MM, np.asarray(client.camera.position).copy()
    served.set_head(1600.0)
    assert served.wait_idle(60)
    frame = served.frame
    assert frame is not None and frame.joints is not None
    moved = frame.joints[-1] * MM - head0
    assert np.linalg.norm(moved) > 0.5
    deadline = time.monotonic() + 20.0
    shift = np.zeros(3)
    while time.monotonic() < deadline:  # what the browser reports back of its camera
        shift = np.asarray(client.camera.position) - camera0
        if np.allclose(shift, moved, atol=1e-3):
            break
        time.sleep(0.2)
    np.testing.assert_allclose(shift, moved, atol=1e-3)
    page.get_by_role("checkbox", name="Follow the head").uncheck()
    deadline = time.monotonic() + 20.0
    while served.tools.cameras.following(client.client_id) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not served.tools.cameras.following(client.client_id)


def head_target_problems(page: Any) -> list[str]:
    """The head target's arrows off the canvas or under the panel (empty: fine)."""
    named = []
    for axis in range(3):
        found = gizmo_arrow(page, axis, "/path/head_target")
        if found is None:
            return ["the head target is not drawn yet"]
        named += [(f"arrow {axis}", x, y, 0.0) for x, y in found]  # drawn: in the frustum
    return _screen_problems(page, named)


def test_an_uploaded_scene_is_framed_with_its_head_target_in_view(page: Any, served: App) -> None:
    """Uploaded from the Files tab, as a person does: every point and the head target's
    arrows are seen, none under the panel (issue 18: it was framed against the top edge)."""
    page.get_by_role("tab", name="Files").click()
    page.locator("input[type=file]").first.set_input_files(str(bundled_scene_path("feeder_cavity")))
    deadline = time.monotonic() + 30.0
    while served.scene.name != "feeder_cavity" and time.monotonic() < deadline:
        time.sleep(0.1)
    assert served.wait_idle(60)
    assert wait_uncovered(page) == []  # a new scene is framed in every browser
    deadline = time.monotonic() + 20.0
    while head_target_problems(page) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert head_target_problems(page) == []
    page.get_by_role("tab", name="Path").click()  # where the view tools are, for what follows


def test_frame_all_on_the_feeder_scene(page: Any, served: App) -> None:
    if served.scene.name != "feeder_cavity":
        assert served.open_bundled("feeder_cavity")
        assert wait_for(lambda: served.scene.name == "feeder_cavity", 30.0)
    assert served.wait_idle(60)
    assert wait_uncovered(page) == []
    (client,) = served.server.get_clients().values()
    client.camera.look_at = (-3.0, 2.0, 0.0)
    page.get_by_role("button", name="Frame all").click()
    assert wait_uncovered(page) == []
    n = page.evaluate(POINTS_ON_SCREEN)["points"]
    assert len(n) == len(served.editor.path)


def test_a_long_thin_scene_is_usable_at_first_view(browser: Any, page: Any) -> None:
    """100 links of 30 mm on a 301-point path: seen left of the panel, points a few pixels
    wide, and a 30 px drag of the handle moves the point at most "Drag mm per pixel" a pixel."""
    from benchmarks.bench_app import long_scene

    page.close()  # one page renders at a time: software rendering is slow
    server = plainly_lit(make_server(host="127.0.0.1", port=0))
    app = App(server, long_scene(n_points=301))
    pg = None
    try:
        assert app.wait_frame(120)
        pg = browser.new_page(viewport=VIEWPORT)
        pg.goto(f"http://127.0.0.1:{server.get_port()}/?fixedDpr=0.5")
        pg.wait_for_function(
            "() => { const n = window.__viserSceneTree &&"
            " window.__viserSceneTree.getState()['/path/points'];"
            " return n && n.message.props.batched_positions.length === 903"
            " && window.__viserMutable.nodeRefFromName['/path/handle']; }",
            timeout=120_000,
        )
        assert wait_uncovered(pg, timeout=60.0) == []
        (client,) = server.get_clients().values()
        radius_px = RADIUS_ON_SCREEN
        deadline = time.monotonic() + 30.0
        smallest = 0.0
        while time.monotonic() < deadline:  # the size follows the framed camera
            smallest = float(min(pg.evaluate(radius_px)))
            if smallest >= 3.0:
                break
            time.sleep(0.3)
        assert smallest >= 3.0, f"the smallest point is {smallest:.2f} px wide"
        index = 150
        app.select(index)
        assert app.wait_frame(60)
        before = app.editor.path.copy()
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:  # the handle reached the point in the browser
            at = pg.evaluate(HANDLE_AT)
            if np.allclose(np.asarray(at) / MM, before[index], atol=1.0):
                break
            time.sleep(0.2)
        np.testing.assert_allclose(np.asarray(at) / MM, before[index], atol=1.0)
        wait_framed(pg, app, timeout=60.0)
        arrows = gizmo_arrow(pg, 2)
        assert arrows is not None, "the handle is drawn"
        drag_mouse(pg, arrows[1], along(*arrows, 10.0), 3)  # 30 px along the z arrow
        deadline = time.monotonic() + 30.0
        while np.array_equal(app.editor.path, before) and time.monotonic() < deadline:
            time.sleep(0.1)
        moved = float(np.linalg.norm(app.editor.path[index] - before[index]))
        limit = float(app.tools.drag_scale.value)
        assert 0.0 < moved <= 30 * limit * 1.2, f"a 30 px drag moved the point {moved:.0f} mm"
        np.testing.assert_array_equal(
            np.delete(app.editor.path, index, 0), np.delete(before, index, 0)
        )
        assert client.camera.image_width > 0
    finally:
        if pg is not None:
            pg.close()
        app.close()
        server.stop()


HANDLE_AT = """() => {
  const m = window.__viserMutable;
  const p = m.nodeRefFromName['/path/handle'].position;  // in its parent /path: the world
  return [p.x, p.y, p.z];
}"""

RADIUS_ON_SCREEN = """() => {
  const m = window.__viserMutable;
  const props = window.__viserSceneTree.getState()['/path/points'].message.props;
  const p = props.batched_positions, s = props.batched_scales;
  const root = m.nodeRefFromName['/path/points'];
  const rect = m.canvas.getBoundingClientRect();
  const V = m.camera.position.constructor;
  const right = new V().setFromMatrixColumn(m.camera.matrixWorld, 0).normalize();
  const out = [];
  for (let i = 0; i < p.length / 3; i++) {
    const c = new V(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
    root.localToWorld(c);
    const e = c.clone().addScaledVector(right, s[i]);
    const a = c.project(m.camera), b = e.project(m.camera);
    out.push(Math.hypot((b.x - a.x) / 2 * rect.width, (b.y - a.y) / 2 * rect.height));
  }
  return out;
}"""
