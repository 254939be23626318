"""Forward and inverse kinematics of the orthogonal-joint chain, Eqs. (1)-(3).

Each link frame follows its predecessor by ``Rot(Z, alpha) Rot(Y, beta)
Trans(X, L)`` (Eq. 1). A link's direction in its parent frame is therefore
``(cos a cos b, sin a cos b, -sin b)``, which Eq. (3) inverts. Both
directions are vectorised over any leading (time) axes; the loop runs over
links only.
"""

from __future__ import annotations

import numpy as np

from scdm.rotations import axis_angle_matrix, frame_from_direction, rot_y, rot_z


def _rotations(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Rot(Z, alpha)`` and ``Rot(Y, beta)`` (..., 3, 3) of (..., 2) angles, built at once.

    The same values as :func:`~scdm.rotations.rot_z` and :func:`~scdm.rotations.rot_y`
    (so products match theirs bit for bit), with a few array writes instead of stacks.
    """
    ca, sa = np.cos(angles[..., 0]), np.sin(angles[..., 0])
    cb, sb = np.cos(angles[..., 1]), np.sin(angles[..., 1])
    rz = np.zeros(angles.shape[:-1] + (3, 3))
    rz[..., 0, 0], rz[..., 0, 1], rz[..., 1, 0], rz[..., 1, 1] = ca, -sa, sa, ca
    rz[..., 2, 2] = 1.0
    ry = np.zeros(angles.shape[:-1] + (3, 3))
    ry[..., 0, 0], ry[..., 0, 2], ry[..., 2, 0], ry[..., 2, 2] = cb, sb, -sb, cb
    ry[..., 1, 1] = 1.0
    return rz, ry


def forward_kinematics(
    angles: np.ndarray,
    *,
    base_position: np.ndarray,
    base_rotation: np.ndarray,
    link_length: float,
) -> np.ndarray:
    """Joint points from joint angles, Eq. (1).

    Every joint's two rotations are built at once; the frames then accumulate
    with two matrix products per link (the only sequential part, in the order
    ``(T Rot(Z)) Rot(Y)`` of the former link-by-link loop, whose results these
    equal bit for bit), and the points are one cumulative sum of the links'
    X axes.

    Args:
        angles: (..., N, 2) pairs (alpha_i, beta_i) in radians, tail first.
        base_position: (..., 3) position of J_1, the tail joint.
        base_rotation: (..., 3, 3) frame T_1 at the tail; its X axis is the
            direction a straight first link would take.
        link_length: L.

    Returns:
        (..., N + 1, 3) joint points, tail first.
    """
    angles = np.asarray(angles, dtype=float)
    lead, n = angles.shape[:-2], angles.shape[-2]
    # Links first, so that each link's rotations and steps are contiguous blocks.
    rz, ry = _rotations(np.moveaxis(angles, -2, 0))
    frame = np.broadcast_to(np.asarray(base_rotation, dtype=float), lead + (3, 3))
    steps = np.empty((n + 1,) + lead + (3,))
    steps[0] = base_position
    for i in range(n):
        # T_{i+1} = T_i Rot(Z, alpha_i) Rot(Y, beta_i) Trans(X, L), Eq. (1).
        frame = frame @ rz[i] @ ry[i]
        steps[i + 1] = link_length * frame[..., :, 0]
    return np.moveaxis(np.cumsum(steps, axis=0), 0, -2)


def inverse_kinematics(points: np.ndarray, *, base_rotation: np.ndarray) -> np.ndarray:
    """Joint angles from joint points, Eqs. (2)-(3).

    The direction of link i expressed in frame T_i is ``p``; then
    ``alpha = atan2(p_y, p_x)`` and ``beta = atan2(-p_z, hypot(p_x, p_y))``,
    and the frame advances by ``Rot(Z, alpha) Rot(Y, beta)`` (no roll: the
    joints are orthogonal). Links need not be exactly L long; only their
    directions are used, so ``forward_kinematics(inverse_kinematics(J))``
    reproduces J exactly when every link is L long.

    Each frame depends on the angles before it, so links go one at a time, but
    with a handful of numpy calls each (vectorised over the leading axes); the
    results equal the former loop's bit for bit.

    Args:
        points: (..., N + 1, 3) joint points, tail first.
        base_rotation: (..., 3, 3) tail frame T_1.

    Returns:
        (..., N, 2) joint angles (alpha, beta) in radians.
    """
    points = np.asarray(points, dtype=float)
    lead, n = points.shape[:-2], points.shape[-2] - 1
    frame = np.broadcast_to(np.asarray(base_rotation, dtype=float), lead + (3, 3))
    links = np.moveaxis(points[..., 1:, :] - points[..., :-1, :], -2, 0)  # (N, ..., 3)
    out = np.empty((n,) + lead + (2,))
    for i in range(n):
        p = np.einsum("...ji,...j->...i", frame, links[i])  # frame^T d, Eq. (2)
        out[i, ..., 0] = np.arctan2(p[..., 1], p[..., 0])  # Eq. (3)
        out[i, ..., 1] = np.arctan2(-p[..., 2], np.hypot(p[..., 0], p[..., 1]))
        rz, ry = _rotations(out[i])
        frame = frame @ rz @ ry
    return np.moveaxis(out, 0, -2)


__all__ = [
    "axis_angle_matrix",
    "forward_kinematics",
    "frame_from_direction",
    "inverse_kinematics",
    "rot_y",
    "rot_z",
]
