"""The compute thread: the latest request wins, and the background always sees the last frame.

Driven step by step with events, not by timing: each job blocks until the test lets it go.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from scdm_app.compute.worker import LatestWorker

WAIT = 30.0  # generous: a bound on a hang, never a measure of speed


def test_a_poke_during_a_finishing_background_job_runs_the_background_again() -> None:
    """The background finished its job just as a poke arrived (a new scene): after the
    frame, it must run again for what the frame drew (it once went to sleep instead)."""
    drawn: list[int] = []
    analysed: list[int] = []
    state = {"version": 0}
    in_background = threading.Event()
    release = threading.Event()

    def frame() -> None:
        drawn.append(state["version"])

    def background(should_stop: Callable[[], bool]) -> bool:
        version = drawn[-1] if drawn else -1
        if analysed and analysed[-1] == version:
            return False  # analysed already
        if version == 0:  # the first job: hold it until the poke has arrived
            in_background.set()
            assert release.wait(WAIT)
        analysed.append(version)
        return False  # done (it did not look at should_stop: it was finishing)

    worker = LatestWorker(frame=frame, background=background)
    try:
        worker.poke()
        assert in_background.wait(WAIT)
        state["version"] = 1
        worker.poke()  # arrives while the background job finishes
        release.set()
        assert worker.wait_idle(WAIT)
        assert drawn[-1] == 1
        assert analysed[-1] == 1, f"the background never ran for the last frame: {analysed}"
    finally:
        worker.stop()


def test_pokes_during_a_frame_collapse_into_one_frame_of_the_newest_state() -> None:
    drawn: list[int] = []
    state = {"version": 0}
    in_frame = threading.Event()
    release = threading.Event()

    def frame() -> None:
        if not drawn:
            in_frame.set()
            assert release.wait(WAIT)
        drawn.append(state["version"])

    worker = LatestWorker(frame=frame)
    try:
        worker.poke()
        assert in_frame.wait(WAIT)
        for version in range(1, 6):
            state["version"] = version
            worker.poke()
        release.set()
        assert worker.wait_idle(WAIT)
        assert len(drawn) == 2 and drawn[-1] == 5  # the running frame, then one for five pokes
    finally:
        worker.stop()
