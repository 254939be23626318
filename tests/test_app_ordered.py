"""A drag's phases reach the app in the order the browser sent them.

viser runs synchronous callbacks on a pool of 32 threads without waiting for
them, so a drag's start, updates and end could run out of order (an update
after its end moved the point once the drag was over: CI's hostile-pose test
saw a point move in an example whose pose was refused).
"""

from __future__ import annotations

import asyncio
import inspect
import random
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from scdm import Scene
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app._units import MM
from scdm_app.server import viser_compat as compat
from scdm_app.server.ordered import InOrder
from tests._helpers import serve
from tests.test_app_guard import client_ids, raw_clients


class _Handle:
    def __init__(self, x: float) -> None:
        self.name, self.position, self.wxyz = "/h", (x, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)


class _Event:
    def __init__(self, phase: str, x: float) -> None:
        self.phase, self.target, self.client_id, self.client = phase, _Handle(x), 3, None


def test_events_are_handled_one_at_a_time_in_the_order_they_came() -> None:
    seen: list[float] = []
    busy = threading.Lock()
    rng = random.Random(4)

    def handler(event) -> None:
        assert busy.acquire(blocking=False), "two events handled at once"
        try:
            time.sleep(rng.uniform(0.0, 0.003))  # a slow first event must not be overtaken
            seen.append(event.target.position[0])
        finally:
            busy.release()

    ordered = InOrder(handler, name="test-ordered")
    try:
        phases = ["start"] + ["update"] * 38 + ["end"]

        async def burst() -> None:  # as viser's event loop awaits each message's callback
            for i, phase in enumerate(phases):
                await ordered.submit(_Event(phase, float(i)))

        asyncio.run(burst())
        assert ordered.wait(30)
        assert seen == [float(i) for i in range(len(phases))]
    finally:
        ordered.close()


def test_the_pose_is_the_one_its_message_set_not_a_later_one() -> None:
    got: list[tuple[float, float, float]] = []
    ordered = InOrder(lambda e: got.append(e.target.position), name="test-ordered")
    try:
        event = _Event("update", 1.0)
        asyncio.run(ordered.submit(event))
        event.target.position = (9.0, 9.0, 9.0)  # the handle moves on before the thread runs
        assert ordered.wait(30)
        assert got == [(1.0, 0.0, 0.0)]
    finally:
        ordered.close()


@pytest.fixture(scope="module")
def app() -> Iterator[App]:
    with serve(Scene.load(app_scene_path())) as a:
        yield a


def test_the_app_gives_viser_awaited_callbacks_for_both_gizmos(app: App) -> None:
    for handle in (app.gizmo, app.tools.target):
        callbacks = list(handle._impl_aux.update_cb)
        assert callbacks and all(inspect.iscoroutinefunction(cb) for cb in callbacks)


def test_a_burst_of_drag_messages_moves_once_and_undo_takes_it_back(app: App) -> None:
    """Start, update and end sent at once over the socket path: one undo step, the point where
    the update put it, nothing moving after the drag's end, and undo restores the path."""
    before = set(app.server.get_clients())
    with raw_clients(app, 1):
        (sender,) = client_ids(app, before)
        for trial in range(20):
            path = app.editor.path.copy()
            index = app.editor.selected
            steps = len(app.editor._undo)
            target = (path[index] + np.array([3.0 + trial, -2.0, 1.5])) * MM
            name = app.gizmo.name
            for message in (
                compat.TransformControlsDragStartMessage(name),
                compat.TransformControlsUpdateMessage(name, (1.0, 0.0, 0.0, 0.0), tuple(target)),
                compat.TransformControlsDragEndMessage(name),
            ):
                compat.dispatch(app.server, sender, message)
            assert app.wait_frame(30)
            moved = app.editor.path.copy()
            assert not app.editor.in_gesture
            assert len(app.editor._undo) == steps + 1  # one drag, one undo step
            assert not np.array_equal(moved, path)
            time.sleep(0.05)
            np.testing.assert_array_equal(app.editor.path, moved)  # nothing arrives late
            app.undo()
            assert app.wait_frame(30)
            np.testing.assert_array_equal(app.editor.path, path)
