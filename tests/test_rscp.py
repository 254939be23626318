"""R-SCP (Algorithms 1 and 3): limits held on the samples, exact endpoints, honest reports."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scdm import ScdmError, Scene, SlidingControlPoints
from scdm.errors import InputError
from scdm.hardware import plan_for_controller
from scdm.model.kinematics import forward_kinematics
from scdm.model.planning_angle import planning_angles_from_joints
from scdm.motion import motion_restriction, plan, planning_angle_slopes, rscp
from scdm.motion.sequences import head_sequence
from scdm.motion.timescaling import forward_backward
from scdm.motion.trajectory import STATUS_BITS, MotionLimits, finite_differences
from scdm.scene.bounds import MAX_PLAN_SAMPLES
from tests._strategies import scp_problems

RTOL = 1e-6

limits_st = st.builds(
    MotionLimits,
    v_max=st.floats(10.0, 200.0),
    a_max=st.floats(50.0, 2000.0),
    period=st.sampled_from([0.01, 0.02, 0.05]),
)


def _request(scp: SlidingControlPoints, a: float, b: float, lim: MotionLimits):
    return head_sequence(
        start=a * scp.path_length, stop=b * scp.path_length, speed=lim.v_max, period=lim.period
    )


def _over(traj, lim: MotionLimits) -> tuple[np.ndarray, np.ndarray]:
    """Samples (cycles, samples) whose finite differences exceed the limits (RTOL)."""
    v, a = finite_differences(traj.joints, lim.period)
    return v.max(axis=1) > lim.v_max * (1 + RTOL), a.max(axis=1) > lim.a_max * (1 + RTOL)


def _assert_too_long(exc: InputError) -> None:
    """A random path can slow the head so much (a joint's slope huge at a sharp kink) that
    the motion needs more samples than a plan may hold: then the documented answer is the
    cost model's located refusal, before anything is sampled."""
    allowed = f"more than the {MAX_PLAN_SAMPLES} allowed"
    assert all(str(q).startswith("limits: ") and allowed in str(q) for q in exc.problems)


@settings(max_examples=30)
@given(scp_problems(), st.floats(0, 1), st.floats(0, 1), limits_st)
def test_optimal_holds_v_and_a_on_its_own_samples(scp, a, b, lim):
    # Lines of any length: the physical body is continuous in L_H (the exit hand-over),
    # so every limit can be held on every sample.
    try:
        traj = rscp(scp, _request(scp, a, b, lim), limits=lim)
    except InputError as exc:
        _assert_too_long(exc)
        return
    over_v, over_a = _over(traj, lim)
    assert not over_v.any() and not over_a.any()
    assert traj.motion_ok


@settings(max_examples=20)
@given(scp_problems(base="drum", max_lines=14), limits_st)
def test_uncoiling_and_coiling_back_across_every_release_hold_v_and_a(scp, lim):
    # The whole path out and back: every joint leaves the drum (and is wound again) on
    # the way, after lines of any length. Nothing is excluded but a plan the cost model
    # refuses: every sample's finite differences hold both limits.
    for a, b in ((0.0, 1.0), (1.0, 0.0)):
        try:
            traj = rscp(scp, _request(scp, a, b, lim), limits=lim)
        except InputError as exc:  # CI, seed 3407115447: 2 links, 45,132 s of motion
            _assert_too_long(exc)
            continue
        over_v, over_a = _over(traj, lim)
        assert not over_v.any() and not over_a.any()
        assert not [i for i in traj.issues if i.fixable]


@settings(max_examples=25)
@given(scp_problems(), st.floats(0, 1), st.floats(0, 1), st.sampled_from(["optimal", "paper"]))
def test_starts_and_ends_where_asked_and_never_backs_up(scp, a, b, method):
    lim = MotionLimits(v_max=50.0, a_max=500.0, period=0.02)
    request = _request(scp, a, b, lim)
    traj = rscp(scp, request, limits=lim, method=method)
    h = traj.head_lengths
    assert h[0] == request.start and h[-1] == request.stop
    assert (np.diff(h) * np.sign(request.stop - request.start) >= 0).all()
    np.testing.assert_array_equal(traj.joints, scp.follow(h))
    np.testing.assert_allclose(np.diff(traj.t), lim.period)


@settings(max_examples=15)
@given(scp_problems(), st.floats(0, 1), st.floats(0, 1))
def test_status_bits_match_the_reported_issues(scp, a, b):
    lim = MotionLimits(v_max=80.0, a_max=300.0, period=0.02)
    traj = rscp(scp, _request(scp, a, b, lim), limits=lim, method="paper")
    flagged = np.zeros(traj.n_samples, np.int64)
    for issue in traj.issues:
        flagged[issue.first_sample : issue.last_sample + 1] |= STATUS_BITS[issue.kind]
    # Every flagged sample is inside a reported run, and every run is flagged.
    assert not (traj.status & ~flagged).any()
    for issue in traj.issues:
        assert traj.status[issue.worst_sample] & STATUS_BITS[issue.kind]


def test_head_speed_caps_the_head(scenes_dir) -> None:
    scene = Scene.load(scenes_dir / "feeder_cavity.json")
    traj = plan(scene, limits=MotionLimits(v_max=50.0, a_max=500.0, period=0.02, head_speed=20.0))
    assert np.abs(np.diff(traj.head_lengths)).max() / 0.02 <= 20.0 * (1 + RTOL)
    assert traj.ok


def test_planning_angle_rate_limits_hold(scenes_dir) -> None:
    scene = Scene.load(scenes_dir / "external_maintenance.json")
    free = plan(scene, stop=900.0)
    gv0, ga0 = finite_differences(free.planning_angles[..., None], free.period)
    lim = MotionLimits(
        v_max=scene.limits.v_max,
        a_max=scene.limits.a_max,
        period=scene.limits.period,
        planning_rate_max=0.5 * float(gv0.max()),
        planning_accel_max=0.5 * float(ga0.max()),
    )
    traj = plan(scene, stop=900.0, limits=lim)
    gv, ga = finite_differences(traj.planning_angles[..., None], lim.period)
    assert gv.max() <= lim.planning_rate_max * (1 + RTOL)
    assert ga.max() <= lim.planning_accel_max * (1 + RTOL)
    assert traj.duration > free.duration  # the angle limits slowed it down somewhere
    paper = plan(scene, stop=900.0, limits=lim, method="paper")
    assert paper.duration > free.duration


def test_demo_uncoils_near_the_speed_limit_and_reports_what_it_cannot_fix(demo_path) -> None:
    scene = Scene.load(demo_path)
    traj = plan(scene)
    scp = SlidingControlPoints.from_scene(scene)
    lim = scene.limits
    assert traj.motion_ok
    # No faster than the head at v_max, and not much slower (the slowest joint moves
    # 1.36x the head in places).
    assert scp.path_length / lim.v_max < traj.duration < 1.3 * scp.path_length / lim.v_max
    kinds = {i.kind for i in traj.issues}
    assert {"planning_angle", "joint_angle", "control_angle"} <= kinds
    worst = max((i for i in traj.issues if i.kind == "planning_angle"), key=lambda i: i.value)
    assert worst.value > 30.0 and worst.where.startswith("joint ")
    assert "path control point 1" in {i.where for i in traj.issues if i.kind == "control_angle"}


def test_trajectory_agrees_with_the_solver(demo_path) -> None:
    scene = Scene.load(demo_path)
    traj = plan(scene, start=100.0, stop=700.0)
    sol = SlidingControlPoints.from_scene(scene).solve(traj.head_lengths)
    np.testing.assert_allclose(traj.joint_angles, sol.joint_angles, atol=1e-12)
    np.testing.assert_allclose(traj.planning_angles, sol.planning_angles, atol=1e-12)
    np.testing.assert_allclose(traj.drum_rotation, sol.drum_rotation, atol=1e-12)
    again = forward_kinematics(
        traj.joint_angles,
        base_position=traj.joints[:, 0],
        base_rotation=traj.tail_frames,
        link_length=scene.robot.link_length,
    )
    np.testing.assert_allclose(again, traj.joints, atol=1e-9)


def test_coiling_back_mirrors_uncoiling(scenes_dir) -> None:
    scene = Scene.load(scenes_dir / "external_maintenance.json")
    up = plan(scene, start=0.0, stop=800.0)
    down = plan(scene, start=800.0, stop=0.0)
    assert down.motion_ok and up.motion_ok
    assert down.duration == pytest.approx(up.duration, rel=0.05)


def test_exports(tmp_path, scenes_dir) -> None:
    traj = plan(Scene.load(scenes_dir / "feeder_cavity.json"), stop=150.0)
    data = json.loads(traj.to_json())
    assert len(data["t"]) == traj.n_samples and data["ok"] is True
    assert np.asarray(data["joints"]).shape == traj.joints.shape
    out = tmp_path / "plan.csv"
    traj.to_csv(out)
    rows = out.read_text().splitlines()
    assert len(rows) == traj.n_samples + 1
    header = rows[0].split(",")
    assert header[:4] == ["t", "head_length", "drum_rotation_deg", "status"]
    assert len(header) == len(rows[1].split(",")) == len(traj.csv_header())
    last = rows[-1].split(",")
    assert float(last[1]) == traj.head_lengths[-1]


def test_plan_for_controller_builds_a_playable_trajectory(scenes_dir) -> None:
    from scdm.hardware.telemetry import actual_joints
    from scdm.hardware.trajectory import ControllerTrajectory

    scene = Scene.load(scenes_dir / "external_maintenance.json")
    ctl = plan_for_controller(scene, start=0.0, stop=400.0)
    assert isinstance(ctl, ControllerTrajectory)
    assert ctl.n_links == scene.robot.n_links and ctl.period == scene.limits.period
    fk = actual_joints(
        ctl,
        index=np.arange(ctl.n_samples),
        joint_angles=ctl.joint_angles,
        drum_angle=ctl.drum_angle,
    )
    np.testing.assert_allclose(fk, ctl.joints, atol=1e-9)
    scp = SlidingControlPoints.from_scene(scene)
    np.testing.assert_array_equal(ctl.joints[-1], scp.follow(np.array([400.0]))[0])
    np.testing.assert_allclose(np.diff(ctl.t), scene.limits.period)
    assert ctl.drum_center is not None and np.ptp(ctl.drum_angle) > 0


def test_bad_options_are_errors(scenes_dir) -> None:
    scene = Scene.load(scenes_dir / "feeder_cavity.json")
    with pytest.raises(ScdmError, match="method"):
        plan(scene, method="fastest")  # type: ignore[arg-type]
    with pytest.raises(ScdmError, match="k_max"):
        plan(scene, k_max=0)
    with pytest.raises(ScdmError, match="outside the path"):
        plan(scene, stop=1e6)
    with pytest.raises(ScdmError, match="v_max"):
        MotionLimits(v_max=0.0, a_max=1.0, period=0.02)


@given(
    st.lists(st.floats(0.0, 100.0), min_size=3, max_size=40),
    st.lists(st.floats(0.1, 50.0), min_size=2, max_size=39),
    st.lists(st.floats(0.1, 50.0), min_size=2, max_size=39),
)
def test_forward_backward_is_the_sequential_recursion(caps, ups, downs):
    """The closed-form passes are the sequential recursion (separate speed-up, slow-down)."""
    n = min(len(caps), len(ups) + 1, len(downs) + 1)
    cap = np.array(caps[:n])
    cap[[0, -1]] = 0.0
    up, down = np.array(ups[: n - 1]), np.array(downs[: n - 1])
    ds = np.linspace(0.5, 1.5, n - 1)
    back = cap.copy()
    for g in range(n - 2, -1, -1):
        back[g] = min(cap[g], back[g + 1] + 2 * down[g] * ds[g])
    x = back.copy()
    x[0] = 0.0
    for g in range(n - 1):
        x[g + 1] = min(back[g + 1], x[g] + 2 * up[g] * ds[g])
    x[-1] = 0.0
    got = forward_backward(cap, up, down, ds)
    np.testing.assert_allclose(got, x, atol=1e-9 * (1 + x.max()))


def test_motion_restriction_keeps_the_integral_and_holds_the_limit() -> None:
    y = np.array([1.0, 2.0, 5.0, 6.0, 5.5, 2.0, 1.0, 7.0, 1.0])
    out = motion_restriction(y, 4.0, period=0.1)
    assert out.sum() == pytest.approx(y.sum())
    assert out.max() <= 4.0 * (1 + 1e-12)
    assert out.size > y.size
    # The samples under the limit are kept as they were, in order.
    np.testing.assert_array_equal(out[:2], y[:2])
    assert out[-1] == y[-1]
    np.testing.assert_array_equal(motion_restriction(y, 10.0, period=0.1), y)


@given(st.lists(st.floats(0.0, 10.0), min_size=1, max_size=60), st.floats(0.5, 8.0))
def test_motion_restriction_properties(values, limit):
    y = np.array(values)
    out = motion_restriction(y, limit, period=0.02)
    assert out.sum() == pytest.approx(y.sum(), rel=1e-9, abs=1e-9)
    assert out.max(initial=0.0) <= limit * (1 + 1e-9)
    assert out.size >= y.size


def test_planning_angle_slopes_follow_eq_21(scenes_dir) -> None:
    scp = SlidingControlPoints.from_scene(Scene.load(scenes_dir / "feeder_cavity.json"))
    win = scp.windows()
    mid = 0.5 * (win.x_start[5] + win.x_end[5])
    h = mid + np.array([-1e-3, 0.0, 1e-3])
    gamma = planning_angles_from_joints(scp.follow(h))
    numeric = (gamma[2] - gamma[0]) / 2e-3
    analytic = planning_angle_slopes(scp, h[1:2])[0]
    bent = gamma[1] > 1e-6
    assert bent.any() and np.isnan(analytic[~bent]).all()
    np.testing.assert_allclose(analytic[bent], numeric[bent], rtol=1e-4, atol=1e-8)
