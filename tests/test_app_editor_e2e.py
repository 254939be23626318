"""The path editor in a real headless browser: typed numbers and clicks on a fixed point.

Typing a number into "Position (mm)" moves the point once, when the typed
value commits, as one undo step; the head box takes the path's end mark and
puts the head exactly at the end; clicking path[0] selects nothing and tells
the browser that clicked (and no other) why. Every wait polls with a
deadline, so a loaded machine makes the tests slower, not wrong.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from scdm import Scene, demo_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.view.selection import NODE
from tests._helpers import (
    TIMEOUT_MS,
    client_array,
    open_page,
    point_on_screen,
    recorded_moves,
    serve,
    wait_for,
    wait_framed,
)

QUIET = 2.0
"""The commit quiet time here: longer than any pause a loaded machine puts between keys."""


@pytest.fixture(scope="module")
def served() -> Iterator[App]:
    with serve(Scene.load(demo_scene_path())) as app:
        app.panels.commits.quiet = QUIET
        yield app


def open_editor(browser: Any, app: App) -> Any:
    """A page once the browser holds the path's points and the selection highlight."""
    return open_page(browser, app, nodes=("/path/points", NODE))


@pytest.fixture(scope="module")
def page(browser: Any, served: App) -> Iterator[Any]:
    pg = open_editor(browser, served)
    yield pg
    pg.close()


def position_x(page: Any) -> Any:
    """The x box of "Position (mm)" (the label points at the first of the three)."""
    label = page.locator("label", has_text="Position (mm)")
    return page.locator(f"[id='{label.get_attribute('for')}']")


def marker_position(page: Any) -> list[float]:
    """Where the browser draws the selection highlight (NaN until it is drawn)."""
    return page.evaluate(
        "(name) => { const o = window.__viserMutable.nodeRefFromName[name];"
        " return o ? o.position.toArray() : [NaN, NaN, NaN]; }",
        NODE,
    )


def test_typing_a_position_applies_once_as_one_undo_step(page: Any, served: App) -> None:
    page.get_by_role("tab", name="Path").click(no_wait_after=True)
    served.select(4)
    assert served.wait_idle(60)
    before = served.editor.path.copy()
    x, y, z = (float(v) for v in before[4])
    box = position_x(page)
    assert wait_for(lambda: abs(float(box.input_value() or "nan") - x) < 0.01)
    undo_steps = len(served.editor._undo)
    moves = recorded_moves(served)
    quiet = served.panels.commits.quiet
    # A margin for a loaded machine: keys 120 ms apart can reach the server over a second
    # apart; what is tested is that the values of one burst commit once, as the last.
    served.panels.commits.quiet = 3.0
    try:
        box.click()
        page.keyboard.press("Control+A")
        page.keyboard.type("1050", delay=120)  # four values reach the server, one a key
        assert wait_for(lambda: bool(moves), 20.0), "the typed value commits"
        assert served.wait_idle(60)
        time.sleep(0.5)
        assert len(moves) == 1, [m[1][0] for m in moves]  # 1, 10, 105 never applied
        assert moves[0][0] == 4
        np.testing.assert_array_equal(moves[0][1], [1050.0, y, z])
        np.testing.assert_array_equal(served.editor.path[4], [1050.0, y, z])
        assert len(served.editor._undo) == undo_steps + 1  # one undo step
        assert wait_for(
            lambda: (
                abs(client_array(page, "/path/points", "batched_positions")[4, 0] / MM - 1050)
                < 0.05
            )
        )
        page.get_by_role("button", name="Undo").click(no_wait_after=True)  # takes it all back
        assert wait_for(lambda: np.array_equal(served.editor.path, before))
        assert served.wait_idle(60)
        assert wait_for(lambda: abs(float(box.input_value() or "nan") - x) < 0.01)
    finally:
        served.panels.commits.quiet = quiet
        del served.move_point


def test_clicking_path0_selects_nothing_and_tells_that_browser(
    browser: Any, page: Any, served: App
) -> None:
    served.set_head(1200.0)
    served.select(5)
    assert served.wait_idle(60)
    other = open_editor(browser, served)  # a second browser, which must not be told
    try:
        marker = served.editor.path[5] * MM
        assert wait_for(lambda: np.allclose(marker_position(page), marker, atol=1e-4)), (
            "the selected point is highlighted"
        )
        from playwright.sync_api import TimeoutError as PlaywrightTimeout

        told = page.get_by_text("path[0] is fixed").first
        # A click aimed while a late reframe moved the view misses (on a loaded machine it
        # may land on a neighbour, which selects that one): aim again, from path[5].
        for _ in range(5):
            wait_framed(page, served)  # both browsers framed: the click is aimed where 0 is
            page.mouse.click(*point_on_screen(page, 0))
            try:
                told.wait_for(timeout=20_000)
                break
            except PlaywrightTimeout:
                assert served.editor.selected != 0, "path[0] was selected"
                if served.editor.selected != 5:
                    served.select(5)
                    assert served.wait_idle(60)
        told.wait_for(timeout=TIMEOUT_MS)
        assert served.editor.selected == 5  # nothing was selected
        served.panels.notify("after the click", "to everyone")  # sent after the refusal
        other.get_by_text("after the click").first.wait_for(timeout=TIMEOUT_MS)
        assert other.get_by_text("path[0] is fixed").count() == 0
        assert served.editor.selected == 5
        assert served.wait_idle(60)
        np.testing.assert_allclose(marker_position(page), marker, atol=1e-4)  # still on 5
    finally:
        other.close()


def test_the_head_box_reaches_the_path_end_exactly(page: Any, served: App) -> None:
    served.set_head(100.0)
    assert served.wait_idle(60)
    page.get_by_role("tab", name="Motion").click(no_wait_after=True)
    label = page.locator("label", has_text="Head slide (mm)")
    box = page.locator(f"[id='{label.get_attribute('for')}'] ~ div input").first
    length = served.path_length()
    end_mark = float(served.panels.head.max)  # the slider's end, rounded up to 0.1 mm
    assert length <= end_mark < length + 0.1
    box.click()
    page.keyboard.press("Control+A")
    page.keyboard.type(f"{end_mark:.1f}", delay=120)  # e.g. 2399.6 on a 2399.506 mm path
    assert wait_for(lambda: served.frame is not None and served.frame.head == length, 20.0)
    assert served.editor.head == pytest.approx(end_mark)
    assert wait_for(lambda: abs(float(box.input_value() or "nan") - length) <= 0.05 + 1e-9)


def pick_scene(page: Any, name: str) -> None:
    """Choose ``name`` in the Files tab's scene picker (a Mantine select)."""
    page.get_by_role("tab", name="Files").click(no_wait_after=True)
    label = page.locator("label").filter(has_text=re.compile(r"^\s*Scene\s*$")).first
    page.locator(f"[id='{label.get_attribute('for')}']").click()
    page.get_by_role("option", name=name, exact=True).click()


def test_a_scene_does_not_replace_unsaved_edits_without_asking(page: Any, served: App) -> None:
    """Issue 18: an upload or a picked scene replaced the edited path without a word."""
    served.move_point(3, served.editor.path[3] + np.array([0.0, 0.0, 20.0]))
    assert served.wait_idle(60) and served.unsaved()
    before = served.scene
    pick_scene(page, "first_reach")
    page.get_by_text("has edits that were not saved").wait_for(timeout=TIMEOUT_MS)
    page.get_by_role("button", name="Keep editing").click()
    assert wait_for(lambda: served.panels.scene_picker.value == before.name)
    assert served.scene is before and served.unsaved()
    pick_scene(page, "first_reach")
    page.get_by_role("button", name="Replace the edited scene").click()
    assert wait_for(lambda: served.scene.name == "first_reach", 30)
    assert served.wait_idle(60) and not served.unsaved()
    served.move_point(2, served.editor.path[2] + np.array([0.0, 0.0, 20.0]))
    served.scene_json()  # a Save: nothing is lost any more, so nothing is asked
    pick_scene(page, before.name)
    assert wait_for(lambda: served.scene.name == before.name, 30)
    assert page.get_by_text("has edits that were not saved").count() == 0
