"""Whether a path is one the robot can take: every check ``scdm check`` and ``scdm plan`` make.

A route or a repair is only returned when this says so: every head length
answered with every control, planning and joint angle in its limit (SCP),
the region that holds the body clear of every obstacle by the margin, and an
R-SCP plan that holds every joint-point and actuator limit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.errors import ScdmError
from scdm.hardware.plans import controller_trajectory
from scdm.hardware.trajectory import check_trajectory
from scdm.motion.plan import plan
from scdm.safety.checks import block_clearances, check_region
from scdm.safety.region import ControlRegion
from scdm.scene.scene_file import Scene
from scdm.scp.solver import SlidingControlPoints

#: Head lengths checked per link length.
HEADS_PER_LINK = 8


@dataclasses.dataclass(frozen=True)
class Assessment:
    """The verdict on one path.

    Attributes:
        problems: what breaks, in words, first found first (empty: the path is good).
        min_clearance: the holding region's least clearance from any obstacle (mm).
        nearest_obstacle: the obstacle at that clearance.
        angle_trouble: some control, planning or joint angle is over its limit.
        duration: the R-SCP plan's duration (s), when it could be planned.
        region: the region that holds the body (None when the path has no region).
        path_blocks: (K - 1,) the region's clearance of the block around each path
            control point but the last (the block of points i - 1, i, i + 1, the base's
            last point before path[0]); inf without obstacles, empty without a region.
    """

    problems: tuple[str, ...]
    min_clearance: float
    nearest_obstacle: str | None
    angle_trouble: bool
    duration: float | None
    region: ControlRegion | None
    path_blocks: np.ndarray = dataclasses.field(default_factory=lambda: np.empty(0))

    @property
    def ok(self) -> bool:
        return not self.problems


def finite_or_none(value: float) -> float | None:
    """``value`` for JSON: None where it is not finite (no obstacle: an infinite clearance)."""
    return value if math.isfinite(value) else None


def assess(scene: Scene, *, margin: float) -> Assessment:
    """Check ``scene``'s path as the command line's ``check`` and ``plan`` would (with a margin)."""
    try:
        scp = SlidingControlPoints.from_scene(scene)
    except ScdmError as exc:
        return Assessment(tuple(str(p) for p in exc.problems), -math.inf, None, False, None, None)
    problems: list[str] = []
    count = int(math.ceil(HEADS_PER_LINK * scp.path_length / scene.robot.link_length)) + 1
    sol = scp.solve(np.linspace(0.0, scp.path_length, count))
    violations = sol.violations
    problems.extend(str(v) for v in violations[:5])
    angle_trouble = any(not v.fatal for v in violations)
    region = ControlRegion.holding(scp, diameter=scene.robot.link_diameter)
    report = check_region(region, scene.obstacles)
    if report.min_clearance < margin:
        problems.append(
            f"the region that holds the body comes {report.min_clearance:.1f} mm from "
            f"{report.nearest_obstacle} at control line {report.nearest_control_line} "
            f"(margin {margin:g} mm)"
        )
    duration = None
    try:
        traj = plan(scene)
    except ScdmError as exc:
        problems.extend(f"cannot plan: {p}" for p in exc.problems[:2])
    else:
        duration = float(traj.t[-1] - traj.t[0])
        problems.extend(f"limit: {issue}" for issue in traj.issues[:3])
        angle_trouble |= any(not issue.fixable for issue in traj.issues)
        actuators = [
            v
            for v in check_trajectory(controller_trajectory(traj, scene))
            if v.quantity != "joint angle"
        ]
        problems.extend(f"actuator: {v}" for v in actuators[:3])
    return Assessment(
        tuple(problems),
        float(report.min_clearance),
        report.nearest_obstacle,
        angle_trouble,
        duration,
        region,
        _path_blocks(region, scene, len(scp.control_points) - len(scene.path)),
    )


def _path_blocks(region: ControlRegion, scene: Scene, base: int) -> np.ndarray:
    """The region's block clearances, indexed by the path control point in the middle."""
    count = len(scene.path) - 1
    if not scene.obstacles:
        return np.full(count, np.inf)
    per_block = block_clearances(region, scene.obstacles).min(axis=1)
    # Block j spans control points j, j + 1, j + 2; path[i] is control point base + i.
    blocks = np.arange(count) + base - 1
    return np.where(
        blocks < len(per_block), per_block[np.minimum(blocks, len(per_block) - 1)], np.inf
    )
