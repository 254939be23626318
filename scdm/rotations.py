"""Rotation matrices and frames: the geometric primitives every stage uses.

Pure numpy, vectorised over leading axes. Imports only :mod:`scdm.tolerances`.
"""

from __future__ import annotations

import numpy as np

from scdm.tolerances import ANGLE_TOL


def rot_z(angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about Z for an array of angles (...,) -> (..., 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def rot_y(angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about Y for an array of angles (...,) -> (..., 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack(
        [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2
    )


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about a fixed unit ``axis`` (Rodrigues' formula)."""
    angle = np.asarray(angle, dtype=float)
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def frame_from_direction(x_axis: np.ndarray, y_hint: np.ndarray) -> np.ndarray:
    """A right-handed frame (columns x, y, z): X along ``x_axis``, Y nearest ``y_hint``."""
    x = x_axis / np.linalg.norm(x_axis)
    y = y_hint - np.dot(y_hint, x) * x
    if np.linalg.norm(y) < ANGLE_TOL * np.linalg.norm(y_hint):
        y = np.cross(x, [0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.cross(x, [0.0, 1.0, 0.0])
    y = y / np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


__all__ = ["axis_angle_matrix", "frame_from_direction", "rot_y", "rot_z"]
