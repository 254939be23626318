"""Cable-length model of the orthogonal-joint chain: lengths from joint angles and back.

Every segment (link) is bent by three cables that end on it, so the cables of
segment ``s`` run through joints ``0 .. s`` (tail first, as in Eq. 1). At a
joint the cable leaves a hole on the disc a distance ``h_before`` before the
joint centre (point ``a`` in the frame before the joint) and enters the hole
on the disc ``h_after`` after it (point ``b`` in the frame after the joint),
so the length it needs across that joint is ``|R(alpha, beta) b - a|`` with
``R = Rot(Z, alpha) Rot(Y, beta)``, the rotation of Eq. (1). Holes sit at
radius ``radius`` in the disc's Y-Z plane at angle ``phi`` from +Y towards +Z:
``(x, r cos phi, r sin phi)``.

Small-angle relation (first order in alpha, beta), derived from
``R b ~ b + (beta e_y + alpha e_z) x b``::

    l ~ h_before + h_after - r (alpha cos phi - beta sin phi)

so bending towards +Y (alpha > 0) shortens the cable at phi = 0, and bending
with beta > 0 (the link turns towards -Z) shortens the cable at phi = 270 deg.

The straight runs inside the links are constant and left out: a cable length
here is the sum of its joint crossings only, (s + 1)(h_before + h_after) for a
straight chain. Lengths are millimetres, angles radians unless named ``_deg``.
The drum rotation is one more actuator, numbered after the 3N cables.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import scipy.spatial

from scdm.errors import InputError, Problem
from scdm.scene.cable_geometry import (
    CABLES_PER_SEGMENT,
    CableGeometry,
    geometry_problems,
)

CHUNK_CROSSINGS = 2_000_000
"""Joint crossings computed at once (16 MB per intermediate array): bounds the memory of the
cable model, which is quadratic in the number of links per pose."""


def _crossing(
    alpha: np.ndarray, beta: np.ndarray, phi: np.ndarray, geometry: CableGeometry
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Length across one joint and its derivatives in alpha and beta (all broadcast)."""
    r, h1, h2 = geometry.radius, geometry.h_before, geometry.h_after
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    y, z = r * np.cos(phi), r * np.sin(phi)
    # R b with R = Rz(alpha) Ry(beta) and b = (h2, y, z); then v = R b - a, a = (-h1, y, z).
    bx = cb * h2 + sb * z
    bz = -sb * h2 + cb * z
    vx = ca * bx - sa * y + h1
    vy = sa * bx + ca * y - y
    vz = bz - z
    length = np.sqrt(vx * vx + vy * vy + vz * vz)
    # d(R b)/d alpha = (-(sa bx + ca y), ca bx - sa y, 0); d(R b)/d beta = Rz (dbx, 0, dbz).
    dvx_a, dvy_a = -(sa * bx + ca * y), ca * bx - sa * y
    dbx, dbz = -sb * h2 + cb * z, -cb * h2 - sb * z
    d_alpha = (vx * dvx_a + vy * dvy_a) / length
    d_beta = (vx * ca * dbx + vy * sa * dbx + vz * dbz) / length
    return length, d_alpha, d_beta


def _check_angles(joint_angles: np.ndarray) -> np.ndarray:
    angles = np.asarray(joint_angles, dtype=float)
    if angles.ndim < 2 or angles.shape[-1] != 2 or angles.shape[-2] < 1:
        raise InputError(Problem("joint_angles", f"expected shape (..., N, 2), got {angles.shape}"))
    return angles


def joint_angles_to_cable_lengths(
    joint_angles: np.ndarray, *, geometry: CableGeometry
) -> np.ndarray:
    """Cable lengths for joint angles.

    Args:
        joint_angles: (..., N, 2) pairs (alpha, beta), radians, tail first.
        geometry: cable geometry.

    Returns:
        (..., 3N) cable lengths (mm); cable ``3 s + k`` is hole k of segment s.
    """
    angles = _check_angles(joint_angles)
    n = angles.shape[-2]
    phi = geometry.hole_angles(n)  # (N_seg, 3)
    if geometry.stagger_deg == 0.0:
        # Every segment's holes at the same three angles: joint j's crossing is the same for
        # all the cables through it, and a cable's length is a running sum over the joints.
        crossing, _, _ = _crossing(angles[..., 0:1], angles[..., 1:2], phi[0], geometry)
        total = np.cumsum(crossing, axis=-2)  # (..., N_seg, 3)
        return total.reshape(angles.shape[:-2] + (CABLES_PER_SEGMENT * n,))
    passes = np.tril(np.ones((n, n), dtype=bool)).T  # passes[j, s]: joint j <= s
    flat = angles.reshape(-1, n, 2)
    out = np.empty((flat.shape[0], CABLES_PER_SEGMENT * n))
    # Every joint's crossing by every segment's cables is N^2 values per pose; poses go in
    # chunks of about CHUNK_CROSSINGS values so that a long plan of a long robot fits in memory.
    step = max(1, CHUNK_CROSSINGS // (n * n * CABLES_PER_SEGMENT))
    for start in range(0, flat.shape[0], step):
        chunk = flat[start : start + step]
        # Crossing of joint j by the cables of segment s: (K, N_joint, N_seg, 3).
        alpha = chunk[:, :, None, None, 0]
        beta = chunk[:, :, None, None, 1]
        crossing, _, _ = _crossing(alpha, beta, phi[None, :, :], geometry)
        total = np.where(passes[:, :, None], crossing, 0.0).sum(axis=-3)
        out[start : start + step] = total.reshape(len(chunk), -1)
    return out.reshape(angles.shape[:-2] + (CABLES_PER_SEGMENT * n,))


def cable_lengths_to_joint_angles(
    cable_lengths: np.ndarray,
    *,
    geometry: CableGeometry,
    tolerance: float = 1e-12,
    max_iterations: int = 50,
    max_residual: float = 1.0,
) -> np.ndarray:
    """Joint angles from cable lengths (the inverse of the cable model).

    Joints are solved from the tail outwards: the lengths of segment s less
    the crossings of the already-solved joints 0 .. s-1 (with no stagger,
    simply the difference to segment s-1's cables) are what joint s takes,
    and three such increments fix (alpha_s, beta_s) by Gauss-Newton from the
    small-angle guess. Inconsistent (measured) lengths give the least-squares
    fit.

    Args:
        cable_lengths: (..., 3N) lengths (mm).
        geometry: cable geometry.
        tolerance: stop when no angle step exceeds this (radians).
        max_iterations: Gauss-Newton iterations per joint at most.
        max_residual: refuse lengths that no bend matches to within this (mm).

    Returns:
        (..., N, 2) joint angles (radians).

    Raises:
        InputError: the geometry is unusable (:func:`geometry_problems`),
            the count is not a multiple of 3, or a joint does not
            converge or misses its lengths by more than ``max_residual``
            (lengths no bend can produce).
    """
    problems = geometry_problems(geometry, location="geometry")
    if problems:
        raise InputError(problems)
    lengths = np.asarray(cable_lengths, dtype=float)
    if lengths.ndim < 1 or lengths.shape[-1] == 0 or lengths.shape[-1] % CABLES_PER_SEGMENT:
        raise InputError(
            Problem("cable_lengths", f"expected (..., 3N) lengths, got shape {lengths.shape}")
        )
    n = lengths.shape[-1] // CABLES_PER_SEGMENT
    per_segment = lengths.reshape(lengths.shape[:-1] + (n, CABLES_PER_SEGMENT))
    phi = geometry.hole_angles(n)
    out = np.empty(lengths.shape[:-1] + (n, 2))
    for s in range(n):
        target = per_segment[..., s, :]
        for j in range(s):
            crossing, _, _ = _crossing(out[..., j, 0:1], out[..., j, 1:2], phi[s], geometry)
            target = target - crossing
        out[..., s, :] = _solve_joint(
            target,
            phi[s],
            geometry,
            tolerance=tolerance,
            max_iterations=max_iterations,
            max_residual=max_residual,
            joint=s,
        )
    return out


def _solve_joint(
    target: np.ndarray,
    phi: np.ndarray,
    geometry: CableGeometry,
    *,
    tolerance: float,
    max_iterations: int,
    max_residual: float,
    joint: int,
) -> np.ndarray:
    """(alpha, beta) (..., 2) whose three crossings best match ``target`` (..., 3)."""
    q = _start_guess(target, phi, geometry)
    for _ in range(max_iterations):
        length, d_a, d_b = _crossing(q[..., 0:1], q[..., 1:2], phi, geometry)
        resid = target - length
        jac = np.stack([d_a, d_b], axis=-1)  # (..., 3, 2)
        jtj = np.einsum("...ki,...kj->...ij", jac, jac)
        jtr = np.einsum("...ki,...k->...i", jac, resid)
        try:
            step = np.linalg.solve(jtj, jtr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        step = _backtrack(q, np.clip(step, -_MAX_STEP, _MAX_STEP), target, resid, phi, geometry)
        q = q + step
        if not np.all(np.isfinite(q)):
            break
        if np.max(np.abs(step), initial=0.0) <= tolerance:
            worst = float(np.max(np.abs(resid), initial=0.0))
            if worst > max_residual:
                raise InputError(
                    Problem(
                        f"joint {joint}",
                        f"cable lengths are inconsistent: no bend matches them "
                        f"(residual {worst:.3g} mm)",
                    )
                )
            return q
    raise InputError(Problem(f"joint {joint}", "cable lengths do not converge to a joint bend"))


_MAX_STEP = 0.25
_GRID_HALF_WIDTH = math.radians(60.0)
_GRID_POINTS = 61


@functools.lru_cache(maxsize=64)
def _start_grid(
    phi: tuple[float, float, float], geometry: CableGeometry
) -> tuple[scipy.spatial.KDTree, np.ndarray]:
    """A KD-tree over the lengths of a 2-degree (alpha, beta) grid, and the grid's angles."""
    axis = np.linspace(-_GRID_HALF_WIDTH, _GRID_HALF_WIDTH, _GRID_POINTS)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
    lengths, _, _ = _crossing(grid[:, 0:1], grid[:, 1:2], np.asarray(phi), geometry)
    return scipy.spatial.KDTree(lengths), grid


def _start_guess(target: np.ndarray, phi: np.ndarray, geometry: CableGeometry) -> np.ndarray:
    """Start for Gauss-Newton: the grid bend whose lengths are nearest to ``target`` (..., 3).

    Far from straight the least-squares cost has local minima (short inside
    cables on a wide hole circle), so the small-angle guess is not enough.
    """
    tree, grid = _start_grid(tuple(float(v) for v in phi), geometry)
    _, nearest = tree.query(target.reshape(-1, 3))
    return grid[nearest].reshape(target.shape[:-1] + (2,))


def _backtrack(
    q: np.ndarray,
    step: np.ndarray,
    target: np.ndarray,
    resid: np.ndarray,
    phi: np.ndarray,
    geometry: CableGeometry,
) -> np.ndarray:
    """Halve ``step`` where it would not reduce the squared residual (per sample)."""
    cost = np.sum(resid * resid, axis=-1)
    scale = np.ones(cost.shape)
    for _ in range(30):
        trial = q + scale[..., None] * step
        length, _, _ = _crossing(trial[..., 0:1], trial[..., 1:2], phi, geometry)
        worse = np.sum((target - length) ** 2, axis=-1) > cost
        if not np.any(worse):
            break
        scale = np.where(worse, 0.5 * scale, scale)
    return scale[..., None] * step


def check_angles(joint_angles: np.ndarray) -> np.ndarray:
    """Joint angles as a float array of shape (..., N, 2); raises InputError otherwise."""
    return _check_angles(joint_angles)


__all__ = [
    "CHUNK_CROSSINGS",
    "cable_lengths_to_joint_angles",
    "check_angles",
    "joint_angles_to_cable_lengths",
]
