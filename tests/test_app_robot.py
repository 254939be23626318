"""The robot session: one owner of the connected robot's facts, with no viser (issue 18).

Real parts: a simulated controller and a Live loop on it, no server.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from scdm import Scene, demo_scene_path
from scdm.hardware import SimController
from scdm_app.robot.live import LiveLoop
from scdm_app.robot.session import RobotSession


@pytest.fixture()
def session() -> Iterator[RobotSession]:
    robot = RobotSession()
    yield robot
    with robot.lock:
        live, controller = robot.live, robot.controller
    if live is not None:
        live.finish()
        live.join(10.0)
    if controller is not None:
        controller.close()


def _connect(robot: RobotSession, holder: int | None) -> SimController:
    controller = SimController()
    controller.connect()
    with robot.lock:
        robot.controller, robot.holder_id = controller, holder
    return controller


def test_with_nothing_connected_every_browser_may_act(session: RobotSession) -> None:
    assert not session.connected and session.holder() is None
    for client in (None, 1, 2):
        assert session.control_refusal(client, "send") is None


def test_a_connected_robot_is_its_holders_and_watchers_are_refused(session: RobotSession) -> None:
    _connect(session, holder=1)
    assert session.holder() == 1
    assert session.control_refusal(1, "send") is None
    assert session.control_refusal(None, "send") is None  # the server's own request
    refusal = session.control_refusal(2, "edit the path")
    assert refusal == "Cannot edit the path: browser 1 controls the robot; you are watching."


def test_in_live_the_loops_owner_holds_control_and_nobody_else(session: RobotSession) -> None:
    controller = _connect(session, holder=1)
    live = LiveLoop(controller, Scene.load(demo_scene_path()), head_length=0.0, owner=2)
    with session.lock:
        session.live = live
    assert session.holder() == 2  # Live's owner, not the browser that connected
    assert session.control_refusal(2, "jog") is None
    assert "browser 2 controls" in (session.control_refusal(1, "jog") or "")
    assert live.release(2) is None
    assert session.holder() is None
    assert "nobody holds control" in (session.control_refusal(1, "jog") or "")


def test_a_pose_is_forgotten_with_its_robot_and_its_scene(session: RobotSession) -> None:
    controller = _connect(session, holder=1)
    with session.lock:
        session.head, session.where, session.commanded = 800.0, "Robot located at ...", True
    session.scene_changed()
    assert (session.head, session.where, session.commanded) == (0.0, "", False)
    assert session.relocate  # connected: find it on the new path
    with session.lock:
        session.controller, session.relocate = None, False
    controller.close()  # the fixture closes only the session's own: its thread must not leak
    session.scene_changed()
    assert not session.relocate  # nothing to locate


def test_in_live_a_new_scene_keeps_the_pose_the_loop_follows(session: RobotSession) -> None:
    controller = _connect(session, holder=1)
    live = LiveLoop(controller, Scene.load(demo_scene_path()), head_length=0.0, owner=1)
    with session.lock:
        session.live, session.head = live, 120.0
    session.scene_changed()
    assert session.head == 120.0 and not session.relocate


def test_the_log_keeps_the_newest_messages_in_order_with_their_times() -> None:
    from scdm_app.state.log import LOG_ENTRIES, MAX_BODY_CHARS, EventLog

    ticks = iter(range(10_000))
    drawn: list[int] = []
    log = EventLog(on_change=lambda entries: drawn.append(len(entries)), clock=lambda: next(ticks))
    for i in range(LOG_ENTRIES + 3):
        log.add(f"m{i}", "x" * (MAX_BODY_CHARS + 10), error=i % 2 == 1)
    entries = log.entries
    assert len(entries) == LOG_ENTRIES and entries[0].title == "m3"  # the oldest went
    assert [e.time for e in entries] == list(range(3, LOG_ENTRIES + 3))
    assert all(len(e.body) == MAX_BODY_CHARS for e in entries)
    assert [e.error for e in entries[-2:]] == [
        i % 2 == 1 for i in (LOG_ENTRIES + 1, LOG_ENTRIES + 2)
    ]
    assert drawn[-1] == LOG_ENTRIES  # every change was drawn
    log.reset()
    assert log.entries == () and drawn[-1] == 0
