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

import dataclasses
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
    initial: np.ndarray | None = None,
) -> np.ndarray:
    """Joint angles from cable lengths (the inverse of the cable model).

    Joints are solved from the tail outwards: the lengths of segment s less
    the crossings of the already-solved joints 0 .. s-1 are what joint s
    takes, and three such values fix (alpha_s, beta_s) by Gauss-Newton.
    Inconsistent (measured) lengths give the least-squares bend of each joint
    given the joints before it.

    The work is a constant number of numpy calls per joint (vectorised over
    poses), and with no stagger usually a constant number in all: segment s's
    lengths less segment s-1's are then joint s's crossings, so every joint of
    every pose is solved by one vectorised Gauss-Newton; only when that leaves
    a misfit that the tail-first order would carry into the next joint
    (inconsistent lengths) is the tail-first pass run, started from it. One
    pose (the per-period telemetry) is solved in plain floats, joint by joint.

    Each joint starts from the warm start where it fits, else from a closed
    form (exact for consistent lengths, see :func:`_closed_form`), else, for
    lengths no bend nearly fits, from the nearest bend of a 2-degree grid, as
    before. The result equals the former per-segment solver's to 1e-12 rad
    (a few 1e-12 on robots of over a hundred links, whose joints each take the
    rounding of all the solved joints behind them), except that backtracking
    now ignores cost changes within the cost's own rounding, where the former
    one stalled up to ~1e-10 rad short of the least-squares bend of noisy
    lengths.

    Args:
        cable_lengths: (..., 3N) lengths (mm).
        geometry: cable geometry.
        tolerance: stop when no angle step exceeds this (radians).
        max_iterations: Gauss-Newton iterations per joint at most.
        max_residual: refuse lengths that no bend matches to within this (mm).
        initial: optional (..., N, 2) warm start (radians), e.g. the
            commanded angles: a joint starts from it when its lengths there
            are already within a small misfit, skipping the start guess.
            Only the speed depends on it, not the result.

    Returns:
        (..., N, 2) joint angles (radians).

    Raises:
        InputError: the geometry is unusable (:func:`geometry_problems`),
            the count is not a multiple of 3, a length is not finite,
            ``initial`` has the wrong shape, or a joint does not converge or
            misses its lengths by more than ``max_residual`` (lengths no bend
            can produce).
    """
    problems = geometry_problems(geometry, location="geometry")
    if problems:
        raise InputError(problems)
    lengths = np.asarray(cable_lengths, dtype=float)
    if lengths.ndim < 1 or lengths.shape[-1] == 0 or lengths.shape[-1] % CABLES_PER_SEGMENT:
        raise InputError(
            Problem("cable_lengths", f"expected (..., 3N) lengths, got shape {lengths.shape}")
        )
    if not np.all(np.isfinite(lengths)):
        raise InputError(Problem("cable_lengths", "every length must be a finite number (mm)"))
    n = lengths.shape[-1] // CABLES_PER_SEGMENT
    per_segment = lengths.reshape(lengths.shape[:-1] + (n, CABLES_PER_SEGMENT))
    start = None
    if initial is not None:
        start = np.asarray(initial, dtype=float)
        if start.shape[-2:] != (n, 2):
            raise InputError(
                Problem("initial", f"expected (..., {n}, 2) joint angles, got shape {start.shape}")
            )
        # A warm start is a hint: where it is not finite it fits nothing (NaN), and the
        # joint starts from the closed form instead.
        start = np.where(np.isfinite(start), start, np.nan)
        start = np.broadcast_to(start, per_segment.shape[:-1] + (2,))
    phi = geometry.hole_angles(n)
    options = _Options(tolerance=tolerance, max_iterations=max_iterations, geometry=geometry)
    if per_segment.size == n * CABLES_PER_SEGMENT:
        single = _tail_first_single(
            per_segment.reshape(n, CABLES_PER_SEGMENT),
            phi,
            None if start is None else start.reshape(n, 2),
            options,
            max_residual=max_residual,
        )
        return single.reshape(per_segment.shape[:-1] + (2,))
    if geometry.stagger_deg == 0.0:
        # Segment s's holes are segment s-1's: the difference of their lengths is exactly
        # joint s's three crossings, so all joints are independent (one vectorised solve).
        increments = np.diff(per_segment, axis=-2, prepend=0.0)
        joint_angles, done, worst = _solve(increments, phi[0], start, options)
        # Tail first, joint s takes segment s's lengths less the *solved* crossings of joints
        # 0 .. s-1, i.e. the increment plus joint s-1's misfit: a misfit above rounding would
        # move the next joint, so then the tail-first pass decides (from these angles).
        if np.all(done) and float(np.max(worst, initial=0.0)) <= min(_CARRY_MISFIT, max_residual):
            return joint_angles
        start = joint_angles
    return _tail_first(per_segment, phi, start, options, max_residual=max_residual)


_CARRY_MISFIT = 1e-11
"""Largest joint misfit (mm) of the one-pass solve with no stagger that is not carried into
the next joint: its effect there is below 1e-12 rad (about misfit / radius), rounding level."""

_WARM_MISFIT = 0.05
"""A start (warm or closed-form) is used when its crossings are within this (mm) of the
joint's lengths: then it lies within about a degree of the least-squares bend, nearer than the
grid's 2-degree spacing, so Gauss-Newton ends in the same minimum as from the grid."""

_CLOSED_FORM_ITERATIONS = 30
_CLOSED_FORM_SETTLED = 1e-9
"""The closed form's fixed point stops once the sines move less than this: Gauss-Newton
then needs two steps (quadratic convergence), the second below the tolerance."""


@dataclasses.dataclass(frozen=True)
class _Options:
    tolerance: float
    max_iterations: int
    geometry: CableGeometry


def _tail_first(
    per_segment: np.ndarray,
    phi: np.ndarray,
    start: np.ndarray | None,
    options: _Options,
    *,
    max_residual: float,
) -> np.ndarray:
    """The tail-first pass: solve joint s, then take its crossings off every later segment.

    A constant number of numpy calls per joint: the crossings of joint s by all later
    segments' cables come from one product with the holes' harmonics (:func:`_harmonics`).
    """
    n = per_segment.shape[-2]
    targets = np.array(per_segment, dtype=float)
    out = np.empty(per_segment.shape[:-1] + (2,))
    features = _harmonics(phi)  # (N, 3, 5)
    for s in range(n):
        q, done, worst = _solve(
            targets[..., s, :], phi[s], None if start is None else start[..., s, :], options
        )
        if not np.all(done):
            raise InputError(Problem(f"joint {s}", "cable lengths do not converge to a joint bend"))
        misfit = float(np.max(worst, initial=0.0))
        if misfit > max_residual:
            raise InputError(
                Problem(
                    f"joint {s}",
                    f"cable lengths are inconsistent: no bend matches them "
                    f"(residual {misfit:.3g} mm)",
                )
            )
        out[..., s, :] = q
        if s + 1 < n:
            coefficients = _squared_coefficients(q, options.geometry)  # (..., 5)
            squared = np.einsum("mkf,...f->...mk", features[s + 1 :], coefficients)
            targets[..., s + 1 :, :] -= np.sqrt(squared)
    return out


def _tail_first_single(
    per_segment: np.ndarray,
    phi: np.ndarray,
    start: np.ndarray | None,
    options: _Options,
    *,
    max_residual: float,
) -> np.ndarray:
    """:func:`_tail_first` for one pose (N, 3), in plain floats: the per-period case.

    A 2-unknown, 3-equation Gauss-Newton costs a few microseconds in Python floats and
    some hundred in numpy calls on arrays of three, so each joint is solved here by
    :func:`_solve_single`. With no stagger the later targets are segment lengths less a
    running sum of three crossings; with stagger one numpy product per joint takes its
    crossings off every later segment.
    """
    n = per_segment.shape[0]
    geometry = options.geometry
    lengths = per_segment.tolist()
    warm = None if start is None else [(float(a), float(b)) for a, b in start.tolist()]
    staggered = geometry.stagger_deg != 0.0
    holes = [_Holes(row, geometry) for row in (phi.tolist() if staggered else phi[:1].tolist())]
    # Staggered: the targets and the holes' harmonics as flat (3N,) and (3N, 5), so that a
    # joint's crossings by every later cable are one matrix-vector product.
    targets = np.array(per_segment, dtype=float).reshape(-1) if staggered else None
    features = _harmonics(phi).reshape(-1, 5) if staggered else None
    passed = (0.0, 0.0, 0.0)  # crossings of the solved joints (no stagger: same holes)
    out = np.empty((n, 2))
    for s in range(n):
        here = holes[s] if staggered else holes[0]
        if targets is None:
            row = lengths[s]
            target = (row[0] - passed[0], row[1] - passed[1], row[2] - passed[2])
        else:
            t0, t1, t2 = targets[3 * s : 3 * s + 3].tolist()
            target = (t0, t1, t2)
        alpha, beta = _solve_single(
            target,
            here,
            None if warm is None else warm[s],
            options,
            max_residual=max_residual,
            joint=s,
        )
        out[s, 0], out[s, 1] = alpha, beta
        if s + 1 == n:
            break
        if targets is None:
            c0, c1, c2 = here.lengths(alpha, beta)
            passed = (passed[0] + c0, passed[1] + c1, passed[2] + c2)
        else:
            assert features is not None
            coefficients = np.array(here.squared_coefficients(alpha, beta))
            later = slice(CABLES_PER_SEGMENT * (s + 1), None)
            targets[later] -= np.sqrt(features[later] @ coefficients)
    return out


class _Holes:
    """One segment's three holes and the joint's geometry, as plain floats.

    The single-pose solver's arithmetic, unrolled over the three holes: these are its
    hot paths, and Python floats beat numpy calls on arrays of three by far.
    """

    __slots__ = ("c3", "h1", "h2", "phi", "radius", "s3", "y", "z")

    def __init__(self, phi: list[float], geometry: CableGeometry) -> None:
        r = geometry.radius
        self.phi = (phi[0], phi[1], phi[2])
        self.y = (r * math.cos(phi[0]), r * math.cos(phi[1]), r * math.cos(phi[2]))
        self.z = (r * math.sin(phi[0]), r * math.sin(phi[1]), r * math.sin(phi[2]))
        self.c3, self.s3 = math.cos(3.0 * phi[0]), math.sin(3.0 * phi[0])
        self.radius, self.h1, self.h2 = r, geometry.h_before, geometry.h_after

    def lengths(self, alpha: float, beta: float) -> tuple[float, float, float]:
        """The three crossings, as :func:`_crossing`."""
        ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
        h1, h2 = self.h1, self.h2
        (y0, y1, y2), (z0, z1, z2) = self.y, self.z
        p, q = cb * h2, -sb * h2
        bx0, bx1, bx2 = p + sb * z0, p + sb * z1, p + sb * z2
        vx0, vx1, vx2 = ca * bx0 - sa * y0 + h1, ca * bx1 - sa * y1 + h1, ca * bx2 - sa * y2 + h1
        vy0, vy1, vy2 = sa * bx0 + ca * y0 - y0, sa * bx1 + ca * y1 - y1, sa * bx2 + ca * y2 - y2
        vz0, vz1, vz2 = q + cb * z0 - z0, q + cb * z1 - z1, q + cb * z2 - z2
        return (
            math.sqrt(vx0 * vx0 + vy0 * vy0 + vz0 * vz0),
            math.sqrt(vx1 * vx1 + vy1 * vy1 + vz1 * vz1),
            math.sqrt(vx2 * vx2 + vy2 * vy2 + vz2 * vz2),
        )

    def normal_equations(
        self, alpha: float, beta: float, target: tuple[float, float, float]
    ) -> tuple[float, float, float, float, float, float, float, float]:
        """Gauss-Newton's sums at a bend, from the crossings and their derivatives.

        The arithmetic of :func:`_crossing`, unrolled over the three holes (the
        single-pose solver's innermost loop).

        Returns:
            ``J^T J`` (aa, ab, bb), ``J^T resid`` (ra, rb), the squared misfit, the
            rounding allowance of that cost (``sum |resid| |target|``) and the largest misfit.
        """
        ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
        h1, h2 = self.h1, self.h2
        (y0, y1, y2), (z0, z1, z2) = self.y, self.z
        t0, t1, t2 = target
        # R_y(beta) b = (cb h2 + sb z, y, -sb h2 + cb z); d/d beta of its x is its z.
        p, q = cb * h2, -sb * h2
        # Hole 0.
        y, z, t = y0, z0, t0
        bx, dbx = p + sb * z, q + cb * z
        vx, vy, vz = ca * bx - sa * y + h1, sa * bx + ca * y - y, dbx - z
        length = math.sqrt(vx * vx + vy * vy + vz * vz)
        da0 = (vy * (ca * bx - sa * y) - vx * (sa * bx + ca * y)) / length
        db0 = ((vx * ca + vy * sa) * dbx - vz * bx) / length
        r0 = t - length
        # Hole 1.
        y, z, t = y1, z1, t1
        bx, dbx = p + sb * z, q + cb * z
        vx, vy, vz = ca * bx - sa * y + h1, sa * bx + ca * y - y, dbx - z
        length = math.sqrt(vx * vx + vy * vy + vz * vz)
        da1 = (vy * (ca * bx - sa * y) - vx * (sa * bx + ca * y)) / length
        db1 = ((vx * ca + vy * sa) * dbx - vz * bx) / length
        r1 = t - length
        # Hole 2.
        y, z, t = y2, z2, t2
        bx, dbx = p + sb * z, q + cb * z
        vx, vy, vz = ca * bx - sa * y + h1, sa * bx + ca * y - y, dbx - z
        length = math.sqrt(vx * vx + vy * vy + vz * vz)
        da2 = (vy * (ca * bx - sa * y) - vx * (sa * bx + ca * y)) / length
        db2 = ((vx * ca + vy * sa) * dbx - vz * bx) / length
        r2 = t - length
        return (
            da0 * da0 + da1 * da1 + da2 * da2,
            da0 * db0 + da1 * db1 + da2 * db2,
            db0 * db0 + db1 * db1 + db2 * db2,
            da0 * r0 + da1 * r1 + da2 * r2,
            db0 * r0 + db1 * r1 + db2 * r2,
            r0 * r0 + r1 * r1 + r2 * r2,
            abs(r0) * abs(t0) + abs(r1) * abs(t1) + abs(r2) * abs(t2),
            max(abs(r0), abs(r1), abs(r2)),
        )

    def squared_coefficients(self, alpha: float, beta: float) -> list[float]:
        """:func:`_squared_coefficients` of one joint."""
        r, h1, h2 = self.radius, self.h1, self.h2
        ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
        return [
            h1 * h1 + h2 * h2 + 2 * r * r + 2 * h1 * h2 * ca * cb - r * r * (ca + cb),
            -2 * r * sa * (h1 + h2 * cb),
            2 * r * sb * (h1 * ca + h2),
            -r * r * (ca - cb),
            -r * r * sa * sb,
        ]

    def closed_form(self, target: tuple[float, float, float]) -> tuple[float, float]:
        """:func:`_closed_form` of one joint."""
        r, h1, h2, c3, s3 = self.radius, self.h1, self.h2, self.c3, self.s3
        re = im = 0.0
        for length, phi in zip(target, self.phi, strict=True):
            re += length * length * math.cos(phi)
            im += length * length * math.sin(phi)
        re, im = 2.0 * re / 3.0, 2.0 * im / 3.0
        ca = cb = 1.0
        sa = sb = 0.0
        for _ in range(_CLOSED_FORM_ITERATIONS):
            k3, k4 = -r * r * (ca - cb), -r * r * sa * sb
            k1 = re - (k3 * c3 + k4 * s3)
            k2 = im + k4 * c3 - k3 * s3
            last_a, last_b = sa, sb
            sa = min(1.0, max(-1.0, -k1 / (2.0 * r * (h1 + h2 * cb))))
            sb = min(1.0, max(-1.0, k2 / (2.0 * r * (h1 * ca + h2))))
            ca, cb = math.sqrt(1.0 - sa * sa), math.sqrt(1.0 - sb * sb)
            if (
                abs(sa - last_a) <= _CLOSED_FORM_SETTLED
                and abs(sb - last_b) <= _CLOSED_FORM_SETTLED
            ):
                break
        return math.asin(sa), math.asin(sb)


def _solve_single(
    target: tuple[float, float, float],
    holes: _Holes,
    warm: tuple[float, float] | None,
    options: _Options,
    *,
    max_residual: float,
    joint: int,
) -> tuple[float, float]:
    """:func:`_solve` and :func:`_gauss_newton` of one joint of one pose, in plain floats.

    Raises:
        InputError: as the batched tail-first pass (naming ``joint {joint}``).
    """
    t0, t1, t2 = target

    def misfit(q: tuple[float, float]) -> float:
        v0, v1, v2 = holes.lengths(*q)
        return max(abs(t0 - v0), abs(t1 - v1), abs(t2 - v2))

    q = (math.nan, math.nan) if warm is None else warm
    if not misfit(q) <= _WARM_MISFIT:
        q = holes.closed_form(target)
        if not misfit(q) <= _WARM_MISFIT:
            guess = _start_guess(np.array(target), np.array(holes.phi), options.geometry)
            q = (float(guess[0]), float(guess[1]))
    alpha, beta = q
    tolerance = options.tolerance
    last = 0.0  # the previous step's size when it was a trusted full step, else 0
    for iteration in range(options.max_iterations):
        aa, ab, bb, ra, rb, cost, rounding, worst = holes.normal_equations(alpha, beta, target)
        det = aa * bb - ab * ab
        if not det or not math.isfinite(det):
            break
        step_a = min(_MAX_STEP, max(-_MAX_STEP, (bb * ra - ab * rb) / det))
        step_b = min(_MAX_STEP, max(-_MAX_STEP, (aa * rb - ab * ra) / det))
        size = max(abs(step_a), abs(step_b))
        trusted = size <= _TRUSTED_STEP and worst <= _WARM_MISFIT
        if not trusted:
            # Backtracking as :func:`_backtrack`: halve while the squared misfit rises.
            allowed = cost + _allowance(iteration, options) * rounding
            for _ in range(30):
                v0, v1, v2 = holes.lengths(alpha + step_a, beta + step_b)
                if (t0 - v0) ** 2 + (t1 - v1) ** 2 + (t2 - v2) ** 2 <= allowed:
                    break
                step_a, step_b = 0.5 * step_a, 0.5 * step_b
        alpha, beta = alpha + step_a, beta + step_b
        if not (math.isfinite(alpha) and math.isfinite(beta)):
            break
        # Converged: this step within the tolerance, or (saving the last iteration) two full
        # steps in the contracting region predict the next one below a sixteenth of it:
        # steps shrink at least as fast as their last ratio there (linear or quadratic).
        if size <= tolerance or (trusted and size * size <= _PREDICTED * tolerance * last):
            if worst > max_residual:
                raise InputError(
                    Problem(
                        f"joint {joint}",
                        f"cable lengths are inconsistent: no bend matches them "
                        f"(residual {worst:.3g} mm)",
                    )
                )
            return alpha, beta
        last = size if trusted else 0.0
    raise InputError(Problem(f"joint {joint}", "cable lengths do not converge to a joint bend"))


_PREDICTED = 1.0 / 16.0
"""The single-pose solver stops once the predicted next step is below this fraction of the
tolerance, so that it ends within tolerance / 16 of where the full iteration would."""


_TRUSTED_STEP = 1e-4
"""Steps (rad) this small from a bend within ``_WARM_MISFIT`` of its lengths need no
backtracking test: there Gauss-Newton is in its basin (the misfit times the crossings'
curvature is far below ``J^T J``, and the step's own second-order error, ~1e-8 rad, far
below the step), so the full step lowers the cost. 1e-4 covers the first step from a warm
start off by 1 um drive resolution (~3e-5 rad); skipping the trial evaluation saves a third
of the single-pose work."""


def _harmonics(phi: np.ndarray) -> np.ndarray:
    """(1, cos phi, sin phi, cos 2 phi, sin 2 phi) of hole angles (...,) -> (..., 5)."""
    return np.stack(
        [np.ones_like(phi), np.cos(phi), np.sin(phi), np.cos(2 * phi), np.sin(2 * phi)], axis=-1
    )


def _squared_coefficients(q: np.ndarray, geometry: CableGeometry) -> np.ndarray:
    """Coefficients K (..., 5) of a joint's squared crossing as a function of the hole angle.

    ``|R b - a|^2 = |b|^2 + |a|^2 - 2 a.R b`` with ``a = (-h1, r cos phi, r sin phi)`` and
    ``b = (h2, r cos phi, r sin phi)`` is a trigonometric polynomial of degree 2 in phi:
    ``K0 + K1 cos phi + K2 sin phi + K3 cos 2phi + K4 sin 2phi``.
    """
    r, h1, h2 = geometry.radius, geometry.h_before, geometry.h_after
    ca, sa = np.cos(q[..., 0]), np.sin(q[..., 0])
    cb, sb = np.cos(q[..., 1]), np.sin(q[..., 1])
    return np.stack(
        [
            h1 * h1 + h2 * h2 + 2 * r * r + 2 * h1 * h2 * ca * cb - r * r * (ca + cb),
            -2 * r * sa * (h1 + h2 * cb),
            2 * r * sb * (h1 * ca + h2),
            -r * r * (ca - cb),
            -r * r * sa * sb,
        ],
        axis=-1,
    )


def _closed_form(target: np.ndarray, phi: np.ndarray, geometry: CableGeometry) -> np.ndarray:
    """Bend (..., 2) whose crossings match three lengths ``target`` (..., 3), from harmonics.

    The three holes sit 120 degrees apart, so the first harmonic of the squared
    lengths (a 3-point Fourier transform) is ``K1 - i K2`` plus the second harmonic
    aliased, ``(K3 + i K4) exp(-3 i phi0)`` (see :func:`_squared_coefficients`). With
    ``K1 = -2 r sin(alpha)(h1 + h2 cos(beta))`` and ``K2 = 2 r sin(beta)(h1 cos(alpha) + h2)``
    the bend follows by a fixed-point iteration on the small second harmonic: exact for
    consistent lengths within the joint limit (a contraction there, since
    ``r tan(limit) < h1 + h2``), a close start for Gauss-Newton otherwise. No grid, no
    local minima: this replaces the grid search wherever its crossings fit.
    """
    r, h1, h2 = geometry.radius, geometry.h_before, geometry.h_after
    squared = target * target
    re = (2.0 / 3.0) * np.sum(squared * np.cos(phi), axis=-1)
    im = (2.0 / 3.0) * np.sum(squared * np.sin(phi), axis=-1)
    c3, s3 = np.cos(3.0 * phi[..., 0]), np.sin(3.0 * phi[..., 0])
    ca = cb = np.ones_like(re)
    sa = sb = np.zeros_like(re)
    for _ in range(_CLOSED_FORM_ITERATIONS):
        k3, k4 = -r * r * (ca - cb), -r * r * sa * sb
        k1 = re - (k3 * c3 + k4 * s3)
        k2 = im + k4 * c3 - k3 * s3
        last_a, last_b = sa, sb
        sa = np.clip(-k1 / (2.0 * r * (h1 + h2 * cb)), -1.0, 1.0)
        sb = np.clip(k2 / (2.0 * r * (h1 * ca + h2)), -1.0, 1.0)
        ca, cb = np.sqrt(1.0 - sa * sa), np.sqrt(1.0 - sb * sb)
        moved = np.maximum(np.abs(sa - last_a), np.abs(sb - last_b))
        if float(np.max(moved, initial=0.0)) <= _CLOSED_FORM_SETTLED:
            break
    return np.stack([np.arcsin(sa), np.arcsin(sb)], axis=-1)


def _misfit(
    q: np.ndarray, target: np.ndarray, phi: np.ndarray, geometry: CableGeometry
) -> np.ndarray:
    """Largest misfit (mm) of bends ``q`` (..., 2) to lengths ``target`` (..., 3), as (...)."""
    length, _, _ = _crossing(q[..., 0:1], q[..., 1:2], phi, geometry)
    return np.array(np.max(np.abs(target - length), axis=-1))


def _solve(
    target: np.ndarray,
    phi: np.ndarray,
    warm: np.ndarray | None,
    options: _Options,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares bends (..., 2) for lengths ``target`` (..., 3) at holes ``phi`` (3,).

    The start is the warm start where it fits, else the closed form where that fits, else
    the nearest bend of the grid (the former and only start: robust on wide hole circles far
    from straight, where the least-squares cost has local minima, but a tree query).

    Returns:
        The bends, whether each converged, and each one's largest misfit (mm).
    """
    geometry = options.geometry
    guess = _closed_form(target, phi, geometry) if warm is None else np.array(warm)
    misfit = _misfit(guess, target, phi, geometry)
    # ``not <=`` so that a non-finite warm start counts as not fitting.
    if warm is not None and np.any(poor := ~(misfit <= _WARM_MISFIT)):
        guess[poor] = _closed_form(target[poor], phi, geometry)
        misfit[poor] = _misfit(guess[poor], target[poor], phi, geometry)
    if np.any(poor := ~(misfit <= _WARM_MISFIT)):
        guess[poor] = _start_guess(target[poor], phi, geometry)
    return _gauss_newton(target, phi, guess, options)


def _gauss_newton(
    target: np.ndarray, phi: np.ndarray, q: np.ndarray, options: _Options
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Newton with backtracking from ``q`` (..., 2) until no step exceeds the tolerance.

    Returns the bends, whether each converged (its last step within the tolerance, all of
    them finite) and each one's largest misfit before that last step, as the former
    per-joint loop judged them.
    """
    geometry = options.geometry
    done = np.zeros(q.shape[:-1], dtype=bool)
    worst = np.full(q.shape[:-1], np.inf)
    for iteration in range(options.max_iterations):
        length, d_a, d_b = _crossing(q[..., 0:1], q[..., 1:2], phi, geometry)
        resid = target - length
        # Normal equations J^T J step = J^T resid of the 3 x 2 Jacobian, solved in closed form.
        aa = np.sum(d_a * d_a, axis=-1)
        ab = np.sum(d_a * d_b, axis=-1)
        bb = np.sum(d_b * d_b, axis=-1)
        ra = np.sum(d_a * resid, axis=-1)
        rb = np.sum(d_b * resid, axis=-1)
        det = aa * bb - ab * ab
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.stack([(bb * ra - ab * rb) / det, (aa * rb - ab * ra) / det], axis=-1)
        step = _backtrack(
            q,
            np.clip(step, -_MAX_STEP, _MAX_STEP),
            target,
            resid,
            phi,
            geometry,
            allowance=_allowance(iteration, options),
        )
        q = q + step
        worst = np.max(np.abs(resid), axis=-1)
        done = np.all(np.abs(step) <= options.tolerance, axis=-1)
        if np.all(done) or not np.all(np.isfinite(q)):
            break
    return q, done & np.all(np.isfinite(q), axis=-1), worst


_MAX_STEP = 0.25
_COST_ROUNDING = 8.0 * np.finfo(float).eps
"""Relative rounding of a squared residual: each misfit ``target - length`` is off by about
eps |target|, so its square by 2 eps |target| |misfit|; four times that for margin."""


def _allowance(iteration: int, options: _Options) -> float:
    """How much of a cost rise backtracking ignores, as a multiple of the cost's rounding.

    The rounding at first, so that Gauss-Newton reaches the least-squares bend exactly
    where it contracts (small misfits: the usual case). Where it does not (large misfits
    on holes nearly meeting at the joint limit) the cost is blind to steps of ~1e-9 rad and
    Gauss-Newton wanders there: after half the iterations any rise counts, as in the former
    solver, whose halving then ends the iteration within that blind region.
    """
    return _COST_ROUNDING if 2 * iteration < options.max_iterations else 0.0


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
    *,
    allowance: float,
) -> np.ndarray:
    """Halve ``step`` where it would not reduce the squared residual (per sample).

    A rise within the rounding of the squared residual is no rise: near the least-squares
    bend of inconsistent lengths the cost changes by less than its own rounding, and halving
    there stalled the former solver up to ~1e-10 rad short of the bend, wherever its path
    happened to end; the Gauss-Newton step itself stays accurate there. ``allowance``
    (:func:`_allowance`) scales that rounding, ``sum |resid| |target|``.
    """
    cost = np.sum(resid * resid, axis=-1)
    rounding = allowance * np.sum(np.abs(resid) * np.abs(target), axis=-1)
    scale = np.ones(cost.shape)
    for _ in range(30):
        trial = q + scale[..., None] * step
        length, _, _ = _crossing(trial[..., 0:1], trial[..., 1:2], phi, geometry)
        worse = np.sum((target - length) ** 2, axis=-1) > cost + rounding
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
