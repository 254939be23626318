"""The shared time scaling: both planners hold the actuators' limits, and optimal is optimal."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scdm import Scene
from scdm.hardware import SimController
from scdm.hardware.cables import check_actuator_limits
from scdm.hardware.plans import controller_trajectory, sample_for_controller
from scdm.hardware.trajectory import check_trajectory
from scdm.model.cables import joint_angles_to_cable_lengths
from scdm.motion import (
    FollowerModel,
    MotionLimits,
    OnlineFollower,
    Speed,
    Stop,
    Target,
    finite_differences,
    follow_to,
    motion_excess,
    plan,
)
from scdm.motion.limits import actuator_excess, actuator_positions
from scdm.scene.cable_geometry import CableGeometry
from scdm.scp.solver import SlidingControlPoints
from tests._strategies import scp_problems

RTOL = 1e-6

cables_st = st.builds(
    CableGeometry,
    max_cable_speed=st.floats(1.0, 50.0),
    max_cable_acceleration=st.floats(10.0, 500.0),
    max_drum_speed=st.floats(0.02, 0.5),
    max_drum_acceleration=st.floats(0.1, 2.0),
)


def _actuator_violations(joint_angles, drum, geometry: CableGeometry, period: float) -> list:
    """What a controller's check says of these samples (trajectory_targets + the check)."""
    lengths = joint_angles_to_cable_lengths(joint_angles, geometry=geometry)
    return check_actuator_limits(
        lengths, np.nan_to_num(drum), period=period, geometry=geometry, start_time=0.0
    )


def _joint_excess(joints: np.ndarray, lim: MotionLimits) -> tuple[float, float]:
    v, a = finite_differences(joints, lim.period)
    return float(v.max(initial=0.0)) / lim.v_max, float(a.max(initial=0.0)) / lim.a_max


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scp_problems(), st.floats(0, 1), st.floats(0.02, 0.3), cables_st)
def test_the_offline_plan_holds_every_actuator_limit_as_the_controller_checks_it(
    scp, a, span, cables
):
    lim = MotionLimits(v_max=50.0, a_max=500.0, period=0.02, actuators=cables)
    start = a * scp.path_length
    stop = min(start + span * scp.path_length, scp.path_length)
    traj = plan(scp, start=start, stop=stop, limits=lim)
    assert traj.motion_ok, [str(i) for i in traj.issues if i.fixable]
    assert _actuator_violations(traj.joint_angles, traj.drum_rotation, cables, lim.period) == []
    v, acc = _joint_excess(traj.joints, lim)
    assert v <= 1 + RTOL and acc <= 1 + RTOL


_commands = st.lists(
    st.tuples(
        st.one_of(
            st.floats(0.0, 1.0).map(lambda f: ("target", f)),
            st.floats(-1.0, 1.0).map(lambda f: ("speed", f)),
            st.just(("stop", 0.0)),
        ),
        st.integers(1, 60),
    ),
    min_size=1,
    max_size=5,
)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scp_problems(), cables_st, _commands)
def test_the_online_follower_holds_every_actuator_limit_for_any_commands(scp, cables, commands):
    lim = MotionLimits(v_max=50.0, a_max=500.0, period=0.02, actuators=cables)
    follower = OnlineFollower(FollowerModel(scp, lim), head_length=0.0)
    first = follower.current()
    samples = [first]
    for (kind, value), periods in commands:
        command = (
            Target(value * scp.path_length)
            if kind == "target"
            else Speed(value)
            if kind == "speed"
            else Stop()
        )
        samples += [follower.step(command) for _ in range(periods)]
    samples += [follower.step(Stop()) for _ in range(400)]
    assert samples[-1].state != "moving"
    angles = np.array([s.joint_angles for s in samples])
    drum = np.array([s.drum_angle for s in samples])
    # Rest before the first sample and after the last: what the controller sees.
    angles = np.concatenate([angles[:1], angles, angles[-1:]])
    drum = np.concatenate([drum[:1], drum, drum[-1:]])
    assert _actuator_violations(angles, drum, cables, lim.period) == []
    v, a = _joint_excess(np.array([s.joints for s in samples]), lim)
    assert v <= 1 + RTOL and a <= 1 + RTOL


@settings(max_examples=20, deadline=None)
@given(
    st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=30),
    st.floats(0.5, 5.0),
    st.floats(5.0, 50.0),
)
def test_actuator_excess_agrees_with_the_controllers_check(values, speed, accel):
    geometry = CableGeometry(max_cable_speed=speed, max_cable_acceleration=accel)
    lengths = np.array(values)[:, None] * np.ones((1, 3)) * np.array([1.0, 0.5, -0.2])
    drum = np.zeros(len(values))
    positions = np.column_stack([lengths, drum])
    over_v, over_a = actuator_excess(positions, geometry, 0.1)
    found = check_actuator_limits(lengths, drum, period=0.1, geometry=geometry)
    broken = {v.quantity for v in found}
    assert ("speed" in broken) == bool((over_v > 1.0).any())
    assert ("acceleration" in broken) == bool((over_a > 1.0).any())


def test_motion_excess_sees_the_actuators(demo_path) -> None:
    scene = Scene.load(demo_path)
    solver = SlidingControlPoints.from_scene(scene)
    heads = np.linspace(0.0, 200.0, 21)  # 10 mm per 20 ms: 500 mm/s of head
    answer = solver.query().batch(heads)
    cables = CableGeometry()
    lim = MotionLimits(v_max=1e4, a_max=1e6, period=0.02, actuators=cables)
    pos = actuator_positions(solver, answer, cables)
    without = motion_excess(answer.joints, heads, dataclasses.replace(lim, actuators=None))
    with_act = motion_excess(answer.joints, heads, lim, None, pos)
    assert without[0].max() < 1.0 and with_act[0].max() > 1.0  # the drum, 0.5 rad/s


# ---------------------------------------------------------------------------- 2 mm/s cables


def _slow_scene(scenes_dir) -> Scene:
    data = json.loads((scenes_dir / "first_reach.json").read_text())
    data["robot"]["cables"] = {"max_cable_speed": 2.0, "max_cable_acceleration": 20.0}
    return Scene.from_dict(data)


def test_slow_cables_a_plan_plays_without_refusal(scenes_dir) -> None:
    scene = _slow_scene(scenes_dir)
    ignoring = plan(scene, limits=MotionLimits.from_scene(scene, actuators=False))
    assert check_trajectory(controller_trajectory(ignoring, scene))  # the cables bind
    traj = plan(scene)
    assert traj.motion_ok
    assert check_trajectory(controller_trajectory(traj, scene)) == []
    with SimController(realtime=False) as controller:
        controller.connect()
        status = controller.run(controller_trajectory(traj, scene), timeout=60.0)
        assert status.state == "finished", status.reason
        assert status.not_delivered == ()


def test_slow_cables_the_follower_streamed_reaches_its_target_without_fault(scenes_dir) -> None:
    scene = _slow_scene(scenes_dir)
    model = FollowerModel.from_scene(scene)
    # Where the cables bind (a plan ignoring them breaks cable 35's speed from 1602 mm on,
    # and cable accelerations at the window boundaries at 1600 and 1800 mm).
    follower = OnlineFollower(model, head_length=1500.0)
    controller = SimController(realtime=False)
    try:
        controller.connect()
        samples = follow_to(follower, 1900.0)
        for sample in samples:
            controller.stream(sample_for_controller(sample, scene, model))
        assert controller.status().state == "running"  # a fault would have raised
        controller.stop()
    finally:
        controller.close()
    assert samples[-1].state == "at_target" and samples[-1].head_length == 1900.0


# ---------------------------------------------------------------------------- optimality


def _feeder(v2_a: float) -> Scene:
    from benchmarks.timeopt import generated_scene

    return generated_scene(v2_a)


@settings(max_examples=4, deadline=None)
@given(st.sampled_from([1.0, 10.0, 30.0]), st.floats(150.0, 400.0))
def test_offline_is_never_slower_than_online_and_near_the_bound(v2_a, stop):
    from benchmarks.timeopt import time_optimal_bound

    scene = _feeder(v2_a)
    solver = SlidingControlPoints.from_scene(scene)
    lim = MotionLimits.from_scene(scene)
    offline = plan(solver, start=0.0, stop=stop, limits=lim)
    head = dataclasses.replace(lim, head_speed=lim.v_max)
    online = len(follow_to(OnlineFollower(FollowerModel(solver, head), head_length=0.0), stop))
    assert offline.n_samples - 1 <= online
    bound = time_optimal_bound(solver, head, start=0.0, stop=stop)
    # One period of rounding: the plan is a whole number of periods.
    assert offline.duration <= 1.02 * bound + lim.period
    # The bound is a continuous-time model: at a kink, the samples' second differences see
    # less than |Delta Y'| sdot / T when the kink falls between samples, so a plan that holds
    # every limit on its samples may beat it by about a period (v2_a=30, stop=357: 1.30 s
    # against 1.322 s). What must hold is the limits on the samples, and no more than that.
    assert math.isfinite(bound) and bound <= offline.duration + 2.0 * lim.period
    joints = offline.joints
    speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1) / lim.period
    accel = np.linalg.norm(np.diff(joints, 2, axis=0), axis=-1) / lim.period**2
    assert speed.max() <= lim.v_max * (1 + 1e-9) and accel.max() <= lim.a_max * (1 + 1e-9)
    positions = actuator_positions(
        solver, solver.query().batch(offline.head_lengths), lim.actuators
    )
    over_v, over_a = actuator_excess(positions, lim.actuators, lim.period)
    assert over_v.max() <= 1 + 1e-9 and over_a.max() <= 1 + 1e-9


def test_an_unbounded_rate_leaves_the_running_sums_finite() -> None:
    """A segment where no joint bounds sddot (rate inf) must not turn the curves into NaN
    (CI, seed 4110306270: inf - inf in the running sums, then the follower lost its head)."""
    from scdm.motion.timescaling import UNBOUNDED_RATE, braking_curves, forward_backward

    cap = np.array([np.inf, 5.0, np.inf, 2.0, np.inf])
    rate = np.array([np.inf, 1.0, np.inf, 3.0])
    ds = np.array([1.0, 2.0, 0.5, 1.0])
    big = np.minimum(rate, UNBOUNDED_RATE)
    for got, want in zip(braking_curves(cap, rate, ds), braking_curves(cap, big, ds), strict=True):
        assert not np.isnan(got).any()
        np.testing.assert_array_equal(got, want)
    x = forward_backward(cap, rate, rate, ds)
    assert not np.isnan(x).any() and np.all(x <= cap)
    np.testing.assert_array_equal(x, forward_backward(cap, big, big, ds))
