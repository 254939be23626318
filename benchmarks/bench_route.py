"""Figures of ``scdm.route``: how long a route and a repair take, and how short routes are.

Run ``python -m benchmarks.bench_route`` (about 20 s on a 2-core machine).
For each bundled scene (the demo has 80 spheres) it routes to the scene's
own path end and to 20 goals ahead of the base (seed 0: 500 to 1,900 mm ahead,
up to half that aside and a third up or down), and prints per scene: routes
found and refused, the time per route (median and worst, refusals included),
and the route's length against the shortest free path of the tube (the grid's
string-pulled path: an estimate of the shortest) and the straight line, and
every refusal's reason. Then the route to the demo's own end, and the repair
of the demo: time, every point moved, clearance.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from scdm.route import NoRouteError, repair, route
from scdm.scene import bundled_scene_names, bundled_scene_path
from scdm.scene.scene_file import Scene

GOALS = 20


def ahead_frame(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """path[0], the base's last line's direction there, and two unit vectors across it."""
    start = scene.path[0]
    before = scene.robot.base_points(start)[-2]
    d = (start - before) / np.linalg.norm(start - before)
    across = np.cross(d, [0.0, 0.0, 1.0])
    if np.linalg.norm(across) < 1e-6:
        across = np.cross(d, [0.0, 1.0, 0.0])
    across /= np.linalg.norm(across)
    return start, d, across, np.cross(d, across)


def goals_ahead(scene: Scene, count: int, seed: int = 0) -> list[np.ndarray]:
    """Goals in front of the base's last line, as a user would set them."""
    rng = np.random.default_rng(seed)
    start, d, across, up = ahead_frame(scene)
    out = []
    for _ in range(count):
        ahead = rng.uniform(500.0, 1900.0)
        out.append(
            start
            + ahead * d
            + rng.uniform(-0.5, 0.5) * ahead * across
            + rng.uniform(-0.33, 0.33) * ahead * up
        )
    return out


def bench_scene(name: str) -> dict:
    scene = Scene.load(bundled_scene_path(name))
    times, ratios, straight, refused = [], [], [], []
    for goal in [scene.path[-1], *goals_ahead(scene, GOALS)]:
        t0 = time.perf_counter()
        try:
            found = route(scene, goal)
        except NoRouteError as exc:
            refused.append(exc.problems[0].message)
        else:
            ratios.append(found.ratio)
            straight.append(found.length / found.straight)
        times.append(time.perf_counter() - t0)
    return {
        "name": name,
        "found": len(ratios),
        "refused": len(refused),
        "reasons": refused,
        "median_s": statistics.median(times),
        "worst_s": max(times),
        "ratio_median": statistics.median(ratios) if ratios else float("nan"),
        "ratio_worst": max(ratios) if ratios else float("nan"),
        "straight_worst": max(straight) if straight else float("nan"),
    }


def main() -> None:
    print(
        "| scene | obstacles | routed | refused | time median / worst (s) | "
        "length / shortest free, median / worst | length / straight, worst |"
    )
    print("|---|---|---|---|---|---|---|")
    reasons: list[str] = []
    for name in bundled_scene_names():
        row = bench_scene(name)
        reasons += [f"{name}: {r}" for r in row["reasons"]]
        count = len(Scene.load(bundled_scene_path(name)).obstacles)
        print(
            f"| {name} | {count} | {row['found']} | {row['refused']} | "
            f"{row['median_s']:.2f} / {row['worst_s']:.2f} | "
            f"{row['ratio_median']:.3f} / {row['ratio_worst']:.3f} | "
            f"{row['straight_worst']:.3f} |"
        )
    print("\nrefusals:")
    for reason in reasons:
        print(f"  {reason}")
    demo = Scene.load(bundled_scene_path("ccdhrm_demo"))
    found = route(demo, demo.path[-1])
    print(
        f"\nroute to the demo's end: {found.length:.0f} mm, {found.ratio:.3f} x the shortest "
        f"free path, region {found.assessment.min_clearance:.1f} mm from "
        f"{found.assessment.nearest_obstacle}"
    )
    t0 = time.perf_counter()
    fixed = repair(demo)
    elapsed = time.perf_counter() - t0
    moved = ", ".join(f"path[{i}] {d:.1f}" for i, d in fixed.moved)
    print(
        f"repair of the demo: {elapsed:.1f} s, {len(fixed.moved)} of {len(demo.path) - 1} "
        f"points moved (mm: {moved}), region {fixed.assessment.min_clearance:.1f} mm "
        f"from the nearest sphere"
    )


if __name__ == "__main__":
    main()
