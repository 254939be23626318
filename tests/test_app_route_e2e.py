"""Route to a goal in a real headless browser: preview, accept, undo.

The user puts the goal on the path's end, presses *Route to goal*, sees the
candidate drawn beside the path, accepts it (the path becomes the route) and
undoes it (the path is back). Every wait polls with a deadline, so a loaded
machine makes the test slower, not wrong.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from scdm import Scene, demo_scene_path
from scdm.route import assess
from scdm_app import App
from scdm_app._units import MM
from tests._helpers import client_array, open_page, serve, wait_for


@pytest.fixture(scope="module")
def served() -> Iterator[App]:
    with serve(Scene.load(demo_scene_path())) as app:
        yield app


def _shown_path(page: Any) -> np.ndarray:
    return client_array(page, "/path/points", "batched_positions") / MM


def _has_node(page: Any, name: str) -> bool:
    return bool(page.evaluate("(n) => !!window.__viserSceneTree.getState()[n]", name))


def test_route_to_the_goal_preview_accept_and_undo(browser: Any, served: App) -> None:
    page = open_page(browser, served, nodes=("/path/points", "/route/goal"))
    try:
        before = served.editor.path.copy()
        page.get_by_role("tab", name="Path").click(no_wait_after=True)
        page.get_by_role("button", name="Goal to path end").click(no_wait_after=True)
        assert wait_for(lambda: np.allclose(served.route_goal, before[-1]), 30.0)
        page.get_by_role("button", name="Route to goal").click(no_wait_after=True)
        # The candidate arrives and is drawn beside the path, which is unchanged.
        assert wait_for(lambda: _has_node(page, "/route/candidate/path"), 90.0)
        candidate = served.candidate
        assert candidate is not None and candidate.path is not None, candidate
        assert page.get_by_text("Route:", exact=False).first.is_visible()
        assert np.allclose(_shown_path(page), before, atol=0.05)
        page.get_by_role("button", name="Accept").click(no_wait_after=True)
        assert wait_for(lambda: np.array_equal(served.editor.path, candidate.path), 30.0)
        assert wait_for(
            lambda: (
                _shown_path(page).shape == candidate.path.shape
                and np.allclose(_shown_path(page), candidate.path, atol=0.05)
            ),
            60.0,
        )
        assert wait_for(lambda: not _has_node(page, "/route/candidate/path"), 30.0)
        assert assess(served.edited_scene(), margin=10.0).ok
        page.get_by_role("button", name="Undo").click(no_wait_after=True)
        assert wait_for(lambda: np.array_equal(served.editor.path, before), 30.0)
        assert wait_for(lambda: np.allclose(_shown_path(page), before, atol=0.05), 60.0)
    finally:
        page.close()
