"""The verdict beside Send, the reconnect status and the problem rows in a real browser.

Debian's Chromium driven by Playwright on the authors' demo (whose send is
refused for joint angles): the verdict beside Send names the blocking
problem and its place, and its button moves the head slider there; a
reconnect shows the new connection's state; choosing a row of the Problems
tab moves the head slider there and highlights the obstacle. Skips without
/usr/bin/chromium (fails under ``SCDM_REQUIRE_BROWSER=1``), as
:mod:`test_app_e2e`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from scdm import Scene, demo_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.view.tools import SELECTION_LINKS
from tests._helpers import TIMEOUT_MS, open_page, serve, wait_for


@pytest.fixture(scope="module")
def served() -> Iterator[App]:
    with serve(Scene.load(demo_scene_path())) as app:
        assert app.device.wait_verdict()
        yield app


@pytest.fixture(scope="module")
def page(browser: Any, served: App) -> Iterator[Any]:
    pg = open_page(browser, served, viewport={"width": 1000, "height": 900})
    yield pg
    pg.close()


def head_slider_value(page: Any) -> float:
    """The head slider's value as the browser shows it (its number box)."""
    page.get_by_role("tab", name="Motion").click()
    label = page.locator("label", has_text="Head slide (mm)")
    box = page.locator(f"[id='{label.get_attribute('for')}']")
    root = box.locator("xpath=ancestor::*[.//input][1]")
    return float(root.locator("input").last.input_value())


def test_the_verdict_beside_send_names_the_blocking_problem(page: Any, served: App) -> None:
    page.get_by_role("tab", name="Device").click()
    verdict = page.get_by_text("joint angle 31.1 deg over 30.0 deg")
    verdict.wait_for(timeout=TIMEOUT_MS)
    text = verdict.inner_text()
    assert "Blocked: joint 11 beta" in text and "near control point 1" in text
    send = page.get_by_role("button", name="Send trajectory").bounding_box()
    shown = verdict.bounding_box()
    assert send is not None and shown is not None
    assert 0.0 <= shown["y"] - (send["y"] + send["height"]) < 80.0, "right below Send"
    expected = served.device.verdict_now
    assert expected is not None and expected.head is not None
    page.get_by_role("button", name="Go to the problem").click()
    assert wait_for(lambda: abs(served.editor.head - expected.head) < 1e-6)
    assert served.editor.selected == expected.point
    assert wait_for(lambda: abs(head_slider_value(page) - expected.head) < 1.0)
    page.wait_for_function(
        "() => !!window.__viserSceneTree.getState()['/highlight/point']", timeout=TIMEOUT_MS
    )
    # The view moved to the problem (it stayed where it was): it looks at the point's
    # neighbourhood and is no farther than the framing of a few links needs.
    (client,) = served.server.get_clients().values()
    point = served.editor.path[expected.point] * MM
    link = served.scene.robot.link_length * MM

    def framed() -> bool:
        look_at = np.asarray(client.camera.look_at, dtype=float)
        position = np.asarray(client.camera.position, dtype=float)
        near = np.linalg.norm(look_at - point) < (SELECTION_LINKS + 1) * link
        return bool(near and np.linalg.norm(position - look_at) < 12 * SELECTION_LINKS * link)

    assert wait_for(framed), (client.camera.look_at, point)


def test_a_reconnect_shows_the_state_of_the_new_connection(page: Any, served: App) -> None:
    device = served.device
    device.mode.value = "simulated"
    page.get_by_role("tab", name="Device").click()
    try:
        for _ in range(2):
            page.get_by_role("button", name="Connect", exact=True).click()
            page.get_by_text("State: idle").wait_for(timeout=TIMEOUT_MS)
            assert page.get_by_role("button", name="Disconnect", exact=True).is_visible()
            assert page.get_by_text("Disconnected.").count() == 0
            page.get_by_role("button", name="Disconnect", exact=True).click()
            page.get_by_text("Disconnected.").wait_for(timeout=TIMEOUT_MS)
            page.get_by_role("button", name="Connect", exact=True).wait_for(timeout=TIMEOUT_MS)
            assert page.get_by_text("State: idle").count() == 0
    finally:
        device.disconnect()
        device.mode.value = "off"


def test_choosing_a_problems_row_moves_the_head_slider_there(page: Any, served: App) -> None:
    listed = served.panels.problem_list
    row = next(r for r in listed.rows if r.obstacle is not None and r.head > 500.0)
    page.get_by_role("tab", name="Problems").click()
    label = page.locator("label", has_text="Go to problem")
    page.locator(f"[id='{label.get_attribute('for')}']").click()  # a Mantine select
    page.get_by_role("option", name=row.label, exact=True).click()
    assert wait_for(lambda: abs(served.editor.head - row.head) < 1e-6)
    assert served.editor.selected == row.point
    assert wait_for(lambda: abs(head_slider_value(page) - row.head) < 1.0)
    page.wait_for_function(
        "() => !!window.__viserSceneTree.getState()['/highlight/obstacle']", timeout=TIMEOUT_MS
    )
    # The Problems table names the obstacle of the row.
    page.get_by_role("tab", name="Problems").click()
    ob = served.scene.obstacles[row.obstacle]  # type: ignore[index]
    assert ob.name == f"obstacle[{row.obstacle}]"  # the demo's obstacles have no own names
    assert page.get_by_role("cell", name=ob.name, exact=True).count() == 1
