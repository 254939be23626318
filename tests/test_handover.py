"""The exit hand-over (scdm.scp.handover): the physical body is continuous, exact and causal."""

from __future__ import annotations

import numpy as np
from _strategies import scp_problems
from hypothesis import given
from hypothesis import strategies as st

from scdm import SlidingControlPoints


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
