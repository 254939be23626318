"""The robot's pose belongs to its connection (a real viser server, no browser).

Where the robot is (the head length Sends and Live start from) is learnt from
the connected controller: a run's end, or its measured pose located on the
path. It is forgotten when the controller is disconnected, when another
controller is connected and when another scene is opened (the robot is then
located on the new path), so no verdict or Send starts from a robot that is
not there. The controller runs on its virtual clock: a run ends as fast as
the machine computes it.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from scdm import ScdmError, Scene, demo_scene_path
from scdm.hardware import SimController
from scdm.hardware.locate import locate_head
from scdm.scene import app_scene_path
from scdm_app import App
from scdm_app.compute.verdict import SendRequest, judge
from tests._helpers import SharedApp, shared_app, wait_for

RUN_TO = 800.0


class Click:
    client = None
    client_id = None


@pytest.fixture(scope="module")
def shared() -> Iterator[SharedApp]:
    """One app for the module's tests (reset before each: :class:`SharedApp`)."""
    with shared_app(Scene.load(app_scene_path())) as s:
        device = s.app.device
        device._make_controller = lambda: SimController(  # type: ignore[method-assign]
            realtime=False, approach_check=device._approach_check
        )
        yield s


@pytest.fixture()
def app(shared: SharedApp) -> App:
    return shared.fresh()


def connect(app: App) -> SimController:
    app.device.mode.value = "simulated"
    app.device._toggle_connect(None)
    controller = app.device.robot.controller
    assert isinstance(controller, SimController)
    return controller


def run_to(app: App, head: float) -> None:
    """Send the plan up to ``head`` and wait until the robot is there."""
    app.device.range.value = "to the Send target"
    app.device.send_target.value = head
    app.device._send(Click())
    assert wait_for(lambda: abs(app.device.robot.head - head) < 1e-6, 60)


def assert_verdict_from(app: App, start: float, state: str | None) -> None:
    """The verdict beside Send answers a send from ``start`` to the chosen end."""
    app.device.range.value = "whole path"
    assert app.wait_idle(60)
    expected = judge(SendRequest(app.edited_scene(), start, None, state, False))
    assert wait_for(lambda: app.device.verdict_now == expected, 30)


def test_a_disconnect_forgets_where_the_robot_was(app: App) -> None:
    connect(app)
    run_to(app, RUN_TO)
    app.device.disconnect()
    assert app.device.robot.head == 0.0
    assert_verdict_from(app, 0.0, None)  # nothing connected: no send "from 800 mm"
    assert app.open_bundled("ccdhrm_demo")
    assert_verdict_from(app, 0.0, None)
    assert f"{RUN_TO:.1f}" not in app.device.verdict.content


def test_another_controller_starts_from_its_own_pose(app: App) -> None:
    connect(app)
    run_to(app, RUN_TO)
    app.device.disconnect()
    app.device.mode.value = "off"  # the operator switches controller
    app.device._mode_changed(None)
    fresh = connect(app)  # a new simulator: no pose yet, so not the last robot's 800 mm
    assert fresh.measured_positions() is None
    assert app.device.robot.head == 0.0
    assert "no measured pose yet" in app.device.robot.where
    assert_verdict_from(app, 0.0, "idle")


def test_another_scene_locates_the_connected_robot_on_its_path(app: App) -> None:
    controller = connect(app)
    run_to(app, RUN_TO)
    assert app.open_bundled("ccdhrm_demo")
    assert wait_for(lambda: not app.device.robot.relocate and app.device.robot.where != "", 30)
    positions = controller.measured_positions()
    assert positions is not None
    scene = Scene.load(demo_scene_path())
    try:
        expected = locate_head(scene, positions).head_length
    except ScdmError:
        expected = 0.0  # the pose fits no head length of this path: not the old 800 mm
    assert app.device.robot.head == pytest.approx(expected, abs=1e-9)
    state = controller.status().state
    assert_verdict_from(app, app.device.robot.head, state)


def status_text(app: App) -> str:
    return str(app.device.info.content)


def test_the_status_says_where_the_last_run_left_the_robot(app: App) -> None:
    """Not the pose found on connecting, which a run makes history (issue 18, defect 6)."""
    connect(app)
    assert wait_for(
        lambda: "no measured pose yet" in status_text(app) or "located" in status_text(app)
    )
    run_to(app, RUN_TO)
    expected = f"Robot at head {RUN_TO:.1f} mm, as the last run or Live left it."
    assert wait_for(lambda: expected in status_text(app), 10)
    text = status_text(app)
    assert "no measured pose yet" not in text and "located at head 0.0" not in text
    app.device.disconnect()
    connect(app)  # a new connection: located again, the old run's words gone
    assert wait_for(lambda: "State:" in status_text(app), 10)
    assert "as the last run" not in status_text(app)


def test_a_live_end_is_cleared_by_reset_and_by_a_new_connection(app: App) -> None:
    controller = connect(app)
    device = app.device
    assert device.start_live(-1) is None
    device._estop(Click())
    assert wait_for(lambda: device.live_loop is None, 10)
    assert wait_for(lambda: "Live ended: e-stop" in str(device.live_info.content), 10)
    device._reset(Click())
    assert controller.status().state == "idle"
    assert "Live is off." in str(device.live_info.content)
    assert device.start_live(-1) is None
    device._estop(Click())
    assert wait_for(lambda: "Live ended: e-stop" in str(device.live_info.content), 10)
    device.disconnect()
    assert "Live is off." in str(device.live_info.content)


def test_a_link_that_is_down_is_not_offered_a_reset() -> None:
    scene = Scene.load(app_scene_path())
    down = judge(SendRequest(scene, 0.0, None, "fault", False, "link is down: link closed"))
    assert not down.executable and "Reset cannot bring it back" in down.text
    assert "disconnect" in down.text
    other = judge(SendRequest(scene, 0.0, None, "fault", False, "device fault: stall"))
    assert other.text == "The controller is fault: reset it first."
