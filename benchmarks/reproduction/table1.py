"""Table I, reproduced: GS, SEG, SCP and R-SCP (both modes) on a seeded set of scenes.

``python -m benchmarks.reproduction.table1`` runs every method on the demo
scene and on generated scenes (drum and feeder robots, random paths,
spheres placed just outside the control region), measures Table I's columns
(:mod:`benchmarks.reproduction.metrics`) and prints them as the paper does,
then compares R-SCP's motion time with a time-optimal reference (toppra,
:func:`toppra_reference`).

Rows. GS, SEG and SCP follow the commanded head sliding sequence (uncoiling
at v_max, one length per control period) one cycle at a time; the two
R-SCP rows are :func:`scdm.motion.rscp` with ``method="optimal"`` (the
default: time-optimal scaling) and ``method="paper"`` (Algorithms 1 and 3 as
printed), each planned once for the whole uncoiling and measured on its own
samples (its cycles).

Time, the same quantity for every row: the wall time of the method's whole
run on a scene divided by its cycles (GS, SEG, SCP: all cycles one after
the other, :func:`~benchmarks.reproduction.baselines.run_timed`; R-SCP: the
one plan), after one untimed warm-up (the solver's windows and query built;
GS, SEG and SCP run their first cycles once, R-SCP plans once).

Aggregation over scenes, the same for every column: a column's value in a
cycle (time: the scene's time per cycle; collision: 1 or 0) is averaged
over the scene's cycles; **Avg.** is the mean over all cycles of all
scenes, **Max.** the largest scene mean (the worst scene). The worst single
cycle of the per-cycle columns is a second table (:func:`worst_cycle_markdown`).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import itertools
import json
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from benchmarks.reproduction.baselines import (
    GeometricSegmentation,
    GradientSearch,
    run_timed,
)
from benchmarks.reproduction.metrics import (
    FollowingMetrics,
    Stat,
    following_metrics,
    obstacles_outside_region,
)
from scdm.errors import InputError, Problem, ScdmError
from scdm.motion import rscp
from scdm.motion.sequences import head_sequence
from scdm.motion.trajectory import MotionLimits, Trajectory
from scdm.safety import ControlRegion, check_region
from scdm.scene.obstacles import Sphere
from scdm.scene.robot import DrumBase, PointsBase, Robot
from scdm.scene.scene_file import Limits, Scene
from scdm.scp.solver import SlidingControlPoints

METHODS = ("GS", "SEG", "SCP", "R-SCP optimal", "R-SCP paper")

#: Cycles each of GS, SEG and SCP runs once, untimed, before its timed run.
WARM_UP_CYCLES = 50


# ============================================================================ scenes


def generated_scenes(count: int, *, seed: int = 0) -> list[Scene]:
    """``count`` random scenes: drum and feeder robots, random paths, nearby spheres.

    Every other pair of scenes has control lines of exactly one link (so the
    body leaves the drum without steps, see README, "The drum"); the others
    have free line lengths. Paths turn by 5-25 degrees per control point; up
    to 20 spheres sit 1-20 mm outside the control region, beside the path's
    lines and a link or more away from the base.
    """
    rng = np.random.default_rng(seed)
    out: list[Scene] = []
    while len(out) < count:
        scene = _random_scene(rng, name=f"gen{len(out):02d}", whole=len(out) % 4 < 2)
        if scene is not None:
            out.append(scene)
    return out


def _random_scene(rng: np.random.Generator, *, name: str, whole: bool) -> Scene | None:
    n = int(rng.integers(5, 11))
    big_l = float(rng.uniform(100.0, 160.0))
    diameter = big_l / 5.0
    if rng.random() < 0.5:
        radius = big_l * float(rng.uniform(2.5, 4.0))
        drum = DrumBase(np.array([0.0, 0.0, 0.0]), radius, np.array([0.0, 1.0, 0.0]))
        start = np.array([radius, 0.0, 0.0])
        base_pts = drum.base_points(start, n, big_l)
        base: DrumBase | PointsBase = drum
    else:
        base_pts = np.column_stack([np.arange(-n, 1) * big_l, np.zeros(n + 1), np.zeros(n + 1)])
        base = PointsBase(base_pts)
    lines = int(rng.integers(4, 7))
    direction = base_pts[-1] - base_pts[-2]
    direction /= np.linalg.norm(direction)
    path = [base_pts[-1]]
    for _ in range(lines):
        turn = math.radians(float(rng.uniform(5.0, 25.0)))
        normal = rng.normal(size=3)
        normal -= normal @ direction * direction
        normal /= np.linalg.norm(normal)
        direction = math.cos(turn) * direction + math.sin(turn) * normal
        step = big_l if whole else big_l * float(rng.uniform(0.6, 1.6))
        path.append(path[-1] + step * direction)
    path_arr = np.array(path)
    robot = Robot(n_links=n, link_length=big_l, link_diameter=diameter, base=base)
    scene = Scene(robot, path_arr, (), Limits(50.0, 500.0, 0.02), name)
    solver = SlidingControlPoints.from_scene(scene)
    check = solver.solve(np.linspace(0.0, solver.path_length, 200))
    if any(v.fatal for v in check.violations):
        return None
    spheres = _spheres_outside(rng, solver, diameter=diameter)
    return dataclasses.replace(scene, obstacles=tuple(spheres))


def _spheres_outside(
    rng: np.random.Generator, solver: SlidingControlPoints, *, diameter: float
) -> list[Sphere]:
    """Spheres just outside the control region, beside random points of the control polyline."""
    ctrl = solver.control_points
    seg = np.diff(ctrl, axis=0)
    region = ControlRegion.from_points(ctrl, diameter=diameter)
    # Beside the path's lines only, and a link away from the base: wound links ride the
    # drum circle, up to its sagitta outside the base chords' region (the drum is there).
    base = ControlRegion.from_points(solver.base_points, diameter=diameter + 2 * solver.link_length)
    first = solver.n_links
    out: list[Sphere] = []
    for k in range(60):
        i = int(rng.integers(first, seg.shape[0]))
        u = seg[i] / np.linalg.norm(seg[i])
        side = rng.normal(size=3)
        side -= side @ u * u
        side /= np.linalg.norm(side)
        radius = float(rng.uniform(10.0, 40.0))
        gap = float(rng.uniform(1.0, 20.0))
        center = ctrl[i] + float(rng.random()) * seg[i] + side * (diameter / 2 + radius + gap)
        sphere = Sphere(center, radius, name=f"s{k}")
        if check_region(region, [sphere]).clear and check_region(base, [sphere]).clear:
            out.append(sphere)
        if len(out) >= 20:
            break
    return out


# ============================================================================ runs


@dataclasses.dataclass(frozen=True)
class SceneResult:
    """Every method's metrics on one scene, and R-SCP's motion times.

    Attributes:
        name: the scene.
        metrics: Table I metrics per method (:data:`METHODS`).
        seconds: wall time of each method's whole run (s).
        trajectory: R-SCP's trajectory (``optimal``).
        paper: R-SCP's trajectory (``paper``).
        toppra: the toppra reference durations (relaxed, inner) (s), or None.
    """

    name: str
    metrics: dict[str, FollowingMetrics]
    seconds: dict[str, float]
    trajectory: Trajectory
    paper: Trajectory
    toppra: tuple[float, float] | None


def run_scene(
    scene: Scene,
    *,
    with_toppra: bool = True,
    gs_iterations: int = 10,
    toppra_spacing: float | None = None,
) -> SceneResult:
    """Run GS, SEG, SCP and R-SCP (both modes) on one scene, uncoiling the whole path."""
    solver = SlidingControlPoints.from_scene(scene)
    solver.follow(0.0)  # windows and query built once, outside every timing
    solver.query()
    lim = scene.limits
    request = head_sequence(start=0.0, stop=solver.path_length, speed=lim.v_max, period=lim.period)
    h = request.head_lengths
    diameter = scene.robot.link_diameter
    obstacles = obstacles_outside_region(solver, scene.obstacles, diameter=diameter)
    gs = GradientSearch(solver, iterations=gs_iterations)
    steps = {"GS": gs.step, "SEG": GeometricSegmentation(solver).step, "SCP": solver.follow}
    metrics: dict[str, FollowingMetrics] = {}
    seconds: dict[str, float] = {}
    for name, step in steps.items():
        run_timed(step, h[:WARM_UP_CYCLES])
        gs.reset()
        joints, seconds[name] = run_timed(step, h)
        metrics[name] = following_metrics(
            joints,
            h,
            solver=solver,
            obstacles=obstacles,
            diameter=diameter,
            cycle_seconds=seconds[name] / len(h),
        )
    # The paper's limits: v_max and a_max on the joint points. The robot's cable and drum
    # limits (which scdm.plan holds too) are not part of Table I, and toppra's reference
    # knows nothing of them.
    limits = MotionLimits.from_scene(scene, actuators=False)
    plans: dict[str, Trajectory] = {}
    for method in ("optimal", "paper"):
        name = f"R-SCP {method}"
        rscp(solver, request, limits=limits, method=method)  # the warm-up
        t0 = time.perf_counter()
        plans[method] = rscp(solver, request, limits=limits, method=method)
        seconds[name] = time.perf_counter() - t0
        traj = plans[method]
        metrics[name] = following_metrics(
            traj.joints,
            traj.head_lengths,
            solver=solver,
            obstacles=obstacles,
            diameter=diameter,
            cycle_seconds=seconds[name] / traj.n_samples,
        )
    reference = toppra_reference(solver, limits, spacing=toppra_spacing) if with_toppra else None
    return SceneResult(scene.name, metrics, seconds, plans["optimal"], plans["paper"], reference)


def run_table(
    scenes: list[Scene],
    *,
    with_toppra: bool = True,
    gs_iterations: int = 10,
    toppra_spacing: float | None = None,
) -> list[SceneResult]:
    """:func:`run_scene` on every scene."""
    return [
        run_scene(
            s, with_toppra=with_toppra, gs_iterations=gs_iterations, toppra_spacing=toppra_spacing
        )
        for s in scenes
    ]


def default_scenes(*, generated: int = 20, seed: int = 0) -> list[Scene]:
    """The demo scene and ``generated`` seeded random scenes."""
    from scdm.scene import demo_scene_path

    return [Scene.load(demo_scene_path()), *generated_scenes(generated, seed=seed)]


# ============================================================================ toppra


#: Unit directions of the polyhedral approximation of the acceleration ball:
#: the 3 axes, 6 face diagonals and 4 body diagonals of a cube (26 facets).
_DIRECTIONS = np.array(
    [d for d in itertools.product((-1, 0, 1), repeat=3) if any(d) and next(x for x in d if x) > 0],
    dtype=float,
)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)


@functools.cache
def _inner_factor() -> float:
    """1 / R, R the largest |a| with |n . a| <= 1 for all directions: shrinks it inside the ball."""
    from scipy.optimize import linprog

    best = 0.0
    for signs in itertools.product((-1.0, 1.0), repeat=3):  # vertices lie in some octant
        c = -np.array(signs)
        res = linprog(
            c,
            A_ub=np.vstack([_DIRECTIONS, -_DIRECTIONS]),
            b_ub=np.ones(2 * len(_DIRECTIONS)),
            bounds=[(None, None)] * 3,
        )
        best = max(best, float(np.linalg.norm(res.x)))
    # The farthest vertex along any octant direction bounds the farthest vertex overall
    # only approximately; sample directions to be safe.
    rng = np.random.default_rng(0)
    for u in rng.normal(size=(20000, 3)):
        u /= np.linalg.norm(u)
        best = max(best, 1.0 / float(np.abs(_DIRECTIONS @ u).max()))
    return 1.0 / best


def toppra_reference(
    solver: SlidingControlPoints, limits: MotionLimits, *, spacing: float | None = None
) -> tuple[float, float]:
    """A time-optimal reference for uncoiling the whole path, by toppra: not a lower bound.

    toppra solves a neighbouring continuous problem, not R-SCP's sampled
    one: the path is J(s), s the head distance, as a cubic spline through
    ``follow()`` every ``spacing`` (default v_max T: each kink of J(s) is
    spread over one cycle's travel at full speed, as the samples see it), so
    its optimum moves with the spacing (the spline rounds the kinks of J(s)
    differently) and R-SCP, held to its limits on its own samples, may beat
    it. Speeds are limited exactly: the spline also carries every joint's arc
    length w_j(s) (cumulative |Delta J_j|), whose rate is the joint's speed,
    with the first-order bound |w_j'| sdot <= v_max. The acceleration limit
    |J_j''| <= a_max is a ball, not a box; toppra gets it as a polyhedron:
    the projections n . J_j on 13 directions (axes, face and body diagonals)
    with |n . J_j''| <= a_max contain the ball (the relaxed reference), and
    with a_max / R (R = 1.13, the polytope's largest radius) they lie inside
    it (the inner reference). The head speed is the head's own arc-length
    rate, held by the same bound. Constraints are enforced at the gridpoints
    (collocation) with toppra's seidel solver, in metres; where that solver
    still fails numerically (it returns NaN), the grid is shifted by a few
    per cent and the solve repeated.

    Returns:
        ``(relaxed, inner)`` durations (s) of the spline path from rest to
        rest, relaxed <= inner; NaN when no grid worked.
    """
    step = limits.v_max * limits.period if spacing is None else spacing
    for factor in (1.0, 0.97, 1.03, 0.94, 1.06):
        relaxed, inner = _toppra_solve(solver, limits, step * factor)
        if math.isfinite(relaxed) and math.isfinite(inner):
            return relaxed, inner
    return math.nan, math.nan


def _toppra_solve(
    solver: SlidingControlPoints, limits: MotionLimits, step: float
) -> tuple[float, float]:
    import toppra
    import toppra.algorithm as ta
    import toppra.constraint as tc

    total = solver.path_length
    s = np.linspace(0.0, total, max(16, math.ceil(total / step)) + 1)
    joints = solver.follow(s)  # (G, N + 1, 3)
    arc = np.concatenate(
        [
            np.zeros((1, joints.shape[1])),
            np.cumsum(np.linalg.norm(np.diff(joints, axis=0), axis=-1), axis=0),
        ]
    )
    proj = np.einsum("gjk,dk->gjd", joints, _DIRECTIONS).reshape(len(s), -1)
    # toppra in metres: its seidel solver works to absolute tolerances, which
    # millimetre-sized numbers (x = sdot^2 up to 1e4) defeat.
    k = 1e-3
    path = toppra.SplineInterpolator(s * k, np.hstack([arc, proj]) * k)
    n_w, n_p = arc.shape[1], proj.shape[1]
    speed = _speed_constraint(tc, n_w, limits.v_max * k, n_w + n_p)
    collocation = tc.DiscretizationType.Collocation
    out = []
    for scale in (1.0, _inner_factor()):
        alim = np.concatenate([np.full(n_w, 1e3), np.full(n_p, limits.a_max * k * scale)])
        inst = ta.TOPPRA(
            [speed, tc.JointAccelerationConstraint(alim, discretization_scheme=collocation)],
            path,
            gridpoints=s * k,
            solver_wrapper="seidel",
        )
        sd = inst.compute_parameterization(0.0, 0.0, return_data=True)[1]
        if sd is None or not np.isfinite(sd).all():
            return math.nan, math.nan
        out.append(float(np.sum(2.0 * np.diff(s * k) / (sd[1:] + sd[:-1]))))
    return out[0], out[1]


def _speed_constraint(tc: Any, dims: int, v_max: float, dof: int) -> Any:
    """toppra's first-order bound sdot^2 <= (v_max / max_j |w_j'(s)|)^2 on the first ``dims``."""

    class SpeedConstraint(tc.LinearConstraint):
        def __init__(self) -> None:
            super().__init__()
            self.dof = dof

        def compute_constraint_params(self, path: Any, gridpoints: np.ndarray) -> tuple:
            rate = np.abs(path(gridpoints, 1)[:, :dims]).max(axis=1)
            xbound = np.column_stack(
                [np.zeros(len(gridpoints)), (v_max / np.maximum(rate, 1e-12)) ** 2]
            )
            return None, None, None, None, None, None, xbound

    return SpeedConstraint()


# ============================================================================ tables


COLUMNS = ("time_ms", "path_error", "tip_error", "velocity", "angle", "collision_pct")


def aggregate(results: list[SceneResult], method: str) -> dict[str, Stat]:
    """One method's columns over the scenes: Avg. over all cycles, Max. the worst scene's mean."""
    ms = [r.metrics[method] for r in results]
    cycles = np.array([m.cycles for m in ms], float)

    def pooled(scene_means: np.ndarray) -> Stat:
        return Stat(float((scene_means * cycles).sum() / cycles.sum()), float(scene_means.max()))

    def means(get: Any) -> np.ndarray:
        return np.array([get(m).mean for m in ms])

    return {
        "time_ms": pooled(np.array([r.seconds[method] for r in results]) / cycles * 1e3),
        "path_error": pooled(means(lambda m: m.path_error)),
        "tip_error": pooled(means(lambda m: m.tip_error)),
        "velocity": pooled(means(lambda m: m.velocity)),
        "angle": pooled(means(lambda m: m.angle)),
        "collision_pct": pooled(np.array([m.collision_rate for m in ms]) * 100.0),
    }


def worst_cycles(results: list[SceneResult], method: str) -> dict[str, float]:
    """The worst single cycle of any scene: PE, TE, velocity, angle, and the worst PE element."""
    ms = [r.metrics[method] for r in results]
    return {
        "path_error": max(m.path_error.max for m in ms),
        "element_error": max(m.element_error_max for m in ms),
        "tip_error": max(m.tip_error.max for m in ms),
        "velocity": max(m.velocity.max for m in ms),
        "angle": max(m.angle.max for m in ms),
    }


def table1_markdown(results: list[SceneResult]) -> str:
    """The paper's Table I from our runs (two rows per method: Avg. and Max., module doc)."""
    lines = [
        "| Method | | Time (ms) | Path Error (mm) | Tip Error (mm) | Velocity (mm/u) "
        "| Angle (deg) | Collision (%) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for method in METHODS:
        agg = aggregate(results, method)
        for label, pick in (("Avg.", "mean"), ("Max.", "max")):
            cells = [_fmt(getattr(agg[k], pick)) for k in COLUMNS]
            lines.append(
                f"| {method if label == 'Avg.' else ''} | {label} | " + " | ".join(cells) + " |"
            )
    return "\n".join(lines)


def worst_cycle_markdown(results: list[SceneResult]) -> str:
    """Per method, the worst single cycle over all scenes (:func:`worst_cycles`)."""
    lines = [
        "| Method | Path Error (mm) | largest element error (mm) | Tip Error (mm) "
        "| Velocity (mm/u) | Angle (deg) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for method in METHODS:
        w = worst_cycles(results, method)
        cells = [_fmt(w[k]) for k in ("path_error", "element_error", "tip_error", "velocity")]
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {_fmt(w['angle'])} |")
    return "\n".join(lines)


def optimality_markdown(results: list[SceneResult]) -> str:
    """Per scene: R-SCP's motion time against the toppra reference, and what it breaks."""
    lines = [
        "| scene | samples | R-SCP (s) | paper (s) | toppra relaxed (s) | toppra inner (s) "
        "| R-SCP / toppra | paper / toppra | R-SCP motion violations | paper motion violations "
        "| plan (ms) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        lo, hi = r.toppra if r.toppra else (math.nan, math.nan)
        traj, paper = r.trajectory, r.paper
        lines.append(
            f"| {r.name} | {traj.n_samples} | {traj.duration:.2f} | {paper.duration:.2f} "
            f"| {lo:.2f} | {hi:.2f} | {traj.duration / lo:.3f} | {paper.duration / lo:.3f} "
            f"| {_fixable(traj)} | {_fixable(paper)} "
            f"| {r.seconds['R-SCP optimal'] * 1e3:.1f} |"
        )
    return "\n".join(lines)


def summary(results: list[SceneResult]) -> dict[str, Any]:
    """Headline figures: ratios to the toppra reference (relaxed; None without it), violations."""
    ratios = [r.trajectory.duration / r.toppra[0] for r in results if r.toppra]
    paper = [r.paper.duration / r.toppra[0] for r in results if r.toppra]
    return {
        "scenes": len(results),
        "rscp_ratio_min": min(ratios) if ratios else None,
        "rscp_ratio_max": max(ratios) if ratios else None,
        "rscp_ratio_mean": float(np.mean(ratios)) if ratios else None,
        "paper_ratio_median": float(np.median(paper)) if paper else None,
        "paper_ratio_max": max(paper) if paper else None,
        "rscp_motion_violations": sum(_fixable(r.trajectory) for r in results),
        "paper_motion_violations": sum(_fixable(r.paper) for r in results),
        "paper_scenes_with_violations": sum(1 for r in results if _fixable(r.paper)),
    }


def _fixable(traj: Trajectory) -> int:
    return sum(1 for i in traj.issues if i.fixable)


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    if abs(x) < 0.01:
        return f"{x:.2g}"
    return f"{x:.3g}" if abs(x) < 100 else f"{x:.0f}"


def build_parser() -> argparse.ArgumentParser:
    """The arguments of ``python -m benchmarks.reproduction.table1``."""
    t = argparse.ArgumentParser(
        prog="python -m benchmarks.reproduction.table1",
        description="GS, SEG, SCP and R-SCP on the demo and generated scenes (the paper's "
        "Table I), and R-SCP against the toppra reference.",
    )
    t.add_argument("--scenes", type=int, default=20, help="generated scenes (default 20)")
    t.add_argument("--seed", type=int, default=0, help="seed of the generated scenes")
    t.add_argument("--no-toppra", action="store_true", help="skip the toppra comparison")
    t.add_argument("--no-demo", action="store_true", help="generated scenes only")
    t.add_argument(
        "--gs-iterations",
        type=int,
        default=10,
        help="GS's Levenberg-Marquardt budget per control cycle (default 10)",
    )
    t.add_argument(
        "--toppra-spacing",
        type=float,
        default=None,
        help="spacing (mm) of toppra's spline samples (default v_max T)",
    )
    t.add_argument("--json", action="store_true", help="print the figures as JSON instead")
    return t


def main(argv: Sequence[str] | None = None) -> int:
    """Run Table I; returns the exit status (2 for unusable arguments)."""
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except ScdmError as exc:
        for problem in exc.problems:
            print(f"error: {problem}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    if args.scenes < 0:
        raise InputError(Problem("--scenes", f"must not be negative, got {args.scenes}"))
    if args.gs_iterations < 1:
        raise InputError(
            Problem("--gs-iterations", f"must be at least 1, got {args.gs_iterations}")
        )
    spacing = args.toppra_spacing
    if spacing is not None and not (math.isfinite(spacing) and spacing > 0.0):
        raise InputError(Problem("--toppra-spacing", f"must be positive, got {spacing}"))
    with_toppra = not args.no_toppra
    if with_toppra:
        try:
            import toppra  # noqa: F401
        except ImportError:
            print("toppra is not installed: skipping the time-optimal comparison", file=sys.stderr)
            with_toppra = False
    if args.no_demo:
        scenes = generated_scenes(args.scenes, seed=args.seed)
    else:
        scenes = default_scenes(generated=args.scenes, seed=args.seed)
    if not scenes:
        raise InputError(Problem("--scenes", "no scenes to run"))
    t0 = time.perf_counter()
    results = run_table(
        scenes, with_toppra=with_toppra, gs_iterations=args.gs_iterations, toppra_spacing=spacing
    )
    head = summary(results)
    if args.json:
        json.dump({"summary": head, "scenes": _per_scene(results)}, sys.stdout, default=_jsonable)
        sys.stdout.write("\n")
        return 0
    cycles = sum(r.metrics["SCP"].cycles for r in results)
    print(f"## Table I: {len(results)} scenes, {cycles} control cycles of SCP\n")
    print(table1_markdown(results))
    print("\nAvg.: mean over all cycles of all scenes; Max.: the worst scene's mean.\n")
    print("## The worst single cycle of any scene\n")
    print(worst_cycle_markdown(results))
    print()
    if with_toppra:
        print("## R-SCP against the toppra reference (a neighbouring problem, not a bound)\n")
        print(optimality_markdown(results))
        print()
    for key, value in head.items():
        text = "-" if value is None else f"{value:.4f}" if isinstance(value, float) else value
        print(f"| {key} | {text} |")
    print(f"\n({time.perf_counter() - t0:.1f} s)")
    return 0


def _per_scene(results: list) -> list[dict]:
    return [
        {
            "scene": r.name,
            "metrics": {k: m.to_dict() for k, m in r.metrics.items()},
            "rscp_duration": r.trajectory.duration,
            "paper_duration": r.paper.duration,
            "toppra": list(r.toppra) if r.toppra else None,
            "seconds": r.seconds,
        }
        for r in results
    ]


def _jsonable(x: object) -> object:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


__all__ = [
    "COLUMNS",
    "METHODS",
    "WARM_UP_CYCLES",
    "SceneResult",
    "aggregate",
    "default_scenes",
    "generated_scenes",
    "optimality_markdown",
    "run_scene",
    "run_table",
    "summary",
    "table1_markdown",
    "toppra_reference",
    "worst_cycle_markdown",
    "worst_cycles",
]


if __name__ == "__main__":
    raise SystemExit(main())
