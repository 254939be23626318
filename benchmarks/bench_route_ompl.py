"""OMPL against the route's own grid, for the one sub-problem OMPL's planners pose: a free path.

Run ``pip install ompl`` (OMPL 2.x, not a dependency of scdm) and then
``python -m benchmarks.bench_route_ompl`` (about 4 minutes on a 2-core machine).

The route's yardstick, the shortest free path of the body's tube from path[0]
to the goal, is a point path in R^3 among obstacles grown by the body's
radius and the margin: what OMPL's geometric planners solve. For each bundled
scene and the goals of ``benchmarks.bench_route`` (the scene's own path end
and 20 goals ahead, seed 0; goals inside an obstacle skipped) it times

* ours: ``FreeGrid.build`` + ``node_path`` + ``pulled_length``, as
  ``scdm.route.route`` calls them;
* OMPL RRTConnect (1 s budget) then ``simplifySolution()``, and BIT* (one
  1 s run), on ``RealVectorStateSpace(3)`` in the same box, with
  ``Clearance.points`` as the state validity checker and
  ``Clearance.segments`` as the motion validator (both Python callbacks).

and prints, per scene, the time and length (median / worst), the lengths'
ratio to ours, how many paths have a segment that is not clear, and the share
of OMPL's time spent in the Python callbacks. OMPL's sampling is seeded once
(``RNG.setSeed``) but budgets are in seconds, so runs repeat only up to timing.
What it does not measure: the body's own constraints (lines one link long,
the turn bound, the base's last line), which OMPL has no state space for.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time

import numpy as np

from benchmarks.bench_route import goals_ahead
from scdm import Scene
from scdm.route.free_space import Clearance, FreeGrid, pulled_length, reach_box
from scdm.scene import bundled_scene_names, bundled_scene_path

MARGIN = 10.0
BUDGET_S = 1.0
SEED = 12345


def _length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def _blocked(points: np.ndarray, clearance: Clearance) -> bool:
    return bool((clearance.segments(points[:-1], points[1:]) <= 0.0).any())


def ours(scene: Scene, clearance: Clearance, goal: np.ndarray) -> dict | None:
    robot = scene.robot
    start = scene.path[0]
    t0 = time.perf_counter()
    grid = FreeGrid.build(
        clearance,
        start=start,
        goal=goal,
        reach=robot.n_links * robot.link_length,
        step=0.5 * robot.link_length,
    )
    nodes = grid.node_path(start)
    if nodes is None:
        return None
    pulled, length = pulled_length(np.vstack([start, nodes[1:-1], goal]), clearance)
    return {"s": time.perf_counter() - t0, "length": length, "blocked": _blocked(pulled, clearance)}


def ompl_run(scene: Scene, clearance: Clearance, goal: np.ndarray, planner: str) -> dict | None:
    from ompl import base as ob
    from ompl import geometric as og

    robot = scene.robot
    start = scene.path[0]
    reach = robot.n_links * robot.link_length
    centre = 0.5 * (start + goal)
    half = reach_box(start, goal, reach) + robot.link_length
    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for i in range(3):
        bounds.setLow(i, float(centre[i] - half[i]))
        bounds.setHigh(i, float(centre[i] + half[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    spent = [0.0]

    def valid(state) -> bool:
        t = time.perf_counter()
        ok = bool(clearance.points(np.array([state[0], state[1], state[2]]))[0] > 0.0)
        spent[0] += time.perf_counter() - t
        return ok

    class Segments(ob.MotionValidator):
        def checkMotion(self, a, b) -> bool:  # noqa: N802 (OMPL's name)
            t = time.perf_counter()
            ok = bool(
                clearance.segments(np.array([[a[0], a[1], a[2]]]), np.array([[b[0], b[1], b[2]]]))[
                    0
                ]
                > 0.0
            )
            spent[0] += time.perf_counter() - t
            return ok

    si.setStateValidityChecker(valid)
    validator = Segments(si)
    si.setMotionValidator(validator)
    si.setup()
    setup = og.SimpleSetup(si)
    a, b = space.allocState(), space.allocState()
    for i in range(3):
        a[i], b[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(a, b)
    setup.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    setup.setPlanner(og.RRTConnect(si) if planner == "RRTConnect" else og.BITstar(si))
    setup.setup()
    spent[0] = 0.0
    t0 = time.perf_counter()
    setup.solve(BUDGET_S)
    if not setup.haveExactSolutionPath():
        return None
    if planner == "RRTConnect":
        setup.simplifySolution()
    elapsed = time.perf_counter() - t0
    points = np.array([[s[0], s[1], s[2]] for s in setup.getSolutionPath().getStates()])
    return {
        "s": elapsed,
        "length": _length(points),
        "blocked": _blocked(points, clearance),
        "share": spent[0] / elapsed if elapsed > 0 else math.nan,
    }


def _mw(values: list[float]) -> str:
    return f"{statistics.median(values):.3g} / {max(values):.3g}" if values else "-"


def main() -> None:
    from ompl import util as ou

    ou.RNG.setSeed(SEED)
    ou.setLogLevel(ou.LOG_WARN)
    print(
        "| scene | method | found | time median / worst (s) | length / ours, median / worst "
        "| paths with a segment not clear | time in Python callbacks |"
    )
    print("|---|---|---|---|---|---|---|")
    for name in bundled_scene_names():
        scene = Scene.load(bundled_scene_path(name))
        robot = scene.robot
        clearance = Clearance(tuple(scene.obstacles), 0.5 * robot.link_diameter, MARGIN)
        goals = [g for g in [scene.path[-1], *goals_ahead(scene, 20)] if clearance.points(g)[0] > 0]
        rows: dict[str, list[tuple[dict, dict]]] = {"RRTConnect": [], "BIT*": []}
        mine = []
        for goal in goals:
            grid = ours(scene, clearance, goal)
            if grid is None:
                continue
            mine.append(grid)
            for planner in rows:
                run = ompl_run(scene, clearance, goal, planner)
                if run is not None:
                    rows[planner].append((grid, run))
        print(
            f"| {name} | grid + pull | {len(mine)}/{len(goals)} | {_mw([m['s'] for m in mine])} "
            f"| 1 | {sum(m['blocked'] for m in mine)} | - |"
        )
        for planner, runs in rows.items():
            print(
                f"| {name} | {planner} | {len(runs)}/{len(mine)} "
                f"| {_mw([r['s'] for _, r in runs])} "
                f"| {_mw([r['length'] / g['length'] for g, r in runs])} "
                f"| {sum(r['blocked'] for _, r in runs)} "
                f"| {statistics.median([r['share'] for _, r in runs]):.0%} |"
            )
    sys.stdout.flush()
    os._exit(0)  # OMPL's bindings report their objects at interpreter exit: skip it


if __name__ == "__main__":
    main()
