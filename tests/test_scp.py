"""Sliding control points (Algorithm 2): invariants, the drum, edits and the reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.bench_scp import wandering_feeder
from scdm import DrumBase, Scene, SlidingControlPoints, SolverError
from scdm.scp.windows import KnownTail, compute_windows
from tests._strategies import scp_problems


def _arc_point(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    seg = np.diff(path, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    ends = np.cumsum(lengths)
    i = np.minimum(np.searchsorted(ends, s, side="left"), len(seg) - 1)
    start = ends[i] - lengths[i]
    return path[i] + seg[i] * ((s - start) / lengths[i])[:, None]


def _lengths(scp: SlidingControlPoints, count: int = 97) -> np.ndarray:
    return np.linspace(0.0, scp.path_length, count)


@given(scp_problems(), st.booleans())
def test_every_link_is_exactly_L_long(scp, raw):
    joints = scp.follow(_lengths(scp), raw=raw)
    links = np.linalg.norm(np.diff(joints, axis=1), axis=2)
    assert np.abs(links / scp.link_length - 1.0).max() < 1e-9


@given(scp_problems(), st.booleans())
def test_head_is_on_the_path_at_its_arc_length(scp, raw):
    h = _lengths(scp)
    joints = scp.follow(h, raw=raw)
    assert np.abs(joints[:, -1] - _arc_point(scp.path, h)).max() < 1e-9 * max(1, scp.path_length)


@given(scp_problems())
def test_every_joint_lies_on_a_line_of_its_window(scp):
    # Convex hull property (Section II-B): J_j = C_j + tau_j (C_{j+1} - C_j), tau in [0, 1];
    # only the tail may continue behind its unit, along the unit's line.
    h = _lengths(scp)
    sol = scp.solve(h, raw=True)
    win = scp.windows(raw=True)
    ctrl = win.control[sol.window]
    taus = sol.taus
    assert (taus[:, 1:] >= -1e-9).all() and (taus <= 1 + 1e-9).all()
    rebuilt = ctrl[:, :-1] + taus[..., None] * (ctrl[:, 1:] - ctrl[:, :-1])
    assert np.abs(rebuilt - sol.joints).max() < 1e-9


def _steps(scp, raw, where):
    h0 = where * scp.path_length
    h = np.clip(h0 + np.array([-1e-4, 0.0, 1e-4]), 0, scp.path_length)
    return np.abs(np.diff(scp.follow(h, raw=raw), axis=0)).max()


@given(scp_problems(), st.floats(0.0, 1.0))
def test_algorithm_2_is_continuous_in_head_length(scp, where):
    assert _steps(scp, True, where) < 1e-4 * 200


@given(scp_problems(full_units=True), st.floats(0.0, 1.0))
def test_the_physical_body_is_continuous_when_units_are_whole_links(scp, where):
    # With whole-link units Algorithm 2 itself passes the exit, so the hand-over has no
    # miss to fade out (README, "The drum"); lines of any length: tests/test_handover.py.
    assert _steps(scp, False, where) < 1e-4 * 200


def test_a_padded_unit_near_the_drum_no_longer_makes_the_leaving_joint_step(demo_path):
    # After the demo's 199.5 mm line Algorithm 2 misses the exit by 0.25 mm at every
    # release; the physical body still passes through it without a step.
    scp = SlidingControlPoints.from_scene(Scene.load(demo_path))
    h = np.linspace(399.9, 400.5, 6001)
    moves = np.linalg.norm(np.diff(scp.follow(h), axis=0), axis=2).max(axis=1)
    assert moves.max() < 5 * (h[1] - h[0])
    release = scp.query().schedule.release
    assert np.linalg.norm(scp.follow(float(release[10]))[10] - scp.path[0]) < 1e-9
    assert 0.2 < np.linalg.norm(scp.query().schedule.offset[10]) < 0.3


@given(scp_problems(base="drum"))
def test_wound_joints_sit_on_the_drum_chord_L_apart(scp):
    sol = scp.solve(_lengths(scp))
    drum = scp.drum
    for joints, wound in zip(sol.joints, sol.wound, strict=True):
        for j in range(wound):
            assert drum.circle_error(joints[j]) < 1e-9 * drum.radius
    assert (np.diff(sol.wound) <= 0).all()  # the drum only lets joints go
    release = scp.query().schedule.release
    assert (sol.wound == (release[None, :-1] > sol.head_lengths[:, None]).sum(axis=1)).all()


@given(scp_problems(base="drum", full_units=True))
def test_the_drum_turns_one_way_while_uncoiling(scp):
    sol = scp.solve(_lengths(scp, 301))
    assert np.all(np.diff(sol.drum_rotation) >= -1e-9)


def test_windows_at_full_units_shift_the_body_by_one_control_point():
    drum = DrumBase(np.zeros(3), 500.0, np.array([0.0, 1, 0]))
    base = drum.base_points(np.array([500.0, 0, 0]), 6, 100.0)
    path = np.vstack([base[-1], base[-1] + np.array([[0, 0, -100.0], [0, 0, -200], [0, 0, -300]])])
    scp = SlidingControlPoints(base, path, 100.0)
    seq = np.vstack([base, path[1:]])
    for k in range(4):
        assert np.allclose(scp.follow(100.0 * k), seq[k : k + 7], atol=1e-9)


def test_the_reference_solver_is_matched_within_a_millimetre(reference):
    base = np.array(reference["base_points"])
    scp = SlidingControlPoints(base, np.array(reference["path_points"]), 200.0)
    entries = [e for e in reference["scp"] if e["ok"]]
    assert len(entries) > 90
    ours = scp.follow(np.array([e["head_length"] for e in entries]), raw=True)
    theirs = np.array([e["joints"] for e in entries])
    deviation = np.linalg.norm(ours - theirs, axis=2)
    assert deviation.max() < 1.0
    assert deviation.max() < 0.25  # what an exact Algorithm 2 gives on this scene


def test_the_path_end_is_answered_exactly(demo_path):
    scene = Scene.load(demo_path)
    scp = SlidingControlPoints.from_scene(scene)
    head = scp.follow(scp.path_length)[-1]
    assert np.allclose(head, scene.path[-1], atol=1e-9)


def test_scalar_and_batch_shapes(demo_path):
    scp = SlidingControlPoints.from_scene(Scene.load(demo_path))
    assert scp.follow(10.0).shape == (13, 3)
    batch = scp.follow(np.array([0.0, 10.0, 20.0]))
    assert batch.shape == (3, 13, 3)
    assert np.allclose(batch[1], scp.follow(10.0))


def test_out_of_range_lengths_are_refused_with_the_length(demo_path):
    scp = SlidingControlPoints.from_scene(Scene.load(demo_path))
    with pytest.raises(SolverError, match="outside the path"):
        scp.follow(np.array([0.0, scp.path_length + 1]))
    sol = scp.solve(np.array([-5.0, 10.0, np.nan]))
    assert sol.ok.tolist() == [False, True, False]
    assert {v.kind for v in sol.violations if v.fatal} == {"out_of_range"}


def test_a_sharp_corner_is_reported_at_its_control_point():
    base = np.array([[x, 0.0, 0.0] for x in range(0, 500, 100)], float)
    corner = base[-1] + np.array([300.0, 0, 0])
    path = np.vstack([base[-1], corner, corner + np.array([-80.0, 300.0, 0])])  # ~105 deg turn
    scp = SlidingControlPoints(base, path, 100.0)
    sol = scp.solve(np.linspace(0, scp.path_length, 60))
    assert not sol.ok.all()
    fatal = [v for v in sol.violations if v.kind == "off_control_line"]
    assert fatal and all("path control point 1" in v.where for v in fatal[:1])
    with pytest.raises(SolverError, match="path control point 1"):
        scp.follow(np.linspace(0, scp.path_length, 60))
    angles = [v for v in sol.violations if v.kind == "control_angle"]
    assert angles and angles[0].index == 1


@given(scp_problems(), st.data())
def test_editing_a_control_point_matches_a_fresh_solve(scp, data):
    i = data.draw(st.integers(1, len(scp.path) - 1))
    shift = np.array(data.draw(st.tuples(*[st.floats(-0.2, 0.2)] * 3))) * scp.link_length
    path = scp.path.copy()
    path[i] += shift
    if np.linalg.norm(path[i] - path[i - 1]) < 1e-3 or (
        i + 1 < len(path) and np.linalg.norm(path[i + 1] - path[i]) < 1e-3
    ):
        return
    for raw in (False, True):
        scp.windows(raw=raw)  # the windows to be reused
    edited = scp.with_path(path)
    fresh = SlidingControlPoints(scp.base_points, path, scp.link_length, drum=scp.drum)
    h = np.linspace(0, fresh.path_length, 41)
    for raw in (False, True):
        a, b = edited.windows(raw=raw), fresh.windows(raw=raw)
        assert np.allclose(a.control, b.control, atol=1e-9, equal_nan=True)
        a, b = edited.solve(h, raw=raw), fresh.solve(h, raw=raw)
        assert (a.ok == b.ok).all()
        assert np.allclose(a.joints, b.joints, atol=1e-9, equal_nan=True)


def _wandering(n_links: int, n_points: int, seed: int) -> SlidingControlPoints:
    base, path = wandering_feeder(
        n_links, n_points, link=100.0, max_turn_deg=8.0, height=0.0, rng=np.random.default_rng(seed)
    )
    return SlidingControlPoints(base, path, 100.0)


@settings(max_examples=30)
@given(
    st.integers(2, 12),
    st.integers(0, 2**16),
    st.sampled_from(["move", "insert", "delete"]),
    st.floats(0.02, 0.5),
    st.floats(0.6, 1.0),
)
def test_an_edit_far_from_the_end_matches_a_fresh_solve_bit_for_bit(
    n_links, seed, kind, where, keep
):
    """The recursion stops where the edit's ripple has died (KnownTail): same windows."""
    scp = _wandering(n_links, 150, seed)
    scp.windows()
    path = scp.path.copy()
    i = 1 + int(where * (len(path) - 2))
    if kind == "move":
        path[i] += [7.0, -5.0, 3.0]
    elif kind == "insert":
        path = np.insert(path, i, (path[i - 1] + path[i]) / 2 + [0.0, 4.0, 0.0], axis=0)
    else:
        path = np.delete(path, i, axis=0)
    path = path[: max(i + 2, int(keep * len(path)))]  # a drag's prefix, or the whole path
    edited, fresh = (
        scp.with_path(path).windows(),
        SlidingControlPoints(scp.base_points, path, 100.0),
    )
    expected = fresh.windows()
    np.testing.assert_array_equal(edited.control, expected.control)
    np.testing.assert_array_equal(edited.cos_theta, expected.cos_theta)
    np.testing.assert_array_equal(edited.final, expected.final)
    np.testing.assert_array_equal(edited.source, expected.source)
    np.testing.assert_allclose(edited.x_end, expected.x_end, rtol=0, atol=1e-9)


def test_the_recursion_takes_the_known_tail_once_it_meets_it():
    """Windows past the meeting point come from KnownTail, not from the recursion."""
    scp = _wandering(6, 80, 3)
    win = scp.windows()
    line = 10
    w_first = int(np.searchsorted(win.source, line))
    marked = win.control[w_first:].copy()
    marked[-1] += 1000.0  # far past where the recursion meets the tail
    known = KnownTail(line, marked, win.cos_theta[w_first:], win.final)
    again = compute_windows(scp.base_points, scp.path, 100.0, known=known)
    np.testing.assert_array_equal(again.control[-1], marked[-1])
    np.testing.assert_array_equal(again.control[:-1], win.control[:-1])
    np.testing.assert_array_equal(again.x_end, win.x_end)
    # A tail that disagrees everywhere is never met: the recursion runs to the end.
    wrong = KnownTail(line, marked + 1.0, win.cos_theta[w_first:], win.final + 1.0)
    np.testing.assert_array_equal(
        compute_windows(scp.base_points, scp.path, 100.0, known=wrong).control, win.control
    )


def test_an_edit_reuses_the_windows_before_it(demo_path):
    scp = SlidingControlPoints.from_scene(Scene.load(demo_path))
    before = scp.windows()
    path = scp.path.copy()
    path[9] += [0.0, 5.0, 0.0]
    after = scp.with_path(path).windows()
    same = np.all(np.isclose(before.control, after.control), axis=(1, 2))
    assert same[:10].all() and not same.all()


def test_bad_inputs_name_the_point():
    base = np.array([[0.0, 0, 0], [100, 0, 0], [250, 0, 0]])
    with pytest.raises(SolverError, match=r"base_points\[2\]"):
        SlidingControlPoints(base, np.array([[250.0, 0, 0], [300, 0, 0]]), 100.0)
    base = np.array([[0.0, 0, 0], [100, 0, 0], [200, 0, 0]])
    with pytest.raises(SolverError, match=r"path\[2\]"):
        SlidingControlPoints(base, np.array([[200.0, 0, 0], [300, 0, 0], [300, 0, 0]]), 100.0)
    with pytest.raises(SolverError, match=r"path\[1\]"):
        SlidingControlPoints(base, np.array([[200.0, 0, 0], [np.nan, 0, 0]]), 100.0)


def test_scalar_follow_refuses_a_body_that_cannot_close_on_the_drum():
    drum = DrumBase(np.zeros(3), 120.0, np.array([0.0, 1, 0]))
    base = drum.base_points(np.array([0.0, 0, 120]), 4, 200.0)
    scp = SlidingControlPoints(base, np.array([[0.0, 0, 120], [0, 0, -150]]), 200.0, drum=drum)
    with pytest.raises(SolverError, match="cannot be closed on the drum"):
        scp.follow(47.25)
    with pytest.raises(SolverError, match="cannot be closed on the drum"):
        scp.follow(np.array([47.25]))


def test_drum_rotation_is_held_when_the_tail_leaves_just_before_the_path_end():
    drum = DrumBase(np.zeros(3), 500.0, np.array([0.0, 1, 0]))
    start = np.array([500.0, 0, 0])
    base = drum.base_points(start, 3, 200.0)
    path = np.vstack([start, start + [[0, 0, -200.0], [0, 0, -400.0], [0, 0, -600.001]]])
    scp = SlidingControlPoints(base, path, 200.0, drum=drum)
    tail_leaves = float(scp.query().schedule.release[0])
    assert 600.0 - 1e-6 < tail_leaves < scp.path_length  # a straight path: exactly at 3 L
    sol = scp.solve(np.array([tail_leaves - 1e-6, tail_leaves, scp.path_length]))
    assert list(sol.wound) == [1, 0, 0]
    assert np.allclose(sol.drum_rotation, 3 * drum.angle_step(200.0), atol=1e-6)
    assert not [v for v in sol.violations if v.kind == "joint_angle" and v.index == 0]


def test_an_edit_must_keep_the_start(demo_path):
    scp = SlidingControlPoints.from_scene(Scene.load(demo_path))
    with pytest.raises(SolverError, match=r"path\[0\]"):
        scp.with_path(scp.path + [0.0, 0.0, 1.0])


def test_malformed_path_arrays_are_refused():
    base = np.array([[0.0, 0, 0], [100, 0, 0], [200, 0, 0]])
    for bad in (np.zeros((3, 2)), np.zeros((0, 3)), np.zeros(3)):
        with pytest.raises(SolverError, match="path"):
            SlidingControlPoints(base, bad, 100.0)


@given(scp_problems(), st.data())
def test_a_few_lengths_take_the_control_angles_of_their_own_windows(scp, data):
    """theta_at computes only the rows a few lengths need; they equal the whole table's."""
    windows = scp.windows()
    m = len(windows.x_end)
    picks = np.array(data.draw(st.lists(st.integers(0, m - 1), min_size=1, max_size=m)))
    few = windows.theta_at(picks)
    np.testing.assert_array_equal(few, windows.theta[picks])
    assert "theta" in windows.__dict__  # the table, once computed, serves every later call
    np.testing.assert_array_equal(windows.theta_at(picks), few)


def test_one_length_solves_as_in_a_batch(demo_path):
    scene = Scene.load(demo_path)
    scp = SlidingControlPoints.from_scene(scene)
    h = np.linspace(0.0, scp.path_length, 41)
    batch = scp.solve(h)
    for i in (0, 7, 20, 40):
        one = SlidingControlPoints.from_scene(scene).solve(float(h[i]))  # no table computed
        np.testing.assert_array_equal(one.control_angles[0], batch.control_angles[i])
        np.testing.assert_allclose(one.joints[0], batch.joints[i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(one.joint_angles[0], batch.joint_angles[i], rtol=0, atol=1e-12)


@given(scp_problems())
def test_the_windows_cosines_are_those_of_their_control_points(scp) -> None:
    """The recursion keeps the cosines it computed on each diagonal (Algorithm 2, line 11):
    they are the control angles of the windows' own control points, to rounding."""
    from scdm.model.control_points import cos_control_angles

    windows = scp.windows()
    expected = cos_control_angles(windows.control)
    assert windows.cos_theta.shape == expected.shape == (len(windows.x_end), scp.n_links)
    np.testing.assert_allclose(windows.cos_theta, expected, rtol=0, atol=1e-9)
