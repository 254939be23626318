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


def forward_kinematics(
    angles: np.ndarray,
    *,
    base_position: np.ndarray,
    base_rotation: np.ndarray,
    link_length: float,
) -> np.ndarray:
    """Joint points from joint angles, Eq. (1).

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
    frame = np.broadcast_to(base_rotation, angles.shape[:-2] + (3, 3))
    point = np.broadcast_to(base_position, angles.shape[:-2] + (3,))
    points = [point]
    for i in range(angles.shape[-2]):
        frame = frame @ rot_z(angles[..., i, 0]) @ rot_y(angles[..., i, 1])
        point = point + link_length * frame[..., :, 0]
        points.append(point)
    return np.stack(points, axis=-2)


def inverse_kinematics(points: np.ndarray, *, base_rotation: np.ndarray) -> np.ndarray:
    """Joint angles from joint points, Eqs. (2)-(3).

    The direction of link i expressed in frame T_i is ``p``; then
    ``alpha = atan2(p_y, p_x)`` and ``beta = atan2(-p_z, hypot(p_x, p_y))``,
    and the frame advances by ``Rot(Z, alpha) Rot(Y, beta)`` (no roll: the
    joints are orthogonal). Links need not be exactly L long; only their
    directions are used, so ``forward_kinematics(inverse_kinematics(J))``
    reproduces J exactly when every link is L long.

    Args:
        points: (..., N + 1, 3) joint points, tail first.
        base_rotation: (..., 3, 3) tail frame T_1.

    Returns:
        (..., N, 2) joint angles (alpha, beta) in radians.
    """
    points = np.asarray(points, dtype=float)
    frame = np.broadcast_to(base_rotation, points.shape[:-2] + (3, 3))
    out = np.empty(points.shape[:-2] + (points.shape[-2] - 1, 2))
    for i in range(points.shape[-2] - 1):
        d = points[..., i + 1, :] - points[..., i, :]
        p = np.einsum("...ji,...j->...i", frame, d)  # frame^T d
        alpha = np.arctan2(p[..., 1], p[..., 0])
        beta = np.arctan2(-p[..., 2], np.hypot(p[..., 0], p[..., 1]))
        out[..., i, 0], out[..., i, 1] = alpha, beta
        frame = frame @ rot_z(alpha) @ rot_y(beta)
    return out


__all__ = [
    "axis_angle_matrix",
    "forward_kinematics",
    "frame_from_direction",
    "inverse_kinematics",
    "rot_y",
    "rot_z",
]
