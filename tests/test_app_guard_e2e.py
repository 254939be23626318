"""The app's refusals in real Chromium: framing, plain-text names, a huge typed value.

Without /usr/bin/chromium these tests skip, unless ``SCDM_REQUIRE_BROWSER=1``.
Tabs are clicked with ``force=True``: Playwright's hit-target check waits on
the canvas behind the panel, which software rendering keeps busy.
"""

from __future__ import annotations

import functools
import http.server
import json
import pathlib
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from scdm import Scene, demo_scene_path
from scdm_app import App
from scdm_app.panels.control import LEGEND
from tests._helpers import TIMEOUT_MS, open_page, serve, wait_for

NAME = r"www.evil.example <b>bold</b> a_b \ c"
"""A file name: no ``/`` (a browser's File.name cannot hold one)."""
OBSTACLE = r"https://x.y www.evil.example <b>o</b> a_b \ m@evil.example"

LINKS_JS = "() => document.querySelectorAll('a[href]').length"
NUMBER_BOX_JS = """(text) => {
  const label = [...document.querySelectorAll('label')].find(l => l.textContent.includes(text));
  let row = label.parentElement;
  while (row && !row.querySelector('input.mantine-NumberInput-input')) row = row.parentElement;
  return row.querySelector('input.mantine-NumberInput-input').id;
}"""
"""The id of the number field beside the input labelled ``text``."""
SHOWN_JS = "() => document.body.innerText.replaceAll('\\u2060', '')"


@pytest.fixture(scope="module")
def served() -> Iterator[App]:
    with serve(Scene.load(demo_scene_path())) as app:
        yield app


def tab(page: Any, name: str) -> None:
    page.get_by_role("tab", name=name).click(force=True, timeout=TIMEOUT_MS)


FRAMING_PAGE = """<!doctype html><html><body>
<iframe id="app" src="http://127.0.0.1:APP_PORT/" style="opacity:0;width:900px;height:600px">
</iframe></body></html>"""


def test_a_page_on_another_port_cannot_frame_the_app(
    browser: Any, served: App, tmp_path: pathlib.Path
) -> None:
    (tmp_path / "index.html").write_text(
        FRAMING_PAGE.replace("APP_PORT", str(served.server.get_port()))
    )
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(tmp_path))
    foreign = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=foreign.serve_forever, daemon=True).start()
    clients = len(served.server.get_clients())
    page = browser.new_page()
    try:
        blocked: list[str] = []
        page.on("console", lambda m: blocked.append(m.text) if "frame" in m.text else None)
        page.goto(f"http://127.0.0.1:{foreign.server_address[1]}/index.html")
        page.wait_for_load_state("load", timeout=TIMEOUT_MS)
        time.sleep(3.0)  # time enough for a framed app to load its script and connect
        frames = [f for f in page.frames if f != page.main_frame]
        assert len(frames) == 1
        frame = frames[0]
        assert not frame.url.startswith("http://127.0.0.1"), frame.url  # an error page
        try:
            framed = frame.evaluate("() => !!window.__viserSceneTree")
        except Exception:  # an error page that cannot be scripted: no app either
            framed = False
        assert not framed
        assert len(served.server.get_clients()) == clients  # it never connected
        assert any("frame-ancestors" in t or "X-Frame-Options" in t for t in blocked), blocked
    finally:
        page.close()
        foreign.shutdown()
        foreign.server_close()


def test_names_are_plain_text_without_links_or_escape_residue(browser: Any, served: App) -> None:
    data = json.loads(demo_scene_path().read_text())
    for i, obstacle in enumerate(data["obstacles"]):
        obstacle["name"] = f"{OBSTACLE} {i}"
    page = open_page(browser, served)
    try:
        links = page.evaluate(LINKS_JS)
        tab(page, "Files")
        page.locator("input[type=file]").first.set_input_files(
            files=[
                {
                    "name": f"{NAME}.json",
                    "mimeType": "application/json",
                    "buffer": json.dumps(data).encode(),
                }
            ]
        )
        assert wait_for(lambda: served.scene.name == NAME, 30)
        assert served.wait_idle(60)
        page.wait_for_function(
            f"() => document.body.innerText.replaceAll('\\u2060', '').includes({json.dumps(NAME)})",
            timeout=TIMEOUT_MS,
        )  # the status line shows the scene's name as typed
        assert page.evaluate(LINKS_JS) == links
        tab(page, "Problems")
        page.wait_for_function(
            "() => document.body.innerText.replaceAll('\\u2060', '')"
            f".includes({json.dumps(OBSTACLE + ' ')})",
            timeout=TIMEOUT_MS,
        )
        assert page.evaluate(LINKS_JS) == links
        tab(page, "Log")
        page.wait_for_function(
            f"() => document.body.innerText.replaceAll('\\u2060', '').includes({json.dumps(NAME)})",
            timeout=TIMEOUT_MS,
        )
        assert page.evaluate(LINKS_JS) == links
        shown = page.evaluate(SHOWN_JS)
        for residue in ("&lt;", "&#", "\\_", "\\<", "&amp;"):
            assert residue not in shown
        bold = page.evaluate(
            "() => [...document.querySelectorAll('b')].filter("
            "b => b.textContent === 'bold' || b.textContent === 'o').length"
        )
        assert bold == 0
    finally:
        page.close()
        served.open_scene(Scene.load(demo_scene_path()))
        assert served.wait_idle(60)


def test_a_300_digit_number_typed_in_one_browser_leaves_the_other_connected(
    browser: Any, served: App
) -> None:
    first = open_page(browser, served)
    second = open_page(browser, served)
    try:
        # An int box the app does not write back (a slider's number field): viser cast the
        # browser's 1e300 to a 300-digit int, kept it and failed to send it to anyone.
        box = first.locator(f"[id='{first.evaluate(NUMBER_BOX_JS, 'Alpha (deg)')}']")
        alpha = served.panels.alpha.value
        served.panels.notices.clear()
        box.fill("9" * 300)
        box.press("Enter")
        refused = ("Alpha (deg): value refused", "Alpha (deg): 1e+300 is outside [-60, 60]")
        assert wait_for(
            lambda: any(
                t == refused[0] and b.startswith(refused[1]) for t, b in list(served.panels.notices)
            ),
            20,
        ), list(served.panels.notices)
        assert served.panels.alpha.value == alpha
        served.panels.legend.content = "**after the typed number**"  # nothing rewrites it
        second.wait_for_function(
            "() => document.body.innerText.includes('after the typed number')",
            timeout=TIMEOUT_MS,
        )  # the second browser still receives the shared state
        first.close()  # software rendering: two pages at a time on a 2-core machine
        third = open_page(browser, served)  # a browser that connects now loads the backlog
        third.close()
        assert second.get_by_text("Connected").first.is_visible()
    finally:
        served.panels.legend.content = LEGEND
        first.close()
        second.close()
