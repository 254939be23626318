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
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from scdm import Scene
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.robot.live import DEAD_MAN
from tests._helpers import TIMEOUT_MS, connect_simulated, open_page, serve, wait_for


@pytest.fixture(scope="module")
def served() -> Iterator[App]:
    with serve(Scene.load(app_scene_path())) as app:
        yield app


@pytest.fixture(scope="module")
def page(browser: Any, served: App) -> Iterator[Any]:
    pg = open_page(browser, served, viewport={"width": 1000, "height": 760})
    yield pg
    pg.close()


def actual_head(page: Any) -> np.ndarray | None:
    """The last link centre of the measured snake as the browser holds it (mm), or None."""
    values = page.evaluate(
        "() => { const n = window.__viserSceneTree.getState()['/actual/links'];"
        " return n ? Array.from(n.message.props.batched_positions) : null; }"
    )
    if not values:
        return None
    return np.asarray(values, dtype=float).reshape(-1, 3)[-1] / MM


def test_live_forward_moves_the_measured_snake_then_stop_and_e_stop(page: Any, served: App) -> None:
    device = served.device
    connect_simulated(served)
    page.get_by_role("tab", name="Device").click()
    page.wait_for_function(
        "() => [...document.querySelectorAll('label')].some(l => l.innerText.trim() === 'Live')",
        timeout=TIMEOUT_MS,
    )
    label = page.locator("label").filter(has_text=re.compile(r"^\s*Live\s*$")).first
    page.locator(f"[id='{label.get_attribute('for')}']").click()
    assert wait_for(lambda: device.live_loop is not None), "Live turned on from the browser"
    loop = device.live_loop
    assert loop is not None and loop.owner is not None and loop.owner >= 0  # the browser holds it
    assert wait_for(lambda: actual_head(page) is not None), "the measured snake is drawn"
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

    assert wait_for(moved), "the measured snake moved in the browser"
    page.get_by_role("button", name="Stop motion").click()
    assert wait_for(lambda: (s := loop.view().sample) is not None and s.state != "moving")
    assert wait_for(lambda: "Live" in page.evaluate("() => document.body.innerText"))
    page.get_by_role("button", name="EMERGENCY STOP", exact=True).click(timeout=10_000)
    controller = device.robot.controller
    assert controller is not None
    assert wait_for(lambda: controller.status().state in ("estopped", "estop_pending"))
    assert wait_for(lambda: device.live_loop is None), "the e-stop ends Live"
    device.disconnect()
    device.mode.value = "off"


def test_jog_drives_while_on_and_stops_when_switched_off(page: Any, served: App) -> None:
    """Hold-to-jog (issue 18): the page's heartbeat keeps the robot going, not clicks."""
    device = served.device
    connect_simulated(served)
    try:
        page.get_by_role("tab", name="Device").click()
        (browser_id,) = list(served.server.get_clients())
        assert device.start_live(browser_id) is None
        loop = device.live_loop
        assert loop is not None
        label = page.locator("label").filter(has_text=re.compile(r"^\s*Jog forward\s*$")).first
        label.wait_for(timeout=TIMEOUT_MS)
        switch = page.locator(f"[id='{label.get_attribute('for')}']")
        switch.scroll_into_view_if_needed()
        switch.click()
        assert wait_for(lambda: device.jog.jogging(browser_id) == 1, 10)
        start = loop.head_length()
        # Farther than one command drives (the dead man's 0.5 s at the jog speed, with its
        # ramps): only the page's heartbeats renew it. A page starved of its timers (software
        # WebGL on a loaded machine) may stutter, and the dead man then brakes, as it must:
        # the head gets there later, never without heartbeats.
        # The head speed is at most v_max (MotionLimits.head_speed narrows it further).
        one_command = DEAD_MAN * float(device.live_speed.value) * served.scene.limits.v_max
        assert wait_for(lambda: loop.head_length() - start > 1.5 * one_command, 30.0), (
            start,
            loop.head_length(),
        )
        switch.click()  # off: it brakes to rest
        assert wait_for(lambda: device.jog.jogging(browser_id) == 0, 10)
        assert wait_for(lambda: (s := loop.view().sample) is not None and s.head_speed == 0.0)
        assert "dead man" not in loop.view().command  # a Stop, not the dead man's brake
    finally:
        device.disconnect()
        device.mode.value = "off"
