"""The online follower: any command sequence keeps every joint within v_max and a_max.

Limits are checked exactly as for plans: finite differences of the samples the
follower returns (:func:`scdm.motion.finite_differences`), the robot at rest
before the first sample.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from scdm import MotionLimits, Scene, SlidingControlPoints, plan
from scdm.errors import InputError, SolverError
from scdm.motion import (
    FollowerModel,
    OnlineFollower,
    PathEditError,
    Speed,
    Stop,
    Target,
    finite_differences,
    follow_to,
    plan_from_state,
)
from scdm.scene.bundled import bundled_scene_names, bundled_scene_path
from scdm.tolerances import LENGTH_RTOL
from tests._strategies import scp_problems

TOL = 1e-9


def _commands(draw, path_length: float, start: float, link: float):
    """A random command list: (command, periods held), targets beyond both ends included."""
    out = []
    for _ in range(draw(st.integers(1, 8))):
        kind = draw(st.sampled_from(["target", "speed", "stop"]))
        if kind == "target":
            x = draw(st.floats(-0.3, 1.3)) * path_length
            # Most targets near the head, so that moves end within the example's budget.
            if draw(st.booleans()):
                x = start + draw(st.floats(-3.0, 3.0)) * link
            command = Target(x)
        elif kind == "speed":
            command = Speed(draw(st.sampled_from([-1.0, 1.0, 0.0]) | st.floats(-1.0, 1.0)))
        else:
            command = Stop()
        out.append((command, draw(st.integers(1, 40))))
    return out


def _run(follower: OnlineFollower, commands) -> list:
    samples = []
    for command, periods in commands:
        for _ in range(periods):
            samples.append(follower.step(command))
    return samples


def _drive_to_rest(
    follower: OnlineFollower, command: Speed, *, at: float, budget: int, after: int = 50
) -> list:
    """Step ``command`` until the head rests at ``at`` (or ``budget`` periods), then ``after``
    periods more, which must leave it there: the run costs the drive, not the budget."""
    samples: list = []
    while len(samples) < budget:
        samples.append(follower.step(command))
        if samples[-1].head_speed == 0.0 and samples[-1].head_length == at:
            break
    samples += _run(follower, [(command, after)])
    assert all(s.head_speed == 0.0 and s.head_length == at for s in samples[-after:])
    return samples


def _check(
    model: FollowerModel, start_joints: np.ndarray, samples: list, before: np.ndarray | None = None
) -> None:
    """Limits on the samples; ``before`` is the sample before the start (at rest: the start)."""
    lim = model.limits
    before = start_joints if before is None else before
    joints = np.stack([before, start_joints] + [s.joints for s in samples])
    v, a = finite_differences(joints, lim.period)
    a = a[1:]
    if samples[-1].state == "moving":
        a = a[:-1]  # the padding assumes a rest after the last sample
    assert v.max() <= lim.v_max * (1 + TOL), f"speed {v.max()} over {lim.v_max}"
    assert a.max() <= lim.a_max * (1 + TOL), f"acceleration {a.max()} over {lim.a_max}"
    heads = np.array([s.head_length for s in samples])
    assert heads.min() >= 0.0 and heads.max() <= model.path_length
    for s in samples:
        assert s.speed_ratio <= 1 + TOL and s.accel_ratio <= 1 + TOL


def _hold(follower: OnlineFollower, goal: float, budget: int) -> list:
    samples = follow_to(follower, goal, max_samples=budget)
    expected = min(max(goal, 0.0), follower.model.path_length)
    assert samples[-1].head_length == expected
    assert samples[-1].head_speed == 0.0
    for _ in range(3):  # and it stays there, at rest
        again = follower.step(Target(goal))
        assert again.head_length == expected and again.state == "at_target"
        np.testing.assert_array_equal(again.joints, samples[-1].joints)
    return samples


@st.composite
def scenarios(draw):
    solver = draw(scp_problems(max_lines=6))
    big_l = solver.link_length
    period = draw(st.sampled_from([0.02, 0.05]))
    v_max = draw(st.floats(0.2, 0.6)) * big_l
    a_max = v_max * draw(st.floats(2.0, 20.0))
    limits = MotionLimits(v_max=v_max, a_max=a_max, period=period)
    start = draw(st.floats(0.0, 1.0)) * solver.path_length
    commands = _commands(draw, solver.path_length, start, big_l)
    goal = start + draw(st.floats(-2.0, 2.0)) * big_l
    return solver, limits, start, commands, goal


@given(scenarios())
def test_any_command_sequence_holds_the_limits_and_reaches_a_held_target(case) -> None:
    solver, limits, start, commands, goal = case
    try:
        model = FollowerModel(solver, limits)
    except SolverError:
        assume(False)  # a path with no exact configuration somewhere cannot be followed
        return
    follower = OnlineFollower(model, head_length=start)
    first = follower.status.joints
    samples = _run(follower, commands)
    travel = model.path_length + 4 * solver.link_length
    budget = int(4 * travel / limits.v_max / limits.period) + 1000
    samples += _hold(follower, goal, budget)
    _check(model, first, samples)


@pytest.fixture(scope="module")
def bundled_models() -> dict[str, FollowerModel]:
    out = {}
    for name in bundled_scene_names():
        scene = Scene.load(bundled_scene_path(name))
        out[name] = FollowerModel.from_scene(scene)
    return out


@settings(max_examples=15)
@given(st.data())
def test_bundled_scenes_hold_the_limits(bundled_models, data) -> None:
    name = data.draw(st.sampled_from(sorted(bundled_models)))
    model = bundled_models[name]
    start = data.draw(st.floats(0.0, 1.0)) * model.path_length
    follower = OnlineFollower(model, head_length=start)
    first = follower.status.joints
    big_l = model.solver.link_length
    commands = _commands(data.draw, model.path_length, start, big_l)
    samples = _run(follower, commands)
    goal = follower.status.head_length + data.draw(st.floats(-1.0, 1.0)) * big_l
    samples += _hold(follower, goal, 100_000)
    _check(model, first, samples)


@settings(max_examples=25)
@given(
    st.data(),
    st.one_of(st.floats(-1.0, 1.0), st.floats(-1e-150, 1e-150), st.sampled_from([1e-300, -5e-324])),
)
def test_a_speed_command_never_drives_faster_than_its_fraction(
    bundled_models, data, fraction
) -> None:
    """From rest, Speed(f) moves the head towards sign(f) at most at |f| of the head speed.

    A fraction whose square underflows (1e-300, or to a subnormal) is a stop: the head
    stays put.
    """
    name = data.draw(st.sampled_from(sorted(bundled_models)))
    model = bundled_models[name]
    start = data.draw(st.floats(0.0, 1.0)) * model.path_length
    follower = OnlineFollower(model, head_length=start)
    first = follower.status.joints
    samples = _run(follower, [(Speed(fraction), 30)])
    heads = np.array([start] + [s.head_length for s in samples])
    speeds = np.array([s.head_speed for s in samples])
    cap = abs(fraction) * model.head_speed
    assert np.abs(speeds).max() <= cap * (1 + 1e-9)
    # Besides the speed: the snap onto a path end (rounding of the closed-form approach,
    # LENGTH_RTOL of the path) and the head lengths' own rounding (a few ulps).
    slack = LENGTH_RTOL * max(model.path_length, 1.0) + 4 * np.spacing(model.path_length)
    assert np.abs(np.diff(heads)).max() <= cap * model.limits.period * (1 + 1e-9) + slack
    assert np.all(np.diff(heads) * math.copysign(1.0, fraction) >= 0.0)
    if (fraction * model.head_speed) ** 2 < sys.float_info.min:  # zero or subnormal
        assert all(s.state == "stopped" for s in samples)
    _check(model, first, samples)


@pytest.mark.parametrize("fraction", [3.579625686248383e-162, -1e-160, 1e-158])
def test_a_fraction_whose_square_is_subnormal_is_a_stop(bundled_models, fraction) -> None:
    """CI's counterexample: Speed(3.6e-162) from rest on the demo drove 1.4e-5 faster than
    asked; its squared speed (3.2e-320) is subnormal, with too few bits for its root."""
    model = bundled_models["ccdhrm_demo"]
    follower = OnlineFollower(model, head_length=0.0)
    samples = _run(follower, [(Speed(fraction), 30)])
    assert all(s.head_speed == 0.0 and s.head_length == 0.0 for s in samples)
    assert all(s.state == "stopped" for s in samples)


@settings(max_examples=15)
@given(st.data())
def test_kept_within_bounds_the_head_never_leaves_them_and_rests_on_them(
    bundled_models, data
) -> None:
    """Any commands, targets beyond the bounds included: the head stays in, limits hold."""
    name = data.draw(st.sampled_from(sorted(bundled_models)))
    model = bundled_models[name]
    length = model.path_length
    start = data.draw(st.floats(0.0, 1.0)) * length
    low = data.draw(st.floats(0.0, 1.0)) * start
    high = start + data.draw(st.floats(0.0, 1.0)) * (length - start)
    follower = OnlineFollower(model, head_length=start)
    follower.keep_within(low, high)
    assert follower.bounds == (low, high)
    first = follower.status.joints
    big_l = model.solver.link_length
    samples = _run(follower, _commands(data.draw, length, start, big_l))
    end = data.draw(st.sampled_from([-1.0, 1.0]))
    bound = high if end > 0 else low
    samples += _drive_to_rest(follower, Speed(end), at=bound, budget=20_000)
    heads = np.array([s.head_length for s in samples])
    assert heads.min() >= low and heads.max() <= high
    assert samples[-1].head_speed == 0.0
    assert samples[-1].head_length == bound
    _check(model, first, samples)


def test_bounds_that_do_not_hold_the_head_or_cannot_be_kept_are_refused(bundled_models) -> None:
    model = bundled_models["first_reach"]
    follower = OnlineFollower(model, head_length=500.0)
    with pytest.raises(InputError, match="bounds"):
        follower.keep_within(600.0, 900.0)  # the head is not inside
    for _ in range(200):  # at full speed towards the end
        follower.step(Speed(1.0))
    h = follower.status.head_length
    with pytest.raises(InputError, match="cannot stop"):
        follower.keep_within(0.0, h + 0.5)
    follower.keep_within(0.0, model.path_length)  # the whole path: always possible


def test_a_held_target_is_reached_within_1_1_times_the_offline_optimum() -> None:
    scene = Scene.load(bundled_scene_path())
    model = FollowerModel.from_scene(scene)
    for start, stop in [(0.0, 1200.0), (500.0, 100.0), (1300.0, 1250.0), (2000.0, 2399.0)]:
        follower = OnlineFollower(model, head_length=start)
        samples = follow_to(follower, stop)
        offline = plan(scene, start=min(start, stop), stop=max(start, stop))
        online = len(samples) * model.limits.period
        assert online <= 1.1 * offline.duration, (start, stop, online, offline.duration)


def test_stop_while_moving_fast_brakes_within_a_max() -> None:
    scene = Scene.load(bundled_scene_path())
    model = FollowerModel.from_scene(scene)
    follower = OnlineFollower(model, head_length=100.0)
    first = follower.status.joints
    samples = _run(follower, [(Speed(1.0), 200), (Stop(), 20)])
    assert samples[-1].state == "stopped" and samples[-1].head_speed == 0.0
    _check(model, first, samples)


def test_samples_match_the_solver() -> None:
    scene = Scene.load(bundled_scene_path())
    model = FollowerModel.from_scene(scene)
    follower = OnlineFollower(model, head_length=150.0)
    samples = _run(follower, [(Speed(1.0), 300)])
    heads = np.array([s.head_length for s in samples])
    solution = model.solver.solve(heads)
    np.testing.assert_allclose(np.stack([s.joints for s in samples]), solution.joints, atol=1e-9)
    angles = np.stack([s.joint_angles for s in samples])
    np.testing.assert_allclose(angles, solution.joint_angles, atol=1e-9)
    drum = np.array([s.drum_angle for s in samples])
    np.testing.assert_allclose(drum, solution.drum_rotation, atol=1e-9)


def test_speed_mode_stops_exactly_at_the_path_end() -> None:
    scene = Scene.load(bundled_scene_path())
    model = FollowerModel.from_scene(scene)
    follower = OnlineFollower(model, head_length=model.path_length - 30.0)
    samples = _run(follower, [(Speed(1.0), 200)])
    assert samples[-1].head_length == model.path_length
    assert samples[-1].state == "at_end"
    samples = _run(follower, [(Speed(-1.0), 10)])
    assert samples[-1].head_length < model.path_length


def test_a_moving_start_and_bad_states() -> None:
    scene = Scene.load(bundled_scene_path())
    model = FollowerModel.from_scene(scene)
    follower = OnlineFollower(model, head_length=700.0, head_speed=-20.0)
    before = model.joints(700.0 + 20.0 * model.limits.period)
    samples = _run(follower, [(Target(900.0), 400)])
    assert samples[-1].head_length == 900.0
    _check(model, model.joints(700.0), samples, before)
    with pytest.raises(InputError, match="head_length"):
        OnlineFollower(model, head_length=-5.0)
    with pytest.raises(InputError, match="head_speed"):
        OnlineFollower(model, head_length=10.0, head_speed=1e6)
    with pytest.raises(InputError, match="faster than the limits allow"):
        OnlineFollower(model, head_length=model.path_length - 1e-3, head_speed=50.0)


def _demo_with(count: int) -> tuple[Scene, SlidingControlPoints]:
    scene = Scene.load(bundled_scene_path())
    full = SlidingControlPoints.from_scene(scene)
    return scene, full.with_path(full.path[:count])


def test_the_path_grows_while_moving_without_a_stop() -> None:
    scene, short = _demo_with(8)
    limits = MotionLimits.from_scene(scene)
    full = short.with_path(np.asarray(scene.path, dtype=float))
    follower = OnlineFollower(FollowerModel(short, limits), head_length=short.path_length - 300)
    first = follower.status.joints
    samples = _run(follower, [(Speed(1.0), 150)])
    assert samples[-1].state == "moving"
    follower = follower.with_path(full)
    samples += _run(follower, [(Speed(1.0), 400)])
    heads = np.array([s.head_length for s in samples])
    assert heads[-1] > short.path_length  # it went on past the old end
    speeds = np.abs(np.diff(heads)) / limits.period
    assert speeds[140:].min() > 0.5 * limits.v_max * 0.1  # never came to a stop
    _check(follower.model, first, samples)


def test_an_edit_where_the_body_is_is_refused_while_moving() -> None:
    scene, solver = _demo_with(13)
    limits = MotionLimits.from_scene(scene)
    follower = OnlineFollower(FollowerModel(solver, limits), head_length=900.0)
    _run(follower, [(Speed(1.0), 50)])
    path = solver.path.copy()
    path[3] += [0.0, 30.0, 0.0]  # a control point the body lies along now
    with pytest.raises(PathEditError, match="moves the body where it is now"):
        follower.with_path(solver.with_path(path))
    with pytest.raises(PathEditError, match="ends at"):
        follower.with_path(solver.with_path(solver.path[:4]))


def test_an_edit_ahead_is_refused_or_honoured_within_the_limits() -> None:
    scene, solver = _demo_with(13)
    limits = MotionLimits.from_scene(scene)
    model = FollowerModel(solver, limits)
    arcs = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(solver.path, axis=0), axis=1))])
    path = solver.path.copy()
    path[8] += [0.0, 0.0, 150.0]  # a sharper corner where line 7 begins
    edited = solver.with_path(path)
    accepted = 0
    for ahead in (120.0, 60.0, 30.0, 10.0, 3.0, 1.0):
        follower = OnlineFollower(model, head_length=float(arcs[7]) - ahead - 40.0)
        first = follower.status.joints
        samples = _run(follower, [(Speed(1.0), 42)])
        assert samples[-1].state == "moving"
        try:
            follower = follower.with_path(edited)
        except PathEditError as exc:
            assert "brake in time" in str(exc) or "where it is" in str(exc)
            continue
        accepted += 1
        samples += _run(follower, [(Speed(1.0), 200)])
        _check(follower.model, first, samples)
    assert accepted >= 2


def test_plan_from_state_starts_where_the_robot_is_and_ends_at_rest() -> None:
    scene = Scene.load(bundled_scene_path("external_maintenance"))
    limits = MotionLimits.from_scene(scene)
    back = plan_from_state(scene, head_length=800.0, stop=300.0)  # at rest: coil back
    assert back.head_lengths[0] == 800.0 and back.head_lengths[-1] == 300.0 and back.motion_ok
    moving = plan_from_state(scene, head_length=850.0, head_speed=30.0, stop=300.0)
    assert moving.head_lengths[-1] == 300.0
    # The trajectory's own checks assume a rest before its first sample; the robot was moving,
    # so only that first acceleration is reported (the true one, below, holds).
    assert all(i.kind == "acceleration" and i.last_sample == 0 for i in moving.issues)
    # It carries on from the moving state: the first sample is ahead, within a_max of coasting.
    assert moving.head_lengths[0] > 850.0
    model = FollowerModel.from_scene(scene)
    before = np.stack([model.joints(850.0 - 30.0 * limits.period), model.joints(850.0)])
    joints = np.concatenate([before, moving.joints])
    v, a = finite_differences(joints, limits.period)
    assert v.max() <= limits.v_max * (1 + TOL) and a[1:].max() <= limits.a_max * (1 + TOL)


def test_a_kink_of_1e_160_rad_is_followed_not_overflowed() -> None:
    """A line turned by a denormal angle has a kink ``jump`` so small that the speed it allows
    squared overflowed a Python float (found by a hypothesis hunt after CI, seed 4110306270)."""
    from scdm import PointsBase, Robot

    base = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [100.0, 0.0, 0.0]])
    path = np.array([[100.0, 0.0, 0.0], [200.0, -1.8654565330471596e-160, 0.0]])
    robot = Robot(n_links=2, link_length=50.0, link_diameter=10.0, base=PointsBase(base))
    solver = SlidingControlPoints(base, path, 50.0, robot=robot)
    model = FollowerModel(solver, MotionLimits(v_max=25.0, a_max=50.0, period=0.02))
    assert np.isfinite(model.r).all()
    assert not np.isnan(model.forward).any() and not np.isnan(model.backward).any()
    follower = OnlineFollower(model, head_length=0.0)
    samples = follow_to(follower, model.path_length, max_samples=2000)
    assert samples[-1].head_length == model.path_length and samples[-1].head_speed == 0.0
