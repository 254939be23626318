"""The executed body: a continuous, exact, causal exit hand-over, and a region that holds it."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from scdm import DrumBase, SlidingControlPoints
from scdm.safety import ControlRegion, check_body_in_region
from tests._strategies import scp_problems


def _sweep(scp: SlidingControlPoints, step_links: float = 0.0025) -> np.ndarray:
    """Head lengths over the whole path, 0.5 mm apart for 200 mm links."""
    count = int(np.ceil(scp.path_length / (step_links * scp.link_length))) + 1
    return np.linspace(0.0, scp.path_length, max(count, 2))


@given(scp_problems(base="drum", max_lines=14))
def test_no_joint_moves_more_than_five_times_the_head(scp):
    h = _sweep(scp)
    joints = scp.follow(h)
    moves = np.linalg.norm(np.diff(joints, axis=0), axis=2).max(axis=1)
    assert (moves <= 5.0 * np.diff(h)).all()


@given(scp_problems(base="drum", max_lines=14))
def test_wound_joints_are_on_the_circle_one_chord_apart(scp):
    sol = scp.solve(_sweep(scp, 0.05))
    drum, big_l = scp.drum, scp.link_length
    rel = sol.joints - drum.center
    axial = rel @ drum.axis
    radial = np.linalg.norm(rel - axial[..., None] * drum.axis, axis=-1)
    off_circle = np.hypot(axial, radial - drum.radius)
    wound = np.arange(scp.n_links + 1)[None, :] < sol.wound[:, None]
    assert (np.where(wound, off_circle, 0.0) <= 1e-9 * drum.radius).all()
    links = np.linalg.norm(np.diff(sol.joints, axis=1), axis=2)
    assert np.abs(links / big_l - 1.0).max() < 1e-9


@given(scp_problems(base="drum", max_lines=14))
def test_each_joint_leaves_the_drum_through_the_exit(scp):
    schedule = scp.query().schedule
    released = np.flatnonzero(np.isfinite(schedule.release))
    for j in released:
        joints = scp.follow(float(schedule.release[j]))
        assert np.linalg.norm(joints[j] - scp.path[0]) < 1e-6 * scp.link_length


@given(scp_problems(base="drum", max_lines=14))
def test_the_drum_rotation_follows_the_wound_body_continuously(scp):
    h = _sweep(scp, 0.01)
    sol = scp.solve(h)
    step = scp.drum.angle_step(scp.link_length)
    assert np.isfinite(sol.drum_rotation).all()
    # The tail slot started N steps from the exit; its angle is N step minus the rotation.
    assert (np.abs(np.diff(sol.drum_rotation)) <= 5.0 * np.diff(h) / scp.drum.radius).all()
    assert sol.drum_rotation.max() <= scp.n_links * step + 1e-9


@given(scp_problems(base="drum", max_lines=14))
def test_after_its_blend_every_free_joint_is_algorithm_2s(scp):
    h = _sweep(scp, 0.05)
    schedule = scp.query().schedule
    physical = scp.follow(h)
    raw = scp.follow(h, raw=True)
    settled = h[:, None] >= schedule.release[None, :] + schedule.blend
    settled[:, -1] = True  # the head is always Algorithm 2's (on the path at L_H)
    assert np.abs(np.where(settled[..., None], physical - raw, 0.0)).max() < 1e-9 * scp.link_length
    # While it blends, a joint is off Algorithm 2's by no more than the miss at its release.
    miss = np.linalg.norm(schedule.offset, axis=1)
    finite = np.isfinite(schedule.release)
    dev = np.linalg.norm(physical - raw, axis=2)
    free = (h[:, None] >= schedule.release[None, :]) & finite[None, :]
    bound = 2.0 * miss.max() + 1e-9 * scp.link_length
    assert (np.where(free, dev, 0.0) <= bound).all()


@given(scp_problems(max_lines=10), st.floats(0.05, 3.0), st.floats(-1.0, 1.0))
def test_a_point_appended_ahead_never_moves_the_body_behind_the_old_end(scp, step, turn):
    h = _sweep(scp, 0.05)
    before = scp.follow(h)
    path = scp.path
    direction = path[-1] - path[-2]
    sideways = np.cross(direction, [0.0, 0.0, 1.0]) + np.cross(direction, [0.0, 1.0, 0.0])
    new = path[-1] + step * scp.link_length * (
        direction / np.linalg.norm(direction) + 0.3 * turn * sideways / np.linalg.norm(sideways)
    )
    grown = SlidingControlPoints(
        scp.base_points, np.vstack([path, new]), scp.link_length, drum=scp.drum
    )
    assert np.abs(grown.follow(h) - before).max() < 1e-9 * scp.link_length


@settings(max_examples=40)
@given(scp_problems(max_lines=10), st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40))
def test_the_region_holds_every_link_the_solver_outputs(scp, where):
    # Lines of any length, drum and feeder: the region drawn and checked contains the body
    # at any head length, on and off every sample grid (random lengths, and a sweep).
    region = ControlRegion.holding(scp, diameter=scp.robot.link_diameter)
    h = np.concatenate([np.asarray(where) * scp.path_length, _sweep(scp, 0.013)])
    sol = scp.solve(h)
    report = check_body_in_region(sol.joints[sol.ok], region, diameter=scp.robot.link_diameter)
    assert report.all_inside, report.max_excess


def test_the_paper_region_alone_does_not_hold_the_body_on_short_lines():
    # The pieces are needed: without them the trail's corner cutting leaves the blocks.
    drum = DrumBase(np.zeros(3), 420.0, np.array([0.0, 1.0, 0.0]))
    base = drum.base_points(np.array([420.0, 0.0, 0.0]), 6, 200.0)
    steps = [60.0, 90.0, 130.0, 70.0, 150.0, 110.0, 80.0, 140.0]
    turns = np.radians([15.0, -12.0, 18.0, -15.0, 10.0, -18.0, 12.0, -10.0])
    path = [base[-1]]
    heading = base[-1] - base[-2]
    heading /= np.linalg.norm(heading)
    for step, turn in zip(steps, turns, strict=True):
        c, s = np.cos(turn), np.sin(turn)
        heading = np.array(
            [c * heading[0] + s * heading[2], heading[1], -s * heading[0] + c * heading[2]]
        )
        path.append(path[-1] + step * heading)
    scp = SlidingControlPoints(base, np.array(path), 200.0, drum=drum)
    joints = scp.follow(_sweep(scp, 0.01))
    paper = ControlRegion.from_points(scp.control_points, diameter=40.0)
    held = ControlRegion.holding(scp, diameter=40.0)
    assert check_body_in_region(joints, paper, diameter=40.0).max_excess > 1.0
    assert check_body_in_region(joints, held, diameter=40.0).all_inside
