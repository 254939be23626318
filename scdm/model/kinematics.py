"""Forward and inverse kinematics of the orthogonal-joint chain, Eqs. (1)-(3).

Each link frame follows its predecessor by ``Rot(Z, alpha) Rot(Y, beta)
Trans(X, L)`` (Eq. 1). A link's direction in its parent frame is therefore
``(cos a cos b, sin a cos b, -sin b)``, which Eq. (3) inverts. Both
directions are vectorised over any leading (time) axes; the loop runs over
links only.
"""

from __future__ import annotations

import math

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
    with a handful of whole-array operations each (vectorised over the leading
    axes, the frame's columns kept as (3, T) arrays); the results equal the
    former matrix loop's to a few 1e-16 rad.

    Args:
        points: (..., N + 1, 3) joint points, tail first.
        base_rotation: (..., 3, 3) tail frame T_1.

    Returns:
        (..., N, 2) joint angles (alpha, beta) in radians.
    """
    points = np.asarray(points, dtype=float)
    lead, n = points.shape[:-2], points.shape[-2] - 1
    count = int(np.prod(lead, dtype=int))
    if count == 1:  # one pose (a drag frame, a control period): plain floats, 10x faster
        rotation = np.asarray(base_rotation, dtype=float).reshape(3, 3)
        return _one_pose(points.reshape(n + 1, 3), rotation).reshape(lead + (n, 2))
    # Component-major storage: link i's direction and the frame's columns are (3, T)
    # arrays, so each link costs a few whole-array operations rather than (T, 3, 3)
    # matrix products (which were most of solve()'s time).
    flat = np.ascontiguousarray(points.reshape(count, n + 1, 3).transpose(1, 2, 0))
    links = flat[1:] - flat[:-1]  # (N, 3, T)
    frame = np.broadcast_to(np.asarray(base_rotation, dtype=float), lead + (3, 3))
    frame = np.ascontiguousarray(frame.reshape(count, 3, 3).transpose(2, 1, 0))
    fx, fy, fz = frame[0], frame[1], frame[2]  # (component, T) each
    out = np.empty((n, 2, count))
    for i in range(n):
        d = links[i]
        # frame^T d, Eq. (2)
        px = fx[0] * d[0] + fx[1] * d[1] + fx[2] * d[2]
        py = fy[0] * d[0] + fy[1] * d[1] + fy[2] * d[2]
        pz = fz[0] * d[0] + fz[1] * d[1] + fz[2] * d[2]
        horizontal = np.sqrt(px * px + py * py)
        out[i, 0] = np.arctan2(py, px)  # Eq. (3)
        out[i, 1] = np.arctan2(-pz, horizontal)
        # cos and sin of alpha and beta straight from p (numpy's cos and sin cost ten
        # arctan2s); a link along z (or of zero length) has alpha = 0 (beta = 0), as
        # arctan2(0, 0) gives.
        radial = np.sqrt(horizontal * horizontal + pz * pz)
        along = horizontal > 0.0
        inv_h = 1.0 / np.where(along, horizontal, 1.0)
        ca, sa = np.where(along, px * inv_h, 1.0), py * inv_h
        some = radial > 0.0
        inv_r = 1.0 / np.where(some, radial, 1.0)
        cb, sb = np.where(some, horizontal * inv_r, 1.0), -pz * inv_r
        # T_{i+1} = T_i Rot(Z, alpha) Rot(Y, beta), column by column (Eq. 1): with
        # u = ca x + sa y, the new axes are (cb u - sb z, ca y - sa x, sb u + cb z).
        u = ca * fx + sa * fy
        fx, fy, fz = cb * u - sb * fz, ca * fy - sa * fx, sb * u + cb * fz
    return out.transpose(2, 0, 1).reshape(lead + (n, 2))


def _one_pose(points: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """:func:`inverse_kinematics` of one pose, the same arithmetic on Python floats.

    Each link's frame depends on the one before, so one pose is a chain of
    scalar steps; numpy's per-call cost on arrays of one element was most of
    a single pose's time (4 ms at 100 links).
    """
    atan2, sqrt = math.atan2, math.sqrt
    p = points.tolist()
    f = rotation.T.tolist()  # the frame's columns x, y, z
    x0, x1, x2 = f[0]
    y0, y1, y2 = f[1]
    z0, z1, z2 = f[2]
    out = []
    for i in range(len(p) - 1):
        a, b = p[i], p[i + 1]
        d0, d1, d2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        px = x0 * d0 + x1 * d1 + x2 * d2  # frame^T d, Eq. (2)
        py = y0 * d0 + y1 * d1 + y2 * d2
        pz = z0 * d0 + z1 * d1 + z2 * d2
        horizontal = sqrt(px * px + py * py)
        out.append((atan2(py, px), atan2(-pz, horizontal)))  # Eq. (3)
        radial = sqrt(horizontal * horizontal + pz * pz)
        inv_h = 1.0 / horizontal if horizontal > 0.0 else 1.0
        ca, sa = (px * inv_h if horizontal > 0.0 else 1.0), py * inv_h
        inv_r = 1.0 / radial if radial > 0.0 else 1.0
        cb, sb = (horizontal * inv_r if radial > 0.0 else 1.0), -pz * inv_r
        # T_{i+1} = T_i Rot(Z, alpha) Rot(Y, beta), as in the vectorised loop (Eq. 1).
        u0, u1, u2 = ca * x0 + sa * y0, ca * x1 + sa * y1, ca * x2 + sa * y2
        x0, x1, x2, y0, y1, y2, z0, z1, z2 = (
            cb * u0 - sb * z0,
            cb * u1 - sb * z1,
            cb * u2 - sb * z2,
            ca * y0 - sa * x0,
            ca * y1 - sa * x1,
            ca * y2 - sa * x2,
            sb * u0 + cb * z0,
            sb * u1 + cb * z1,
            sb * u2 + cb * z2,
        )
    return np.array(out, dtype=float).reshape(len(p) - 1, 2)


__all__ = [
    "axis_angle_matrix",
    "forward_kinematics",
    "frame_from_direction",
    "inverse_kinematics",
    "rot_y",
    "rot_z",
]
