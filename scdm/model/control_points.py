"""The control-point model of Section III-A: control angles and the coefficient recursion.

Joint points are interpolated on control lines (Eq. 4). Neighbouring
interpolation coefficients are tied together by the requirement that every
link is exactly ``L`` long (Eq. 6), which gives the recursion of Eq. (7).
All functions are vectorised: they accept arrays of any matching shape.
"""

from __future__ import annotations

import numpy as np

from scdm.tolerances import LENGTH_RTOL, ROUNDING_RTOL

WORKING_RANGE_HALF_WIDTH = np.pi / 6
"""Half width of the control angles' working range, pi +- pi/6 (Section V-A)."""


def tau_next(tau: np.ndarray | float, cos_theta: np.ndarray | float) -> np.ndarray:
    """Head-ward recursion, Eq. (7): tau_{i+1} from tau_i and cos(theta_i).

    Eq. (7) depends on theta only through cos(theta), so the case split of
    Eq. (5) does not matter here.
    """
    tau = np.asarray(tau, dtype=float)
    a = (1.0 - tau) * cos_theta
    return a + np.sqrt(2.0 * tau - tau * tau + a * a)


def tau_prev(tau: np.ndarray | float, cos_theta: np.ndarray | float) -> np.ndarray:
    """Tail-ward recursion: tau_i from tau_{i+1} (NOTES: tau_j = 1 - f(1 - tau_{j+1}, theta_j)).

    This is Eq. (7) solved in the other direction, simplified with
    ``2x - x^2 = 1 - (1 - x)^2`` so it costs one square root.
    """
    tau = np.asarray(tau, dtype=float)
    return 1.0 - tau * cos_theta - np.sqrt(1.0 - tau * tau * (1.0 - cos_theta * cos_theta))


def dtau_next(tau: np.ndarray | float, cos_theta: np.ndarray | float) -> np.ndarray:
    """Derivative of Eq. (7) with respect to tau_i, Eq. (8)."""
    tau = np.asarray(tau, dtype=float)
    a = (1.0 - tau) * cos_theta
    root = np.sqrt(2.0 * tau - tau * tau + a * a)
    return -cos_theta - (1.0 - tau) * (cos_theta * cos_theta - 1.0) / root


def dtau_zero(theta: np.ndarray | float) -> np.ndarray:
    """The zero of Eq. (8), Eq. (9): tau_i0 = 1 - cos(theta)/|sin(theta)| (>= 1 when valid)."""
    theta = np.asarray(theta, dtype=float)
    return 1.0 - np.cos(theta) / np.abs(np.sin(theta))


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / n


def cos_control_angles(points: np.ndarray) -> np.ndarray:
    """cos(theta_i) at every interior point of polylines ``points`` (..., K, 3) -> (..., K-2).

    theta_i is the angle at C_{i+1} between C_{i+1}C_i and C_{i+1}C_{i+2}.
    """
    a = _unit(points[..., :-2, :] - points[..., 1:-1, :])
    b = _unit(points[..., 2:, :] - points[..., 1:-1, :])
    return np.clip(np.einsum("...i,...i->...", a, b), -1.0, 1.0)


def control_angles(points: np.ndarray) -> np.ndarray:
    """Control angles of Eq. (5), including its case split, for polylines (..., K, 3).

    Returns (..., K-2) angles in [0, 2 pi). The branch is chosen by the sign of
    n_i . n_{i+1}, the normals of the planes (C_i, C_{i+1}, C_{i+2}) and
    (C_{i+1}, C_{i+2}, C_{i+3}); the last angle has no following plane and
    uses the first branch (theta <= pi). Collinear neighbours (a zero normal)
    also take the first branch.
    """
    base = np.arccos(cos_control_angles(points))
    lines = points[..., 1:, :] - points[..., :-1, :]
    normals = np.cross(lines[..., :-1, :], lines[..., 1:, :])
    dots = np.einsum("...i,...i->...", normals[..., :-1, :], normals[..., 1:, :])
    second = np.concatenate([dots >= 0.0, np.zeros(dots.shape[:-1] + (1,), bool)], axis=-1)
    # A zero normal means a straight line: both branches coincide at theta = pi.
    second &= np.concatenate([dots != 0.0, np.zeros(dots.shape[:-1] + (1,), bool)], axis=-1)
    return np.where(second, 2.0 * np.pi - base, base)


def split_path(points: np.ndarray, link_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip long control lines (Fig. 3b): split every line longer than L every L from its start.

    The remainder, if any, is the last (shorter) unit; it is padded later by
    Algorithm 2. A remainder below 1e-9 L is dropped so that a line of
    exactly k L gives k units.

    Args:
        points: (K, 3) path control points, path[0] first.
        link_length: L.

    Returns:
        ``(split, source)``: the (M + 1, 3) split points, and for each of them
        the index of the original control line it lies on (the point's own
        index in ``points`` for original points is ``source`` of the next line).
    """
    seg = points[1:] - points[:-1]
    length = np.linalg.norm(seg, axis=1)
    n_full = np.floor(length / link_length * (1.0 + ROUNDING_RTOL)).astype(int)
    remainder = length - n_full * link_length
    has_rest = remainder > LENGTH_RTOL * link_length
    n_units = np.maximum(n_full + has_rest, 1)
    line = np.repeat(np.arange(len(seg)), n_units)
    start = np.cumsum(n_units) - n_units
    step = np.arange(len(line)) - start[line] + 1  # 1..n_units within each line
    dist = np.minimum(step * link_length, length[line])
    direction = seg[line] / length[line, None]
    split = points[line] + direction * dist[:, None]
    is_end = step == n_units[line]
    split[is_end] = points[line[is_end] + 1]  # original points stay bit-exact
    return np.vstack([points[:1], split]), np.concatenate([[0], line])
