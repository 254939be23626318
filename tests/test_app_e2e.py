"""The web app in a real headless browser (Debian's Chromium driven by Playwright).

The page must load and connect, draw the snake that scdm computes, follow
the head-slide slider when the user clicks on it, and follow a control
point when the user drags its handle with the mouse. Without
/usr/bin/chromium these tests skip, unless ``SCDM_REQUIRE_BROWSER=1`` (CI),
in which case they fail.

Scene nodes are read from the client's scene tree
(``window.__viserSceneTree.getState()``: node name -> ``{message: {props}}``,
where batched positions are Float32Arrays) and the gizmo's arrows from the
three.js objects (``window.__viserMutable.nodeRefFromName``).
"""

from __future__ import annotations

import functools
import http.server
import os
import pathlib
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import viser

from scdm import Scene, SlidingControlPoints, demo_scene_path
from scdm.scene import bundled_scene_path
from scdm_app import App
from scdm_app._units import MM
from tests._helpers import (
    TIMEOUT_MS,
    client_array,
    connect_simulated,
    drag_mouse,
    gizmo_arrow,
    open_page,
    plainly_lit,
    point_on_screen,
    serve,
    wait_client_joints,
    wait_for,
    wait_framed,
)

SCREENSHOT = pathlib.Path(__file__).resolve().parents[1] / "assets" / "screenshot.png"


@pytest.fixture(scope="module")
def served() -> Iterator[App]:
    """The demo, served as scdm-app serves it (Origin checked)."""
    with serve(Scene.load(demo_scene_path())) as app:
        yield app


@pytest.fixture(scope="module")
def page(browser: Any, served: App) -> Iterator[Any]:
    pg = open_page(browser, served, nodes=("/snake/joints",), refs=("/path/handle",))
    yield pg
    pg.close()


def test_page_loads_connects_and_draws_the_snake(page: Any, served: App) -> None:
    assert page.get_by_text("Connected").first.is_visible()
    tree = page.evaluate("() => Object.keys(window.__viserSceneTree.getState())")
    for node in ("/snake/links", "/snake/joints", "/snake/head", "/path/points", "/base/drum"):
        assert node in tree
    assert any(name.startswith("/region/chunk_") for name in tree)
    assert "/obstacles/spheres" in tree
    expected = SlidingControlPoints.from_scene(served.scene).follow(served.editor.head)
    np.testing.assert_allclose(wait_client_joints(page, expected), expected, atol=0.05)
    links = client_array(page, "/snake/links", "batched_positions") / MM
    np.testing.assert_allclose(links, (expected[:-1] + expected[1:]) / 2, atol=0.05)


def test_head_slide_slider_moves_the_snake(page: Any, served: App) -> None:
    page.get_by_role("tab", name="Motion").click()
    label = page.locator("label", has_text="Head slide (mm)")
    track = page.locator(f"[id='{label.get_attribute('for')}']")
    box = track.bounding_box()
    assert box is not None
    before = client_array(page, "/snake/joints", "batched_positions").copy()
    page.mouse.click(box["x"] + box["width"] * 0.45, box["y"] + box["height"] / 2)
    deadline = time.monotonic() + 10.0
    while served.editor.head < 100.0 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert served.wait_frame()
    head = served.editor.head
    length = SlidingControlPoints.from_scene(served.scene).path_length
    assert head == pytest.approx(0.45 * length, rel=0.1)
    expected = SlidingControlPoints.from_scene(served.scene.with_path(served.editor.path)).follow(
        min(head, length)
    )
    shown = wait_client_joints(page, expected)
    np.testing.assert_allclose(shown, expected, atol=0.05)
    assert np.abs(shown - before / MM).max() > 100.0, "the snake moved"


def test_clicking_a_point_and_dragging_its_handle_moves_it_and_the_snake(
    page: Any, served: App
) -> None:
    served.set_head(1900.0)  # the head is past point 6: moving it moves the body
    assert served.wait_idle()
    wait_framed(page, served)
    page.mouse.click(*point_on_screen(page, 6))  # clicking a point selects it
    deadline = time.monotonic() + 10.0
    while served.editor.selected != 6 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert served.editor.selected == 6
    assert served.wait_idle()
    time.sleep(0.5)  # the handle's move reaches the browser
    path_before = served.editor.path.copy()
    joints_before = wait_client_joints(
        page, SlidingControlPoints.from_scene(served.scene.with_path(path_before)).follow(1900.0)
    )
    arrows = gizmo_arrow(page, axis=2)  # z: up on the screen
    assert arrows is not None, "the handle is drawn"
    drag_mouse(page, arrows[1], (0.0, -4.0), 3)  # 12 px up: about 45 mm, within the working range
    deadline = time.monotonic() + 10.0
    while np.array_equal(served.editor.path, path_before) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert served.wait_idle()
    moved = served.editor.path[6] - path_before[6]
    assert moved[2] > 5.0, f"the point rose ({moved})"
    assert np.abs(moved[:2]).max() < 1e-6, "only along the dragged axis"
    np.testing.assert_array_equal(np.delete(served.editor.path, 6, 0), np.delete(path_before, 6, 0))
    shown_path = client_array(page, "/path/points", "batched_positions") / MM
    np.testing.assert_allclose(shown_path[6], served.editor.path[6], atol=0.05)
    frame = served.frame
    assert frame is not None and frame.joints is not None
    if frame.valid:
        solver = SlidingControlPoints.from_scene(served.scene.with_path(served.editor.path))
        np.testing.assert_allclose(frame.joints, solver.follow(frame.head), atol=1e-9)
    shown = wait_client_joints(page, frame.joints)
    np.testing.assert_allclose(shown, frame.joints, atol=0.05)
    assert np.abs(shown - joints_before).max() > 0.1, "the snake followed"


def test_a_second_browser_shares_the_editing_state(browser: Any, page: Any, served: App) -> None:
    other = open_page(browser, served, viewport={"width": 640, "height": 480})
    # The app frames a new browser from its report a moment after it loads; a person moves
    # the slider once the page has settled (as the click tests wait, tests._helpers).
    wait_framed(other, served)
    served.set_head(300.0)
    assert served.wait_frame()
    expected = SlidingControlPoints.from_scene(served.scene.with_path(served.editor.path)).follow(
        300.0
    )
    for pg in (page, other):
        np.testing.assert_allclose(wait_client_joints(pg, expected), expected, atol=0.05)
    other.close()


def test_save_export_and_upload_in_the_browser(page: Any, served: App, tmp_path) -> None:
    page.get_by_role("tab", name="Files").click()
    with page.expect_download(timeout=TIMEOUT_MS) as saved:
        page.get_by_role("button", name="Save edited scene").click()
    file = tmp_path / "saved.json"
    saved.value.save_as(file)
    np.testing.assert_allclose(Scene.load(file).path, served.editor.path)
    with page.expect_download(timeout=TIMEOUT_MS) as exported:
        page.get_by_role("button", name="Export trajectory (CSV)").click()
    csv = tmp_path / "t.csv"
    exported.value.save_as(csv)
    assert csv.read_text().splitlines()[0].startswith("t,head_length")
    feeder = bundled_scene_path("feeder_cavity")
    page.locator("input[type=file]").first.set_input_files(str(feeder))
    deadline = time.monotonic() + 20.0
    while served.scene.name != "feeder_cavity" and time.monotonic() < deadline:
        time.sleep(0.1)
    assert served.scene.name == "feeder_cavity"
    assert served.wait_idle(60)
    expected = SlidingControlPoints.from_scene(served.scene).follow(0.0)
    np.testing.assert_allclose(wait_client_joints(page, expected), expected, atol=0.05)


FOREIGN_PAGE = """<!doctype html><html><body><script>
window.result = {opened: false, messages: 0, bytes: 0, closed: false, error: false};
const ws = new WebSocket("ws://127.0.0.1:APP_PORT/", ["PROTOCOL"]);
ws.binaryType = "arraybuffer";
ws.onopen = () => { window.result.opened = true; };
ws.onmessage = (e) => {
  window.result.messages += 1; window.result.bytes += e.data.byteLength || 0;
};
ws.onerror = () => { window.result.error = true; };
ws.onclose = () => { window.result.closed = true; };
</script></body></html>"""


def test_a_page_from_another_origin_cannot_open_the_websocket(
    browser: Any, page: Any, served: App, tmp_path: pathlib.Path
) -> None:
    """A page served from another local port tries the app's websocket: refused, no scene sent."""
    app_port = served.server.get_port()
    html = FOREIGN_PAGE.replace("APP_PORT", str(app_port)).replace(
        "PROTOCOL", f"viser-v{viser.__version__}"
    )
    (tmp_path / "index.html").write_text(html)
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(tmp_path))
    foreign = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=foreign.serve_forever, daemon=True).start()
    clients_before = len(served.server.get_clients())
    other = browser.new_page()
    try:
        other.goto(f"http://127.0.0.1:{foreign.server_address[1]}/index.html")
        other.wait_for_function("() => window.result.closed", timeout=TIMEOUT_MS)
        result = other.evaluate("() => window.result")
        assert result == {"opened": False, "messages": 0, "bytes": 0, "closed": True, "error": True}
        assert len(served.server.get_clients()) == clients_before
        # The app's own page still connects and draws (the same browser, its own origin).
        assert page.evaluate("() => !!window.__viserSceneTree.getState()['/snake/joints']")
    finally:
        other.close()
        foreign.shutdown()
        foreign.server_close()


def test_a_hostile_file_name_cannot_cover_the_emergency_stop(page: Any, served: App) -> None:
    """An uploaded file's name with a fixed-position span: shown as text; e-stop still clicks."""
    hostile = (
        '<span style="position:fixed;left:0;top:0;width:100vw;height:100vh;'
        'z-index:2147483647;background:rgba(255,0,0,0.5)">covered.json'
    )
    page.get_by_role("tab", name="Files").click()
    page.locator("input[type=file]").first.set_input_files(
        files=[
            {
                "name": hostile,
                "mimeType": "application/json",
                "buffer": demo_scene_path().read_bytes(),
            }
        ]
    )
    deadline = time.monotonic() + 20.0
    while "covered" not in served.scene.name and time.monotonic() < deadline:
        time.sleep(0.1)
    assert served.wait_idle(60)
    page.wait_for_function(
        "() => document.body.innerText.includes('position:fixed')", timeout=TIMEOUT_MS
    )  # the name is on screen as text ...
    fixed = page.evaluate(
        "() => [...document.querySelectorAll('span')].filter("
        "s => getComputedStyle(s).position === 'fixed').length"
    )
    assert fixed == 0  # ... and no element of it is live markup
    device = served.device
    connect_simulated(served)
    page.get_by_role("tab", name="Device").click()
    page.get_by_role("button", name="EMERGENCY STOP", exact=True).click(
        timeout=TIMEOUT_MS
    )  # must be hittable
    deadline = time.monotonic() + 10.0
    state = ""
    while time.monotonic() < deadline:
        state = device.robot.controller.status().state
        if state in ("estopped", "estop_pending"):
            break
        time.sleep(0.05)
    assert state in ("estopped", "estop_pending"), state
    device.disconnect()
    device.mode.value = "off"


def settled_box(locator: Any, timeout: float = 30.0) -> dict[str, float] | None:
    """A locator's box once two looks 0.1 s apart agree: a notification slides in from
    the left, and a box read during its transition lies partly off the page."""
    deadline = time.monotonic() + timeout
    last = locator.bounding_box()
    while time.monotonic() < deadline:
        time.sleep(0.1)
        box = locator.bounding_box()
        if box is not None and box == last:
            return box
        last = box
    return last


def test_the_fixed_emergency_stop_is_at_hand_in_every_tab_and_stops_the_robot(
    page: Any, served: App
) -> None:
    """Issue 18: the Device tab's button scrolled out of view and hid in other tabs."""
    fixed = page.get_by_role("button", name="EMERGENCY STOP (fixed)", exact=True)
    fixed.wait_for(timeout=TIMEOUT_MS)
    size = page.viewport_size
    for tab in ("Motion", "Plots", "Problems", "Files", "Device"):
        page.get_by_role("tab", name=tab).click()
        page.mouse.move(size["width"] - 40, size["height"] / 2)  # over the panel: scroll it
        page.mouse.wheel(0, 5000)
        box = fixed.bounding_box()
        assert box is not None and box["width"] > 40, tab
        assert box["x"] >= 0 and box["x"] + box["width"] <= size["width"], tab
        assert box["y"] >= 0 and box["y"] + box["height"] <= size["height"], tab
        centre = (box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        on_top = page.evaluate("([x, y]) => document.elementFromPoint(x, y)?.id", list(centre))
        assert on_top == "scdm-estop", (tab, on_top)  # nothing covers it
    # It covers no notification either (they stack from the top left): a title stays legible.
    served.panels.notify("A notice title", "its body")
    notice = page.get_by_text("A notice title").first
    notice.wait_for(timeout=TIMEOUT_MS)
    shown, button = settled_box(notice), fixed.bounding_box()
    assert shown is not None and button is not None
    assert shown["x"] >= 0 and shown["y"] >= 0, shown  # on the page, not still sliding in
    apart = (
        shown["x"] + shown["width"] <= button["x"]
        or button["x"] + button["width"] <= shown["x"]
        or shown["y"] + shown["height"] <= button["y"]
        or button["y"] + button["height"] <= shown["y"]
    )
    assert apart, (shown, button)
    device = served.device
    connect_simulated(served)
    controller = device.robot.controller
    assert controller is not None
    try:
        page.get_by_role("tab", name="Plots").click()
        fixed.click(timeout=TIMEOUT_MS)
        assert wait_for(lambda: controller.status().state in ("estopped", "estop_pending"))
        pressed = [e.body for e in served.panels.log.entries if e.title == "EMERGENCY STOP"]
        assert pressed and pressed[-1].startswith("Pressed by browser ")
    finally:
        device.disconnect()


def test_screenshot_of_the_demo(browser: Any, page: Any, tmp_path: pathlib.Path) -> None:
    """The demo mid-way renders to a full picture (SCDM_UPDATE_SCREENSHOT=1 refreshes docs/)."""
    page.close()  # one page renders at a time: software rendering is slow
    refresh = os.environ.get("SCDM_UPDATE_SCREENSHOT") == "1"
    target = SCREENSHOT if refresh else tmp_path / "screenshot.png"
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    if not refresh:  # the README's picture is lit as the app is
        plainly_lit(server)
    app = App(server, Scene.load(demo_scene_path()))
    try:
        app.set_head(1200.0)
        app.select(7)
        app.panels.labels.value = True
        assert app.wait_idle(60)
        # The README's picture at the browser's own resolution; a check at half of it.
        dpr = None if refresh else 0.5
        pg = open_page(browser, app, viewport={"width": 1400, "height": 850}, dpr=dpr)
        pg.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
        time.sleep(7.0)  # software rendering fades the scene in slowly
        target.parent.mkdir(exist_ok=True)
        pg.screenshot(path=str(target), timeout=120_000)  # software rendering under load
        pg.close()
        assert target.stat().st_size > 50_000, target.stat().st_size
    finally:
        app.close()
        server.stop()
