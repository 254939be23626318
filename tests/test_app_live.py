"""Live mode on a real viser server with the simulated controller on a stepped clock.

The app is driven through the controller panel's requests, the way its GUI
callbacks drive it; the commanded samples the Live loop streamed are checked
by finite differences against v_max and a_max. The controller's periods run
on a :class:`~scdm.hardware.SteppedClock` the test moves, so a test that
repeats a command every 0.125 s, or waits out the dead man's 0.5 s, gets
exactly those periods of robot time on any machine, loaded or not, and in a
fraction of the wall time.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scdm import Scene, SlidingControlPoints, check_body
from scdm.hardware import SimController, SteppedClock
from scdm.motion import Speed, Stop, Target
from scdm.scene import app_scene_path
from scdm.scene.obstacles import Sphere
from scdm_app import App
from scdm_app.robot.live import DEAD_MAN, LiveLoop
from tests._helpers import loop_of, run_until, simulated_live, wait_for

OWNER, WATCHER = 11, 22
SCENE = Scene.load(app_scene_path())
RTOL = 1e-6


@pytest.fixture()
def scene() -> Scene:
    return Scene.load(app_scene_path())


@pytest.fixture()
def clock() -> SteppedClock:
    return SteppedClock()


@pytest.fixture()
def live_app(scene: Scene, clock: SteppedClock) -> Iterator[App]:
    with stepped_live(scene, clock) as app:
        yield app


@contextlib.contextmanager
def stepped_live(scene: Scene, clock: SteppedClock) -> Iterator[App]:
    """Live on, paced by ``clock``, once the loop waits for its first period (the follower
    is built on the loop's thread first, in wall time)."""
    with simulated_live(scene, OWNER, clock=clock) as app:
        try:
            assert wait_for(lambda: clock.waiting() > 0, 60.0)
            yield app
        finally:
            clock.close()  # every wait returns: the loop brakes to rest and ends


def started(loop: LiveLoop, clock: SteppedClock) -> bool:
    """Run the first periods (the approach included) until the loop has streamed a sample."""
    return run_until(clock, lambda: loop.view().sample is not None)


def samples_since(loop: LiveLoop, t0: float) -> list:
    return [s for s in list(loop.samples) if s.t >= t0]


def assert_within_limits(samples: list, scene: Scene) -> None:
    """Joint speed and acceleration by finite differences over consecutive samples."""
    assert len(samples) >= 3
    period, lim = scene.limits.period, scene.limits
    joints = np.stack([s.joints for s in samples])
    t = np.array([s.t for s in samples])
    np.testing.assert_allclose(np.diff(t), period, atol=1e-9)  # no sample was skipped
    v = np.linalg.norm(np.diff(joints, axis=0), axis=-1) / period
    a = np.linalg.norm(np.diff(joints, 2, axis=0), axis=-1) / period**2
    assert v.max() <= lim.v_max * (1 + RTOL) + 1e-9
    assert a.max() <= lim.a_max * (1 + RTOL) + 1e-6


def test_speed_moves_the_head_and_stop_brings_it_to_rest(
    live_app: App, scene: Scene, clock: SteppedClock
) -> None:
    loop = loop_of(live_app)
    assert started(loop, clock)
    start = loop.head_length()
    assert start == 0.0  # a fresh connection: the robot is at the start of the path
    t0 = loop.view().sample.t
    for _ in range(8):  # the operator repeats the command faster than the dead man
        assert live_app.device.live_command(Speed(1.0), OWNER) is None
        clock.advance(DEAD_MAN / 4)
    moved = loop.head_length()
    assert moved > start + 20.0
    assert loop.view().sample.state == "moving"  # the dead man never fired
    view = loop.view()
    assert view.telemetry is not None and np.isfinite(view.telemetry.tracking_error)
    assert live_app.device.live_command(Stop(), OWNER) is None
    assert run_until(clock, lambda: loop.view().sample.state != "moving")
    rest = loop.head_length()
    clock.advance(0.2)
    assert loop.head_length() == rest  # at rest it stays
    assert_within_limits(samples_since(loop, t0), scene)
    assert wait_for(lambda: "Live" in live_app.device.live_info.content)
    # the status says what the control periods cost and how many overran
    assert wait_for(lambda: " overruns" in live_app.device.live_info.content)
    assert "periods: " in live_app.device.live_info.content
    # the measured snake is drawn from the stream's telemetry
    assert wait_for(lambda: "actual" in live_app.view.nodes)


def test_a_held_target_is_reached_from_where_the_robot_is(
    live_app: App, scene: Scene, clock: SteppedClock
) -> None:
    loop = loop_of(live_app)
    assert live_app.device.live_target(40.0, OWNER) is None
    assert run_until(clock, lambda: loop.view().sample is not None and loop.head_length() == 40)
    live_app.device.stop_live(OWNER)
    assert run_until(clock, lambda: not loop.running)
    assert loop.join(10.0)
    assert wait_for(lambda: live_app.device.live_loop is None)
    # Live on again: it starts at 40 mm, not by a return to L_H = 0
    assert live_app.device.start_live(OWNER) is None
    again = loop_of(live_app)
    assert wait_for(lambda: clock.waiting() > 0, 60.0)
    assert started(again, clock)
    assert again.view().sample.head_length == pytest.approx(40.0)
    assert min(s.head_length for s in again.samples) == pytest.approx(40.0)


def test_a_target_beyond_an_obstacle_stops_before_it_with_the_body_clear() -> None:
    """Live keeps the head in the obstacle-free span: a target past a ball rests short of it."""
    base = Scene.load(app_scene_path())
    ball = Sphere(base.path[2], 40.0, name="ahead")
    scene = dataclasses.replace(base, obstacles=(*base.obstacles, ball))
    clock = SteppedClock()
    with stepped_live(scene, clock) as app:
        loop = loop_of(app)
        assert wait_for(lambda: loop.view().span is not None, 30.0)
        low, high = loop.view().span  # type: ignore[misc]
        assert low == 0.0 and high < SlidingControlPoints.from_scene(scene).path_length
        assert app.device.live_target(2400.0, OWNER) is None
        reached = lambda: loop.view().sample is not None and loop.head_length() == high  # noqa: E731
        assert run_until(clock, reached, limit=120.0)
        joints = np.stack([s.joints for s in loop.samples])
        clearance = check_body(joints, scene.obstacles, diameter=scene.robot.link_diameter)
        assert clearance.min_clearance > 0.0, "the body never met the ball"
        assert wait_for(lambda: "keeps to 0.0 - " in app.device.live_info.content)


def test_a_disconnect_while_moving_brakes_within_a_max(
    live_app: App, scene: Scene, clock: SteppedClock
) -> None:
    loop = loop_of(live_app)
    assert started(loop, clock)
    t0 = loop.view().sample.t
    for _ in range(6):
        live_app.device.live_command(Speed(1.0), OWNER)
        clock.advance(0.1)
    assert loop.view().sample.state == "moving"
    loop.client_gone(OWNER)  # what the server's disconnect hook calls
    gone = loop.view().sample.t
    assert loop.owner is None
    assert run_until(clock, lambda: loop.view().sample.state != "moving")
    samples = samples_since(loop, t0)
    assert_within_limits(samples, scene)
    braking = [s for s in samples if s.t > gone]
    speeds = np.abs([s.head_speed for s in braking])
    assert speeds[-1] == 0.0 and np.all(np.diff(speeds) <= 1e-9)  # it only slows down
    # nobody holds control now: commands are refused until someone takes it
    assert "take control" in live_app.device.live_command(Speed(1.0), OWNER)
    assert braked(live_app) == [f"Live braked to rest: browser {OWNER}, which held control, "
                                "disconnected."]  # fmt: skip


def test_the_dead_man_stops_an_unrepeated_speed_command(
    live_app: App, scene: Scene, clock: SteppedClock
) -> None:
    loop = loop_of(live_app)
    assert started(loop, clock)
    assert live_app.device.live_command(Speed(1.0), OWNER) is None
    sent = clock.now()
    assert run_until(clock, lambda: "dead man" in loop.view().command, limit=2.0)
    # It brakes in the first period of its own time past DEAD_MAN, not a period later.
    assert DEAD_MAN <= clock.now() - sent <= DEAD_MAN + scene.limits.period + 1e-9
    assert run_until(clock, lambda: loop.view().sample.state != "moving")
    assert_within_limits(list(loop.samples), scene)
    assert wait_for(lambda: braked(live_app), 5.0)
    assert braked(live_app) == [f"Live braked to rest: no command from browser {OWNER} for 0.5 s."]


def braked(app: App) -> list[str]:
    """What the Log holds of the dead man's brakes."""
    return [e.body for e in app.panels.log.entries if e.title == "Dead man"]


def test_a_second_browser_watches_until_control_is_released(
    live_app: App, clock: SteppedClock
) -> None:
    loop = loop_of(live_app)
    device = live_app.device
    refusal = device.live_command(Speed(1.0), WATCHER)
    assert refusal is not None and f"browser {OWNER} holds control" in refusal
    assert device.take_control(WATCHER) is not None
    assert device.stop_live(WATCHER) is not None  # a watcher cannot turn Live off either
    clock.advance(0.3)
    assert loop.head_length() == 0.0  # the refused command moved nothing
    assert loop.release(OWNER) is None
    assert device.take_control(WATCHER) is None
    assert device.live_command(Target(10.0), WATCHER) is None
    assert device.live_command(Stop(), OWNER) is not None
    assert run_until(clock, lambda: loop.head_length() == 10.0)


def test_e_stop_ends_live_and_latches(live_app: App, clock: SteppedClock) -> None:
    loop = loop_of(live_app)
    live_app.device.live_command(Speed(1.0), OWNER)
    clock.advance(0.2)
    live_app.device._estop(None)
    assert run_until(clock, lambda: not loop.running, limit=1.0)  # its next period ends it
    assert loop.join(5.0)
    assert wait_for(lambda: live_app.device.live_loop is None)
    controller = live_app.device.robot.controller
    assert controller is not None
    assert controller.status().state.startswith("estop")
    assert live_app.device.start_live(OWNER) is not None  # latched: reset first
    assert wait_for(lambda: not live_app.device.live.value)


def test_step_move_while_moving_extends_the_path_without_a_stop(
    live_app: App, scene: Scene, clock: SteppedClock
) -> None:
    loop = loop_of(live_app)
    end = scene.with_path(live_app.editor.path)
    length = float(np.sum(np.linalg.norm(np.diff(end.path, axis=0), axis=1)))
    live_app.step_move(step=150.0, alpha_deg=5.0, beta_deg=0.0)
    assert wait_for(lambda: len(live_app.editor.path) == len(scene.path) + 1)
    assert live_app.device.live_target(length + 100.0, OWNER) is None
    # the robot may pass the old path's end only once it follows the new path, which the
    # loop takes at a period once its thread has built it (in wall time)
    assert started(loop, clock)

    def follows_new() -> bool:
        follower = loop._follower
        return follower is not None and follower.model.path_length > length

    assert wait_for(lambda: follows_new() or loop._pending_model is not None, 60.0)
    clock.advance(0.1)
    assert follows_new()


@pytest.mark.parametrize(
    "command",
    [Target(float("nan")), Target(float("inf")), Speed(float("nan")), Speed(1.5), Speed(-2.0)],
)
def test_hostile_command_values_are_refused(live_app: App, clock: SteppedClock, command) -> None:
    loop = loop_of(live_app)
    refusal = live_app.device.live_command(command, OWNER)
    assert refusal is not None and ("finite" in refusal or "outside -1 .. 1" in refusal)
    clock.advance(0.1)
    assert loop.view().command == "stop" and loop.head_length() == 0.0


_commands = st.one_of(
    st.builds(Target, st.floats(-500.0, 3000.0)),
    st.builds(Speed, st.floats(-1.0, 1.0)),
    st.just(Stop()),
)
_actions = st.lists(
    st.tuples(
        st.sampled_from(["owner", "watcher", "gone", "take"]), _commands, st.floats(0.0, 0.03)
    ),
    min_size=1,
    max_size=12,
)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(actions=_actions)
def test_any_operator_sequence_keeps_the_commanded_motion_within_the_limits(actions: list) -> None:
    """Random commands, watchers, disconnects and takeovers, each followed by its pause of the
    robot's time on a stepped clock."""
    scene = SCENE
    clock = SteppedClock()
    controller = SimController(clock=clock)
    controller.connect()
    loop = LiveLoop(controller, scene, head_length=0.0, owner=OWNER)
    try:
        assert wait_for(lambda: clock.waiting() > 0, 60.0)
        assert started(loop, clock)
        for who, command, pause in actions:
            if who == "owner":
                loop.command(command, client=OWNER)
            elif who == "watcher":
                assert loop.command(command, client=WATCHER) is not None
            elif who == "gone":
                loop.client_gone(OWNER)
            else:
                loop.take_control(OWNER)
            clock.advance(pause)
        loop.finish()
        assert run_until(clock, lambda: not loop.running)
        assert loop.join(30.0)
    finally:
        loop.finish()
        clock.close()
        loop.join(30.0)
        controller.close()
    samples = list(loop.samples)
    assert samples[-1].state != "moving"  # Live off only at rest
    heads = np.array([s.head_length for s in samples])
    length = SlidingControlPoints.from_scene(scene).path_length
    assert heads.min() >= 0.0 and heads.max() <= length
    if len(samples) >= 3:
        assert_within_limits(samples, scene)
