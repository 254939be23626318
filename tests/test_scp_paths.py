"""The SCP solver's fast paths agree with its batch path and with plain references.

``follow(float)`` (``Query.single``, plain floats), ``follow(array)``
(``Query.batch``, numpy) and the online follower's ``FollowerModel.joints``
compute the same body three ways; ``solve()`` describes its violations in one
vectorised pass; ``inverse_kinematics`` works on frame columns. Each is checked
here against the other path or a straightforward reference.

Tolerance of single against batch: the taus and the free joints are the same
IEEE operations in the same order (equal bit for bit, checked on feeders);
wound joints differ by rounding (math's acos/cos/sin against numpy's, and
the rotation of the slot angles factored differently) times the drum radius,
a few 1e-13 mm on the bundled scenes. 1e-9 mm leaves
three orders of magnitude for larger drums and far coordinates.
"""

from __future__ import annotations

import contextlib
import dataclasses
import glob
import math
import pathlib
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import scdm
from scdm import Scene, SlidingControlPoints, SolverError
from scdm.model.control_points import WORKING_RANGE_HALF_WIDTH
from scdm.model.kinematics import inverse_kinematics
from scdm.motion.follower_model import FollowerModel
from scdm.motion.limits import breakpoints
from scdm.scp import windows
from scdm.scp.solver import Violation, _violation
from scdm.scp.windows import validate_lengths
from scdm.tolerances import ANGLE_TOL
from tests._strategies import scp_problems
from tests.test_kinematics import _former_inverse_kinematics as former_ik

SCENES = sorted(glob.glob(str(pathlib.Path(scdm.__file__).parent / "scene/scenes/*.json")))
AGREE_MM = 1e-9


def _special_lengths(scp: SlidingControlPoints) -> np.ndarray:
    """Window boundaries, drum releases (and their blends' ends) and the path's ends."""
    top = scp.path_length
    win = scp.windows()
    schedule = scp.query().schedule
    extra = [win.x_start, win.x_end, breakpoints(scp, 0.0, top), [0.0, top]]
    if schedule is not None:
        release = schedule.release[np.isfinite(schedule.release)]
        extra.append(release + schedule.blend)
    h = np.concatenate(extra)
    h = h[(h >= 0.0) & (h <= top)]
    # Either side of each boundary by a few ulps, where the window or wound count changes.
    return np.unique(np.concatenate([h, np.nextafter(h, -np.inf), np.nextafter(h, np.inf)]))


def _assert_single_matches_batch(scp: SlidingControlPoints, heads: np.ndarray) -> None:
    heads = heads[(heads >= 0.0) & (heads <= scp.path_length)]
    for raw in (False, True):
        batch = scp.query(raw=raw).batch(heads)
        exact = batch.valid & batch.drum_feasible
        for i, h in enumerate(heads.tolist()):
            one = scp.query(raw=raw).single(h)
            assert (one is not None) == bool(exact[i]), (h, raw)
            if one is not None:
                assert one.shape == (scp.n_links + 1, 3)
                assert np.abs(one - batch.joints[i]).max() <= AGREE_MM, (h, raw)


def _assert_follow_agrees(scp: SlidingControlPoints, heads: np.ndarray) -> None:
    """follow(float) equals follow(array) and raises exactly where it raises."""
    for raw in (False, True):
        for h in heads.tolist():
            try:
                many = scp.follow(np.array([h]), raw=raw)[0]
            except SolverError:
                with pytest.raises(SolverError):
                    scp.follow(h, raw=raw)
                continue
            assert np.abs(scp.follow(h, raw=raw) - many).max() <= AGREE_MM


@pytest.mark.parametrize("path", SCENES, ids=lambda p: pathlib.Path(p).stem)
def test_single_equals_batch_on_every_bundled_scene(path):
    scp = SlidingControlPoints.from_scene(Scene.load(path))
    rng = np.random.default_rng(7)
    heads = np.concatenate([rng.uniform(0.0, scp.path_length, 300), _special_lengths(scp)])
    _assert_single_matches_batch(scp, heads)
    _assert_follow_agrees(scp, heads[::7])


@pytest.mark.parametrize("path", SCENES, ids=lambda p: pathlib.Path(p).stem)
def test_the_followers_body_is_the_solvers(path):
    scene = Scene.load(path)
    model = FollowerModel.from_scene(scene)
    scp = model.solver
    heads = np.concatenate(
        [np.random.default_rng(3).uniform(0.0, scp.path_length, 60), _special_lengths(scp)]
    )
    batch = scp.follow(heads)
    for h, expected in zip(heads.tolist(), batch, strict=True):
        assert np.abs(model.joints(h) - expected).max() <= AGREE_MM
    assert np.abs(model.joints_batch(heads) - batch).max() <= AGREE_MM


def test_feeder_answers_are_equal_bit_for_bit():
    """No drum: single is batch's arithmetic operation for operation."""
    path = next(p for p in SCENES if "feeder" in p)
    scp = SlidingControlPoints.from_scene(Scene.load(path))
    heads = np.concatenate(
        [np.random.default_rng(1).uniform(0.0, scp.path_length, 200), _special_lengths(scp)]
    )
    batch = scp.query().batch(heads)
    for i, h in enumerate(heads.tolist()):
        one = scp.query().single(h)
        if one is not None:
            assert np.array_equal(one, batch.joints[i])


@given(scp_problems(), st.lists(st.floats(0.0, 1.0), min_size=1, max_size=12))
def test_single_equals_batch_on_generated_scenes(scp, shares):
    heads = np.concatenate([np.array(shares) * scp.path_length, _special_lengths(scp)])
    _assert_single_matches_batch(scp, heads)


@given(scp_problems(), st.lists(st.floats(0.0, 1.0), min_size=2, max_size=8))
def test_one_length_is_answered_as_in_a_batch_bit_for_bit(scp, shares):
    """A lone length takes plain floats (Query._one_raw): the batch's taus and joints."""
    heads = np.concatenate([np.array(shares) * scp.path_length, _special_lengths(scp)])
    for raw in (True, False):
        query = scp.query(raw=raw)
        batch = query.batch(heads)
        for i, h in enumerate(heads.tolist()):
            one = query.batch(np.array([h]))
            np.testing.assert_array_equal(one.taus[0], batch.taus[i])
            np.testing.assert_array_equal(one.joints[0], batch.joints[i])
            assert one.valid[0] == batch.valid[i] and one.bad_joint[0] == batch.bad_joint[i]


ANSWER_FIELDS = [f.name for f in dataclasses.fields(windows.Answer)]


@contextlib.contextmanager
def _batch_elements(count: int) -> Iterator[None]:
    saved = windows.BATCH_ELEMENTS
    windows.BATCH_ELEMENTS = count
    try:
        yield
    finally:
        windows.BATCH_ELEMENTS = saved


def _assert_parts_are_the_whole(query: windows.Query, heads: np.ndarray) -> windows.Answer:
    """Parts of 64 lengths (the fewest), the last one ragged, against one part of all."""
    with _batch_elements(2**62):
        whole = query.batch(heads)
    with _batch_elements(1):
        assert len(query._parts(len(heads))) > 1
        parts = query.batch(heads)
    for name in ANSWER_FIELDS:
        np.testing.assert_array_equal(getattr(parts, name), getattr(whole, name), err_msg=name)
    return whole


@given(
    scp_problems(max_turn_deg=80.0), st.integers(0, 2**32 - 1), st.integers(65, 400), st.booleans()
)
def test_a_batch_answered_in_parts_is_the_batch_answered_whole(scp, seed, count, raw):
    """Each part's joints, taus, wound counts, drum rotations and verdicts are the whole's.

    Bit for bit, on shuffled lengths: a part that read its neighbour's rows, or
    wrote them, would differ.
    """
    rng = np.random.default_rng(seed)
    heads = np.concatenate([rng.uniform(0.0, scp.path_length, count), _special_lengths(scp)])
    _assert_parts_are_the_whole(scp.query(raw=raw), rng.permutation(heads))


def test_parts_of_a_batch_refuse_what_the_whole_refuses():
    """At a sharp corner, where some lengths have no exact configuration."""
    scp = _corner(105.0, 300.0, 300.0, 0.0)
    heads = np.random.default_rng(5).permutation(np.linspace(0.0, scp.path_length, 301))
    whole = _assert_parts_are_the_whole(scp.query(), heads)
    assert 0 < whole.valid.sum() < len(heads)


@given(scp_problems(), st.lists(st.floats(-0.01, 1.01), min_size=1, max_size=6))
def test_follow_scalar_equals_follow_array_on_generated_scenes(scp, shares):
    _assert_follow_agrees(scp, np.array(shares) * scp.path_length)


@given(scp_problems(), st.integers(0, 10**6))
def test_with_path_solvers_keep_their_own_tables(scp, cut):
    """An edited solver answers with its own path length and tables, not its parent's."""
    scp.follow(0.0)  # build the parent's windows and query
    keep = 2 + cut % (len(scp.path) - 1)  # a prefix of 2 .. K points
    edited = scp.with_path(scp.path[:keep])
    fresh = SlidingControlPoints(
        scp.base_points, scp.path[:keep], scp.link_length, drum=scp.drum, robot=scp.robot
    )
    assert edited.path_length == fresh.path_length
    heads = np.linspace(0.0, fresh.path_length, 9)
    _assert_single_matches_batch(edited, heads)
    for h in heads.tolist():
        a, b = edited.query().single(h), fresh.query().single(h)
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            assert np.abs(a - b).max() <= AGREE_MM
    with pytest.raises(SolverError):
        edited.follow(fresh.path_length * 1.01 + 1.0)


# -- violations ---------------------------------------------------------------------------


def _reference_nearest(scp: SlidingControlPoints, window: int, point: int) -> int:
    """describe_window_point's former argmin over the whole control sequence."""
    n, big_l = scp.n_links, scp.link_length
    x = float(scp.windows().x_start[window]) - (n - point) * big_l
    steps = np.linalg.norm(np.diff(scp.path, axis=0), axis=1)
    arcs = np.concatenate([np.arange(-n, 0) * big_l, [0.0], np.cumsum(steps)])
    return int(np.argmin(np.abs(arcs - x)))


@given(scp_problems(), st.data())
def test_the_blamed_control_point_is_the_nearest(scp, data):
    m, n = scp.n_windows, scp.n_links
    windows = data.draw(st.lists(st.integers(0, m - 1), min_size=1, max_size=20))
    points = data.draw(
        st.lists(st.integers(0, n + 1), min_size=len(windows), max_size=len(windows))
    )
    near = scp._nearest_points(np.array(windows), np.array(points), raw=False)
    for w, p, got in zip(windows, points, near.tolist(), strict=True):
        assert got == _reference_nearest(scp, w, p)
        name, index, control_point = scp.describe_window_point(w, p)
        if got < n:
            assert (name, index, control_point) == (f"base point {got}", got, None)
        else:
            assert (name, index, control_point) == (
                f"path control point {got - n}",
                got - n,
                got - n,
            )


def _reference_violations(scp: SlidingControlPoints, sol, raw: bool) -> list[Violation]:
    """The former one-violation-at-a-time description (texts, fields and order)."""
    h = sol.head_lengths
    inside = validate_lengths(h, scp.path_length)
    res = scp.query(raw=raw).batch(np.clip(np.where(inside, h, 0.0), 0.0, scp.path_length))
    joint_limit = scp.robot.joint_limit if scp.robot else math.radians(30.0)
    plan_limit = scp.robot.planning_limit if scp.robot else joint_limit
    n = scp.n_links
    tol, half = ANGLE_TOL, WORKING_RANGE_HALF_WIDTH

    def describe(window: int, point: int) -> tuple[str, int, int | None]:
        i = _reference_nearest(scp, window, point)
        if i < n:
            return f"base point {i}", i, None
        return f"path control point {i - n}", i - n, i - n

    out = [
        Violation("out_of_range", float(h[t]), "head", -1, float(h[t]), scp.path_length)
        for t in np.flatnonzero(~inside)
    ]
    for t in np.flatnonzero(inside & ~res.valid):
        j = int(res.bad_joint[t])
        where, idx, point = describe(int(res.window[t]), j + 1)
        out.append(
            Violation(
                "off_control_line",
                float(h[t]),
                f"joint {j} near {where}",
                idx,
                float(res.taus[t, j]),
                1.0,
                control_point=point,
            )
        )
    for t in np.flatnonzero(inside & ~res.drum_feasible):
        out.append(Violation("drum", float(h[t]), "drum", int(res.wound[t]), 0.0, 0.0))
    theta = sol.control_angles
    used = np.arange(n)[None, :] >= (0 if raw else res.wound[:, None])
    bad = inside[:, None] & used & (np.abs(theta - np.pi) > half + tol)
    for t, j in zip(*np.nonzero(bad), strict=True):
        where, idx, point = describe(int(res.window[t]), int(j) + 1)
        out.append(
            Violation(
                "control_angle",
                float(h[t]),
                where,
                idx,
                math.degrees(theta[t, j]),
                math.degrees(half),
                control_point=point,
            )
        )
    gamma = sol.planning_angles
    for t, j in zip(*np.nonzero(inside[:, None] & (gamma > plan_limit + tol)), strict=True):
        out.append(
            Violation(
                "planning_angle",
                float(h[t]),
                f"joint {j + 1}",
                int(j) + 1,
                math.degrees(gamma[t, j]),
                math.degrees(plan_limit),
            )
        )
    over = np.abs(sol.joint_angles).max(axis=2)
    if raw:
        over[:, 0] = 0.0
    for t, j in zip(*np.nonzero(inside[:, None] & (over > joint_limit + tol)), strict=True):
        out.append(
            Violation(
                "joint_angle",
                float(h[t]),
                f"joint {j}",
                int(j),
                math.degrees(over[t, j]),
                math.degrees(joint_limit),
            )
        )
    out.sort(key=lambda v: v.head_length)
    return out


def _same(a: list[Violation], b: list[Violation]) -> None:
    assert [repr(v) for v in a] == [repr(v) for v in b]  # repr: NaN head lengths compare
    assert [type(v.index) for v in a] == [type(v.index) for v in b]
    assert [str(v) for v in a] == [str(v) for v in b]


@given(
    scp_problems(max_turn_deg=80.0),
    st.lists(st.floats(-0.05, 1.05), min_size=1, max_size=40),
    st.booleans(),
)
def test_violations_equal_the_one_at_a_time_description(scp, shares, raw):
    h = np.array(shares) * scp.path_length
    sol = scp.solve(h, raw=raw)
    _same(sol.violations, _reference_violations(scp, sol, raw))


def _corner(turn_deg: float, first: float, second: float, lift: float) -> SlidingControlPoints:
    """A straight feeder, then a path turning sharply at path control point 1."""
    base = np.array([[x, 0.0, 0.0] for x in range(0, 500, 100)], float)
    corner = base[-1] + np.array([first, 0.0, 0.0])
    turn = math.radians(turn_deg)
    away = np.array([math.cos(turn), math.sin(turn), lift])
    path = np.vstack([base[-1], corner, corner + second * away / np.linalg.norm(away)])
    return SlidingControlPoints(base, path, 100.0)


@given(
    st.floats(60.0, 175.0),
    st.floats(30.0, 600.0),
    st.floats(30.0, 600.0),
    st.floats(-0.5, 0.5),
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=30),
    st.booleans(),
)
def test_sharp_corners_agree_everywhere(turn_deg, first, second, lift, shares, raw):
    """Where no exact configuration exists: refused alike, and described as before."""
    scp = _corner(turn_deg, first, second, lift)
    h = np.concatenate([np.array(shares) * scp.path_length, _special_lengths(scp)])
    sol = scp.solve(h, raw=raw)
    _same(sol.violations, _reference_violations(scp, sol, raw))
    _assert_single_matches_batch(scp, h)
    _assert_follow_agrees(scp, h[::5])


def test_a_sharp_corner_has_off_control_line_violations():
    """The corner test above does reach the kinds the generated scenes rarely break."""
    scp = _corner(105.0, 300.0, 300.0, 0.0)
    sol = scp.solve(np.linspace(0.0, scp.path_length, 80))
    assert {"off_control_line", "control_angle"} <= {v.kind for v in sol.violations}
    _same(sol.violations, _reference_violations(scp, sol, False))


@pytest.mark.parametrize("path", SCENES, ids=lambda p: pathlib.Path(p).stem)
def test_violations_on_bundled_scenes_equal_the_reference(path):
    scp = SlidingControlPoints.from_scene(Scene.load(path))
    top = scp.path_length
    h = np.concatenate(
        [np.random.default_rng(5).uniform(-0.05 * top, 1.05 * top, 800), [np.nan, np.inf, 0.0]]
    )
    h = np.concatenate([h, h[:50]])  # repeated lengths: the stable order within one length
    for raw in (False, True):
        sol = scp.solve(h, raw=raw)
        _same(sol.violations, _reference_violations(scp, sol, raw))


def test_violations_are_described_once_from_what_solve_found():
    scp = SlidingControlPoints.from_scene(Scene.load(scdm.demo_scene_path()))
    h = np.linspace(0.0, scp.path_length, 50)
    expected = scp.solve(h).violations
    sol = scp.solve(h)
    # Edits of the caller's lengths or of the solution's arrays before the first read
    # change nothing: solve() kept its own copies of what it found.
    h[:] = 1.0
    for array in (sol.head_lengths, sol.control_angles, sol.planning_angles, sol.joint_angles):
        array[...] = 0.0
    assert expected and sol.violations == expected
    assert sol.violations is sol.violations
    assert "_describe" not in repr(sol)


@given(
    st.sampled_from(["out_of_range", "control_angle", "drum"]),
    st.floats(allow_nan=False),
    st.text(max_size=8),
    st.integers(-5, 5),
    st.floats(allow_nan=False),
    st.floats(allow_nan=False),
    st.one_of(st.none(), st.integers(0, 9)),
)
def test_fast_violation_is_the_dataclass(kind, h, where, index, value, limit, point):
    fast = _violation(kind, h, where, index, value, limit, point)
    made = Violation(kind, h, where, index, value, limit, point)
    assert type(fast) is Violation
    assert fast == made and hash(fast) == hash(made) and repr(fast) == repr(made)
    assert dataclasses.astuple(fast) == dataclasses.astuple(made)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.kind = "drum"  # type: ignore[misc]


# -- inverse kinematics ------------------------------------------------------------------


def _random_frames(rng: np.random.Generator, count: int) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(count, 3, 3)))
    return q * np.sign(np.linalg.det(q))[:, None, None]


@given(st.integers(0, 2**32 - 1), st.integers(1, 9), st.integers(1, 7))
def test_inverse_kinematics_equals_the_matrix_loop(seed, n, count):
    rng = np.random.default_rng(seed)
    links = rng.normal(size=(count, n, 3))
    # A degenerate link: along the frame's z, where alpha is undefined (0 by arctan2(0, 0)).
    links[0, 0] = [0.0, 0.0, rng.uniform(0.1, 2.0)]
    points = np.concatenate([rng.normal(size=(count, 1, 3)), links], axis=1).cumsum(axis=1)
    frames = _random_frames(rng, count)
    frames[0] = np.eye(3)
    got = inverse_kinematics(points, base_rotation=frames)
    assert got.shape == (count, n, 2)
    assert np.abs(got - former_ik(points, base_rotation=frames)).max() < 1e-12
    # Unbatched, and two leading axes with one shared frame.
    one = inverse_kinematics(points[0], base_rotation=frames[0])
    assert np.abs(one - former_ik(points[0], base_rotation=frames[0])).max() < 1e-12
    grid = np.stack([points, points[::-1]])
    assert inverse_kinematics(grid, base_rotation=frames[0]).shape == (2, count, n, 2)
    assert (
        np.abs(
            inverse_kinematics(grid, base_rotation=frames[0])
            - former_ik(grid, base_rotation=frames[0])
        ).max()
        < 1e-12
    )
