"""Where on its path a robot is: the head sliding length that fits its measured actuators.

A device reports cable lengths and a drum angle, not a head length. To send
a plan from wherever the robot is (``scdm send --from current``, a Live
session on a fresh connection), the head length is found as the one whose
body the measured pose reproduces: the measured cable lengths give joint
angles (:func:`~scdm.hardware.cables.cable_lengths_to_joint_angles`), forward
kinematics from the tail frame at that length, turned by the drum's measured
deviation from plan (as :func:`~scdm.hardware.telemetry.actual_joints`
does), gives the measured body, and the fit is the largest distance of its
joints from the planned body at that length. The search samples the path
every L/8 and refines the best sample by golden-section search.

A pose that fits no length (a robot moved off its path, a fresh emulator
lying straight) or fits two lengths more than a link apart (a straight
path: the same shape everywhere) is refused, with the figures: a guess
would start a motion from the wrong place.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.errors import InputError, Problem
from scdm.hardware.cables import cable_lengths_to_joint_angles, joint_angles_to_cable_lengths
from scdm.model.kinematics import forward_kinematics
from scdm.rotations import axis_angle_matrix
from scdm.scene.cable_geometry import CableGeometry
from scdm.scene.scene_file import Scene
from scdm.scp.solver import SlidingControlPoints

LOCATE_MAX_ERROR = 5.0
"""Largest joint distance (mm) between the measured body and the body at the fitted length
for the fit to count: the controllers' default following-error limit, so a robot at rest
that the controller accepts as tracking its plan is always located."""
SAMPLES_PER_LINK = 8
"""Head lengths sampled per link length before refining (a joint moves less than L/8 between
samples, so the best sample is next to the best length)."""
GOLDEN_STEPS = 40
"""Golden-section steps of the refinement: shrinks the bracket of 2 samples (L/4) to below
1e-8 L."""


@dataclasses.dataclass(frozen=True)
class HeadEstimate:
    """The head sliding length that fits a measured pose.

    Attributes:
        head_length: the fitted head sliding length (mm).
        error: largest distance of a measured joint from the planned one there (mm).
    """

    head_length: float
    error: float


def planned_positions(scene: Scene | SlidingControlPoints, head_length: float) -> np.ndarray:
    """The actuator positions of the planned body at ``head_length``: what a device reads there.

    The inverse of :func:`locate_head`: 3N cable lengths from the body's
    joint angles (the robot's own cable geometry) and the drum angle.

    Raises:
        InputError: the head length is off the path or has no configuration.
    """
    solver = (
        scene if isinstance(scene, SlidingControlPoints) else SlidingControlPoints.from_scene(scene)
    )
    sol = solver.solve(np.array([float(head_length)]))
    if not sol.ok[0]:
        problems = [Problem("head_length", str(v)) for v in sol.violations if v.fatal][:3]
        raise InputError(problems or Problem("head_length", f"{head_length!r} has no body"))
    geometry = solver.robot.cable_geometry() if solver.robot else CableGeometry()
    lengths = joint_angles_to_cable_lengths(sol.joint_angles, geometry=geometry)[0]
    return np.append(lengths, np.nan_to_num(sol.drum_rotation[0]))


class _Fit:
    """The fit error of one measured pose as a function of head length."""

    def __init__(self, solver: SlidingControlPoints, positions: np.ndarray) -> None:
        self.solver = solver
        n = solver.n_links
        geometry = solver.robot.cable_geometry() if solver.robot else CableGeometry()
        self.angles = cable_lengths_to_joint_angles(positions[None, : 3 * n], geometry=geometry)[0]
        self.drum_angle = float(positions[3 * n])

    def errors(self, head_lengths: np.ndarray) -> np.ndarray:
        """(K,) fit error (mm) at each head length; inf where the path has no configuration."""
        sol = self.solver.solve(head_lengths)
        rotation = np.nan_to_num(sol.drum_rotation)
        frames = self.solver.tail_frames(sol.drum_rotation)
        base = np.nan_to_num(sol.joints[:, 0])
        drum = self.solver.drum
        if drum is not None:
            turn = axis_angle_matrix(np.asarray(drum.axis, dtype=float), self.drum_angle - rotation)
            center = np.asarray(drum.center, dtype=float)
            base = center + np.einsum("kij,kj->ki", turn, base - center)
            frames = turn @ frames
        body = forward_kinematics(
            np.broadcast_to(self.angles, (len(head_lengths),) + self.angles.shape),
            base_position=base,
            base_rotation=frames,
            link_length=self.solver.link_length,
        )
        error = np.linalg.norm(body - sol.joints, axis=-1).max(axis=-1)
        return np.where(sol.ok, error, np.inf)


def locate_head(
    scene: Scene | SlidingControlPoints,
    positions: np.ndarray,
    *,
    max_error: float = LOCATE_MAX_ERROR,
) -> HeadEstimate:
    """The head sliding length at which the robot's body is the one its actuators measure.

    Args:
        scene: the scene (or its solver) the robot follows.
        positions: (3N + 1,) measured actuator positions: cable lengths (mm),
            then the drum angle (rad), as a controller measures them.
        max_error: largest joint distance (mm) that still counts as a fit.

    Returns:
        The fitted head length and its error.

    Raises:
        InputError: the positions do not fit the robot; no head length fits
            within ``max_error``; or two lengths more than a link apart fit
            (the pose does not tell where the robot is).
    """
    solver = (
        scene if isinstance(scene, SlidingControlPoints) else SlidingControlPoints.from_scene(scene)
    )
    positions = np.asarray(positions, dtype=float).ravel()
    n = solver.n_links
    if positions.shape != (3 * n + 1,) or not np.isfinite(positions).all():
        raise InputError(
            Problem(
                "positions",
                f"needs {3 * n + 1} finite actuator positions ({3 * n} cables and the drum), "
                f"got {positions.size}",
            )
        )
    fit = _Fit(solver, positions)
    length, big_l = solver.path_length, solver.link_length
    grid = np.linspace(0.0, length, max(math.ceil(length / big_l * SAMPLES_PER_LINK), 2) + 1)
    errors = fit.errors(grid)
    best = int(np.argmin(errors))
    estimate = _refine(fit, grid, best, errors[best])
    if not estimate.error <= max_error:
        raise InputError(
            Problem(
                "robot",
                f"its measured pose fits no head length on this path: the closest body, at "
                f"{estimate.head_length:.1f} mm, is {estimate.error:.1f} mm away (a fit is at "
                f"most {max_error:g} mm); give the head length it is at",
            )
        )
    others = _other_fits(grid, errors, estimate.head_length, big_l, max_error)
    if others:
        where = ", ".join(others[:4])
        raise InputError(
            Problem(
                "robot",
                f"its measured pose fits head lengths {estimate.head_length:.0f} and {where} mm "
                "alike (the body has the same shape there); give the head length it is at",
            )
        )
    return estimate


def _refine(fit: _Fit, grid: np.ndarray, best: int, best_error: float) -> HeadEstimate:
    """Golden-section search for the least error between the best sample's neighbours."""
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    fa, fb = fit.errors(np.array([a, b]))
    for _ in range(GOLDEN_STEPS):
        if fa <= fb:
            hi, b, fb = b, a, fa
            a = hi - ratio * (hi - lo)
            fa = float(fit.errors(np.array([a]))[0])
        else:
            lo, a, fa = a, b, fb
            b = lo + ratio * (hi - lo)
            fb = float(fit.errors(np.array([b]))[0])
    head, error = (a, fa) if fa <= fb else (b, fb)
    if best_error < error:  # the sample itself (a path end) is the best
        head, error = float(grid[best]), float(best_error)
    return HeadEstimate(head_length=float(head), error=float(error))


def _other_fits(
    grid: np.ndarray, errors: np.ndarray, head: float, link: float, max_error: float
) -> list[str]:
    """Spans of sampled lengths within ``max_error`` more than a link from ``head``, as text."""
    good = (errors <= max_error) & (np.abs(grid - head) > link)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], good.astype(int), [0]])))
    spans = []
    for first, end in zip(edges[::2], edges[1::2], strict=True):
        a, b = grid[first], grid[end - 1]
        spans.append(f"{a:.0f}" if end - first == 1 else f"{a:.0f}-{b:.0f}")
    return spans


__all__ = ["planned_positions", "LOCATE_MAX_ERROR", "HeadEstimate", "locate_head"]
