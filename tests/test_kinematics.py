"""Forward and inverse kinematics, Eqs. (1)-(3), and the relation of Eq. (11)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from scdm import DrumBase, Robot
from scdm.model import forward_kinematics, inverse_kinematics, planning_angles_from_joints
from scdm.model.kinematics import frame_from_direction, rot_y, rot_z

angle_arrays = arrays(
    float, st.tuples(st.integers(1, 20), st.just(2)), elements=st.floats(-1.2, 1.2)
)


@given(angle_arrays)
def test_fk_then_ik_returns_the_angles(angles):
    frame = frame_from_direction(np.array([1.0, 0.2, 0.1]), np.array([0.0, 0.0, 1.0]))
    pts = forward_kinematics(
        angles, base_position=np.zeros(3), base_rotation=frame, link_length=200.0
    )
    assert np.allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), 200.0)
    assert np.allclose(inverse_kinematics(pts, base_rotation=frame), angles, atol=1e-9)


@given(angle_arrays)
def test_ik_then_fk_reproduces_the_points(angles):
    frame = np.eye(3)
    pts = forward_kinematics(
        angles, base_position=np.array([5.0, -3, 2]), base_rotation=frame, link_length=150.0
    )
    again = forward_kinematics(
        inverse_kinematics(pts, base_rotation=frame),
        base_position=pts[0],
        base_rotation=frame,
        link_length=150.0,
    )
    assert np.abs(again - pts).max() < 1e-9


@given(angle_arrays)
def test_eq11_cos_alpha_cos_beta_is_cos_gamma(angles):
    pts = forward_kinematics(
        angles, base_position=np.zeros(3), base_rotation=np.eye(3), link_length=1.0
    )
    gamma = planning_angles_from_joints(pts)
    a, b = angles[1:, 0], angles[1:, 1]
    assert np.allclose(np.cos(a) * np.cos(b), np.cos(gamma), atol=1e-12)
    assert (np.maximum(abs(a), abs(b)) <= gamma + 1e-9).all()


def test_batched_kinematics_match_one_by_one(rng):
    angles = rng.uniform(-0.5, 0.5, (7, 12, 2))
    batch = forward_kinematics(
        angles, base_position=np.zeros(3), base_rotation=np.eye(3), link_length=1.0
    )
    for t in range(7):
        one = forward_kinematics(
            angles[t], base_position=np.zeros(3), base_rotation=np.eye(3), link_length=1.0
        )
        assert np.allclose(batch[t], one)


def test_a_joint_wound_on_the_demo_drum_bends_27_55_degrees():
    drum = DrumBase(np.array([0.0, -92, 557]), 420.0, np.array([0.0, 1, 0]))
    robot = Robot(n_links=12, link_length=200.0, link_diameter=40.0, base=drum)
    start = np.array([-209.10185069, -92.0, 921.24773992])
    base = robot.base_points(start)
    assert np.allclose(np.linalg.norm(np.diff(base, axis=0), axis=1), 200.0, atol=1e-9)
    angles = inverse_kinematics(base, base_rotation=robot.initial_tail_frame(base))
    assert np.allclose(angles[:, 0], 0.0, atol=1e-9)
    assert np.allclose(np.degrees(angles[:, 1]), 2 * math.degrees(math.asin(200 / 840)))
    assert abs(np.degrees(angles[0, 1]) - 27.55) < 0.005


# --- The former link-by-link loops, kept as the oracles ---------------------------------------
# forward_kinematics and inverse_kinematics before they built every joint's rotations at once
# (git: scdm/model/kinematics.py at c114e1c), verbatim.


def _former_forward_kinematics(
    angles: np.ndarray,
    *,
    base_position: np.ndarray,
    base_rotation: np.ndarray,
    link_length: float,
) -> np.ndarray:
    angles = np.asarray(angles, dtype=float)
    frame = np.broadcast_to(base_rotation, angles.shape[:-2] + (3, 3))
    point = np.broadcast_to(base_position, angles.shape[:-2] + (3,))
    points = [point]
    for i in range(angles.shape[-2]):
        frame = frame @ rot_z(angles[..., i, 0]) @ rot_y(angles[..., i, 1])
        point = point + link_length * frame[..., :, 0]
        points.append(point)
    return np.stack(points, axis=-2)


def _former_inverse_kinematics(points: np.ndarray, *, base_rotation: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    frame = np.broadcast_to(base_rotation, points.shape[:-2] + (3, 3))
    out = np.empty(points.shape[:-2] + (points.shape[-2] - 1, 2))
    for i in range(points.shape[-2] - 1):
        d = points[..., i + 1, :] - points[..., i, :]
        p = np.einsum("...ji,...j->...i", frame, d)
        alpha = np.arctan2(p[..., 1], p[..., 0])
        beta = np.arctan2(-p[..., 2], np.hypot(p[..., 0], p[..., 1]))
        out[..., i, 0], out[..., i, 1] = alpha, beta
        frame = frame @ rot_z(alpha) @ rot_y(beta)
    return out


def _random_frames(rng: np.random.Generator, lead: tuple[int, ...]) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=lead + (3, 3)))
    return q * np.sign(np.linalg.det(q))[..., None, None]  # proper rotations


@given(
    n=st.one_of(st.integers(1, 20), st.integers(21, 200)),
    lead=st.sampled_from([(), (1,), (3,), (2, 3)]),
    per_pose_base=st.booleans(),
    seed=st.integers(0, 2**31),
    length=st.floats(1.0, 500.0),
)
def test_kinematics_equal_the_former_loops(
    n: int, lead: tuple[int, ...], per_pose_base: bool, seed: int, length: float
) -> None:
    """Forward: bit for bit in practice, asserted to 1e-12 mm; inverse: to 1e-12 N rad."""
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-1.2, 1.2, lead + (n, 2))
    base_lead = lead if per_pose_base else ()
    rotation = _random_frames(rng, base_lead)
    position = rng.uniform(-1000.0, 1000.0, base_lead + (3,))
    kwargs = {"base_position": position, "base_rotation": rotation, "link_length": length}
    points = forward_kinematics(angles, **kwargs)
    expected = _former_forward_kinematics(angles, **kwargs)
    assert points.shape == expected.shape == lead + (n + 1, 3)
    np.testing.assert_allclose(points, expected, rtol=0.0, atol=1e-12)
    noisy = points + rng.normal(0.0, 1.0, points.shape)  # links of any length, as the solver's
    got = inverse_kinematics(noisy, base_rotation=rotation)
    # The frame is advanced by columns, its cos and sin taken from the link rather than
    # from the angles: rounding differs by an ulp per link and chains along the N links
    # (noisy links as short as the noise amplify it), a few 1e-12 rad at N = 200.
    np.testing.assert_allclose(
        got, _former_inverse_kinematics(noisy, base_rotation=rotation), rtol=0.0, atol=1e-12 * n
    )


@given(
    arrays(float, st.tuples(st.integers(1, 30), st.just(3)), elements=st.floats(-500, 500)),
    st.sampled_from([(1.0, 0.2, 0.1), (0.0, 0.0, 1.0), (-0.3, 1.0, -0.7)]),
)
def test_one_pose_is_solved_as_in_a_batch(steps, direction):
    """One pose takes a plain-float path (the drag frame's, the control period's); it gives the
    batch's angles, links along the frame's z and links of zero length included."""
    steps[::4] = 0.0  # links of zero length
    steps[1::5, :2] = 0.0  # links along z
    points = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    frame = frame_from_direction(np.array(direction), np.array([0.0, 1.0, 0.0]))
    batch = inverse_kinematics(np.stack([points, points[::-1]]), base_rotation=frame)
    one = inverse_kinematics(points, base_rotation=frame)
    assert one.shape == (len(points) - 1, 2)
    np.testing.assert_allclose(one, batch[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        inverse_kinematics(points[None], base_rotation=frame[None])[0], batch[0], rtol=0, atol=1e-15
    )
