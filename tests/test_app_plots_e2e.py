"""The Plots tab in a real headless browser (Debian's Chromium driven by Playwright).

The time cursor must move when the head slider moves in the browser, be drawn
where the motion is at the head, and the legend must show numbers (the plotted
values at the cursor), not uPlot's hover-only "--". Seeking with the Time (s)
slider must move the head, and the cursor updates must not rebuild the charts
(which would drop a user's zoom). Charts are read through viser's own e2e
testpoint ``window.__viserTestpoints.uplots`` (uuid -> ``{chart, createCount}``).
"""

from __future__ import annotations

import re
import time
from typing import Any

import numpy as np
import pytest

from scdm_app import App
from tests import test_app_e2e as e2e
from tests._helpers import TIMEOUT_MS, wait_for

# The served demo app and its page are test_app_e2e's fixtures (the browser is conftest's).
served = e2e.served
page = e2e.page
NUMBER = re.compile(r"-?\d+(?:\.\d+)?$")

CHART = """(uuid) => {
  const tp = window.__viserTestpoints && window.__viserTestpoints.uplots;
  const entry = tp && tp[uuid];
  if (!entry) return null;
  const u = entry.chart;
  const cursor = u.axes[2];
  return {
    created: entry.createCount,
    width: u.width,
    cursor: cursor && cursor.show && cursor._splits ? cursor._splits[0] : null,
    labels: Array.from(u.root.querySelectorAll('.u-legend .u-label')).map(e => e.textContent),
    values: Array.from(u.root.querySelectorAll('.u-legend .u-value')).map(e => e.textContent),
  };
}"""


def chart_uuids(app: App) -> list[str]:
    p = app.panels.plots
    return [h._impl.uuid for h in (p.speed_plot, p.angle_plot, p.head_plot)]  # type: ignore[attr-defined]


def read_charts(page: Any, app: App) -> list[dict[str, Any] | None]:
    return [page.evaluate(CHART, uuid) for uuid in chart_uuids(app)]


def wait_cursor(page: Any, app: App, t: float, timeout: float = 20.0) -> list[dict[str, Any]]:
    """Wait until every chart in the browser draws its cursor at ``t`` (s); returns them."""
    deadline = time.monotonic() + timeout
    while True:
        charts = read_charts(page, app)
        if all(c is not None and c["cursor"] is not None for c in charts) and all(
            abs(c["cursor"] - t) < 1e-6  # type: ignore[index]
            for c in charts
        ):
            return charts  # type: ignore[return-value]
        if time.monotonic() > deadline:
            raise AssertionError(f"cursor not at {t} s in the browser: {charts}")
        time.sleep(0.1)


def click_slider(page: Any, label_text: str, fraction: float) -> None:
    label = page.locator("label", has_text=label_text)
    track = page.locator(f"[id='{label.get_attribute('for')}']")
    track.scroll_into_view_if_needed()
    box = track.bounding_box()
    assert box is not None
    page.mouse.click(box["x"] + box["width"] * fraction, box["y"] + box["height"] / 2)


def wait_head(app: App, away_from: float, timeout: float = 10.0) -> float:
    deadline = time.monotonic() + timeout
    while abs(app.editor.head - away_from) < 1.0 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert app.wait_frame()
    return app.editor.head


def test_the_cursor_follows_the_head_slider_and_the_legend_shows_numbers(
    page: Any, served: App
) -> None:
    assert served.wait_idle(90)
    motion = served.panels.plots.motion
    assert motion is not None
    before = served.editor.head
    page.get_by_role("tab", name="Motion").click()
    click_slider(page, "Head slide (mm)", 0.3)
    head = wait_head(served, before)
    assert head != pytest.approx(before, abs=1.0), "the browser's click moved the head"
    page.get_by_role("tab", name="Plots").click()
    t = motion.time_at(served.frame.head)  # type: ignore[union-attr]
    charts = wait_cursor(page, served, t)
    for chart, handle in zip(
        charts,
        (
            served.panels.plots.speed_plot,
            served.panels.plots.angle_plot,
            served.panels.plots.head_plot,
        ),
        strict=True,
    ):
        assert chart["width"] > 50, "the chart is drawn"
        assert chart["labels"], chart
        assert all(NUMBER.search(label) for label in chart["labels"]), chart["labels"]
        assert "--" not in "".join(chart["labels"] + chart["values"]), chart
        data = handle.data
        want = [float(np.interp(t, data[0], column)) for column in data[1:]]
        shown = [float(m.group(0)) for m in map(NUMBER.search, chart["labels"]) if m]
        assert shown == pytest.approx(want, abs=0.051)


def test_seeking_on_the_time_slider_moves_the_head_without_rebuilding_the_charts(
    page: Any, served: App
) -> None:
    page.get_by_role("tab", name="Plots").click()
    motion = served.panels.plots.motion
    assert motion is not None
    deadline = time.monotonic() + TIMEOUT_MS / 1000
    while any(c is None for c in read_charts(page, served)) and time.monotonic() < deadline:
        time.sleep(0.1)
    created = [c["created"] for c in read_charts(page, served)]  # type: ignore[index]
    before = served.editor.head
    click_slider(page, "Time (s)", 0.8)
    head = wait_head(served, before)
    deadline = time.monotonic() + 10.0
    while served.panels.plots.cursor_time is None and time.monotonic() < deadline:
        time.sleep(0.05)
    sought = served.panels.plots.time.value
    assert sought == pytest.approx(0.8 * motion.duration, rel=0.1)
    assert head == pytest.approx(motion.head_at(sought), abs=1e-6)
    charts = wait_cursor(page, served, served.panels.plots.cursor_time)  # type: ignore[arg-type]
    assert served.panels.plots.cursor_time == pytest.approx(sought, abs=1e-9)
    # Applied in place: the charts were not torn down and made again.
    assert [c["created"] for c in charts] == created


def test_clicking_on_a_plot_seeks_there(page: Any, served: App) -> None:
    page.get_by_role("tab", name="Plots").click()
    motion = served.panels.plots.motion
    assert motion is not None
    uuid = served.panels.plots.speed_plot._impl.uuid  # type: ignore[attr-defined]
    deadline = time.monotonic() + TIMEOUT_MS / 1000
    while page.evaluate(CHART, uuid) is None and time.monotonic() < deadline:
        time.sleep(0.1)
    page.locator(".u-over").first.scroll_into_view_if_needed()
    # The screen point of t = 30 % of the motion on the first chart, from uPlot's own scale.
    x, y = page.evaluate(
        """([uuid, t]) => {
          const u = window.__viserTestpoints.uplots[uuid].chart;
          const r = u.over.getBoundingClientRect();
          return [r.left + u.valToPos(t, "x"), r.top + r.height / 2];
        }""",
        [uuid, 0.3 * motion.duration],
    )
    before = served.editor.head
    deadline = time.monotonic() + 10.0
    while abs(served.editor.head - before) < 1.0 and time.monotonic() < deadline:
        page.mouse.click(x, y)  # again if the script had not bound the chart yet
        time.sleep(0.3)
    assert served.wait_frame()
    t = served.panels.plots.cursor_time
    assert t == pytest.approx(0.3 * motion.duration, rel=0.03), "seeked where clicked"
    assert served.editor.head == pytest.approx(motion.head_at(t), abs=1e-6)
    wait_cursor(page, served, t)  # type: ignore[arg-type]
    # The clicking browser's own Time (s) box shows the time it chose (it kept the old one).
    label = page.locator("label", has_text="Time (s)")
    box = page.locator(f"[id='{label.get_attribute('for')}'] ~ div input").first
    assert wait_for(lambda: abs(float(box.input_value() or "nan") - t) <= 0.006, 10.0)
    # A drag on the plot zooms (uPlot's own) and does not seek.
    head = served.editor.head
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 60, y, steps=5)
    page.mouse.up()
    time.sleep(0.5)
    assert served.wait_frame() and served.editor.head == head
