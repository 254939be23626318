"""Live mode in a real headless browser (Debian's Chromium driven by Playwright).

The operator turns Live on, clicks Forward: the measured snake (drawn from
the simulated controller's telemetry, ``/actual/links`` in the client's
scene tree) moves with the robot; Stop motion brings it to rest and the
emergency stop latches. Skips without /usr/bin/chromium (fails under
``SCDM_REQUIRE_BROWSER=1``), as :mod:`test_app_e2e`.
"""

from __future__ import annotations

import re
import time
import types
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from test_app_e2e import ARGS, CHROMIUM, TIMEOUT_MS, _require_browser

from scdm import Scene
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app._origin import make_server
from scdm_app._scene_view import MM


@pytest.fixture(scope="module")
def served() -> Iterator[App]:
    server = make_server(host="127.0.0.1", port=0)
    app = App(server, Scene.load(app_scene_path()))
    assert app.wait_idle(60)
    yield app
    app.close()
    server.stop()


@pytest.fixture(scope="module")
def page(served: App) -> Iterator[Any]:
    sync_api = _require_browser()
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        pg = browser.new_page(viewport={"width": 1000, "height": 760})
        pg.goto(f"http://127.0.0.1:{served.server.get_port()}/?fixedDpr=0.5")
        pg.wait_for_function(
            "() => window.__viserSceneTree && window.__viserSceneTree.getState()['/snake/joints']",
            timeout=TIMEOUT_MS,
        )
        yield pg
        pg.close()
        browser.close()


def actual_head(page: Any) -> np.ndarray | None:
    """The last link centre of the measured snake as the browser holds it (mm), or None."""
    values = page.evaluate(
        "() => { const n = window.__viserSceneTree.getState()['/actual/links'];"
        " return n ? Array.from(n.message.props.batched_positions) : null; }"
    )
    if not values:
        return None
    return np.asarray(values, dtype=float).reshape(-1, 3)[-1] / MM


def wait_until(predicate, timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_live_forward_moves_the_measured_snake_then_stop_and_e_stop(page: Any, served: App) -> None:
    device = served.device
    device.mode.value = "simulated"
    for cb in list(device.connect._impl.update_cb):
        cb(types.SimpleNamespace(target=device.connect, client=None, client_id=None))
    assert device._controller is not None
    page.get_by_role("tab", name="Device").click()
    page.wait_for_function(
        "() => [...document.querySelectorAll('label')].some(l => l.innerText.trim() === 'Live')",
        timeout=TIMEOUT_MS,
    )
    label = page.locator("label").filter(has_text=re.compile(r"^\s*Live\s*$")).first
    page.locator(f"[id='{label.get_attribute('for')}']").click()
    assert wait_until(lambda: device.live_loop is not None), "Live turned on from the browser"
    loop = device.live_loop
    assert loop is not None and loop.owner is not None and loop.owner >= 0  # the browser holds it
    assert wait_until(lambda: actual_head(page) is not None), "the measured snake is drawn"
    before = actual_head(page)
    assert before is not None
    forward = page.get_by_role("button", name="Forward")
    for _ in range(8):  # each click drives for the dead man's 0.5 s: the operator keeps clicking
        forward.click()
        time.sleep(0.2)
    assert loop.head_length() > 20.0

    def moved() -> bool:
        now = actual_head(page)
        return now is not None and float(np.linalg.norm(now - before)) > 10.0

    assert wait_until(moved), "the measured snake moved in the browser"
    page.get_by_role("button", name="Stop motion").click()
    assert wait_until(lambda: (s := loop.view().sample) is not None and s.state != "moving")
    assert wait_until(lambda: "Live" in page.evaluate("() => document.body.innerText"))
    page.get_by_role("button", name="EMERGENCY STOP").click(timeout=10_000)
    controller = device._controller
    assert controller is not None
    assert wait_until(lambda: controller.status().state in ("estopped", "estop_pending"))
    assert wait_until(lambda: device.live_loop is None), "the e-stop ends Live"
    device.disconnect()
    device.mode.value = "off"
