"""Timings of the safety-region code: region meshes, region checks, body checks.

Run ``python -m benchmarks.bench_safety`` (or through ``benchmarks/run.py``).
Figures are the median of several runs after one warm-up, on the demo scene
(13 drum base points and 12 path points, diameter 40 mm, 80 spheres) and on a
synthetic 1,000-point control polyline.
"""

from __future__ import annotations

import json
import pathlib
import statistics
import time
from collections.abc import Callable

import numpy as np
import trimesh

from scdm.safety import ControlRegion, check_body, check_body_in_region, check_region
from scdm.scene import demo_scene_path
from scdm.scene.obstacles import MeshObstacle, Sphere, parse_obstacles

ROOT = pathlib.Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "ccdhrm_reference_outputs.json"
DEMO_SCENE = demo_scene_path()
DIAMETER = 40.0


def _median_ms(fn: Callable[[], object], *, repeat: int = 7) -> float:
    """Median wall time of ``fn`` in milliseconds, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def _demo() -> tuple[np.ndarray, list[Sphere], np.ndarray, np.ndarray]:
    """Demo control points, spheres, and the reference joints with their head lengths."""
    reference = json.loads(REFERENCE.read_text())
    control_points = np.vstack([reference["base_points"], reference["path_points"]])
    obstacles, problems = parse_obstacles(json.loads(DEMO_SCENE.read_text())["obstacles"])
    if problems:
        raise SystemExit("; ".join(map(str, problems)))
    rows = [row for row in reference["scp"] if row["ok"]]
    joints = np.array([row["joints"] for row in rows])
    heads = np.array([row["head_length"] for row in rows])
    return control_points, obstacles, joints, heads


def _resample(joints: np.ndarray, heads: np.ndarray, cycles: int) -> np.ndarray:
    """Joint points at ``cycles`` evenly spaced head lengths, linearly interpolated."""
    grid = np.linspace(heads[0], heads[-1], cycles)
    flat = joints.reshape(len(heads), -1)
    out = np.stack([np.interp(grid, heads, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(cycles, *joints.shape[1:])


def _long_polyline(count: int, *, step: float = 200.0, seed: int = 0) -> np.ndarray:
    """A smooth random 3D walk of ``count`` points, ``step`` apart."""
    rng = np.random.default_rng(seed)
    heading = np.cumsum(rng.normal(scale=0.3, size=count - 1))
    climb = np.clip(np.cumsum(rng.normal(scale=0.1, size=count - 1)), -1.2, 1.2)
    dirs = np.stack(
        [np.cos(heading) * np.cos(climb), np.sin(heading) * np.cos(climb), np.sin(climb)], axis=1
    )
    return np.vstack([np.zeros(3), np.cumsum(step * dirs, axis=0)])


def _mesh_figures(label: str, control_points: np.ndarray) -> None:
    def build() -> None:
        ControlRegion.from_points(control_points, diameter=DIAMETER).mesh()

    region = ControlRegion.from_points(control_points, diameter=DIAMETER)
    mesh = region.mesh()
    middle = len(control_points) // 2
    moved = control_points[middle] + np.array([0.0, 0.0, 30.0])

    def update() -> None:
        region.with_point(middle, moved).mesh()

    print(
        f"region mesh, {label}: {len(control_points)} points, {region.n_blocks} blocks, "
        f"{len(mesh.faces)} faces, watertight={mesh.is_watertight}"
    )
    print(f"  cold build            {_median_ms(build, repeat=3):9.2f} ms")
    print(f"  one point moved       {_median_ms(update):9.2f} ms")


def _shell_figures(control_points: np.ndarray) -> None:
    """Region shells built as grids (:mod:`scdm.safety.shells`) against one hull per shell."""
    from scdm.safety.region import _ball_polytope, _convex_hull
    from scdm.safety.shells import grown_triangle_shells

    region = ControlRegion.from_points(control_points, diameter=DIAMETER)
    cores, radii = region.cores, np.full(len(region.cores), region.radius)
    for subdivisions in (1, 2):
        ball = _ball_polytope(subdivisions, "outer") * region.radius

        def grid(sub: int = subdivisions) -> None:
            grown_triangle_shells(cores, radii, subdivisions=sub, fit="outer")

        def hulls(ball: np.ndarray = ball) -> None:
            for core in cores[:100]:
                _convex_hull((core[:, None, :] + ball[None]).reshape(-1, 3))

        per_grid = 1e3 * _median_ms(grid, repeat=3) / len(cores)
        per_hull = 1e3 * _median_ms(hulls, repeat=3) / 100
        print(
            f"region shells, {len(cores)} blocks, {subdivisions} subdivisions: "
            f"grid {per_grid:.1f} us, qhull {per_hull:.0f} us per shell"
        )


def main() -> None:
    """Print the safety benchmark figures."""
    control_points, spheres, joints, heads = _demo()
    _mesh_figures("demo", control_points)
    _mesh_figures("synthetic", _long_polyline(1000))
    _shell_figures(_long_polyline(1000))

    region = ControlRegion.from_points(control_points, diameter=DIAMETER)
    report = check_region(region, spheres)
    timing = _median_ms(lambda: check_region(region, spheres))
    print(f"check_region, demo vs {len(spheres)} spheres: {timing:.2f} ms")
    print(
        f"  verdict: clear={report.clear}, {len({c.obstacle for c in report.contacts})} spheres "
        f"meet the region, min clearance {report.min_clearance:.3f} mm "
        f"({report.nearest_obstacle}, block {report.nearest_block})"
    )

    body = _resample(joints, heads, 1000)
    links = body.shape[1] - 1
    timing = _median_ms(lambda: check_body(body, spheres, diameter=DIAMETER), repeat=11)
    print(
        f"check_body, {len(spheres)} spheres x {links} links x {len(body)} cycles: "
        f"{timing:.2f} ms (target < 50 ms)"
    )

    reference = check_body(joints, spheres, diameter=DIAMETER)
    exits = check_body_in_region(joints, region, diameter=DIAMETER)
    timing = _median_ms(lambda: check_body_in_region(joints, region, diameter=DIAMETER))
    print(f"check_body_in_region, reference joints, {len(joints)} cycles: {timing:.2f} ms")
    print(
        f"  collision rate {reference.collision_rate:.3f}, "
        f"min clearance {reference.min_clearance:.3f} mm; {len(exits.exits())} link-cycles "
        f"leave the region, by at most {exits.max_excess:.3f} mm"
    )
    resampled = check_body_in_region(body, region, diameter=DIAMETER)
    timing = _median_ms(lambda: check_body_in_region(body, region, diameter=DIAMETER))
    print(
        f"check_body_in_region, {len(body)} interpolated cycles: {timing:.2f} ms "
        f"({len(resampled.exits())} of {resampled.inside.size} links leave the region)"
    )

    blob = trimesh.creation.icosphere(subdivisions=3, radius=150.0)
    blob.apply_translation(spheres[23].center)
    mesh = MeshObstacle(blob, "blob", "icosphere")
    few = body[::10]
    timing = _median_ms(lambda: check_body(few, [mesh], diameter=DIAMETER), repeat=3)
    print(
        f"check_body, {len(blob.faces)}-triangle mesh x {links} links x {len(few)} cycles: "
        f"{timing:.1f} ms"
    )

    long_region = ControlRegion.from_points(_long_polyline(1000), diameter=DIAMETER)
    rng = np.random.default_rng(1)
    points = long_region.control_points[rng.integers(0, 1000, 100_000)]
    points = points + rng.normal(scale=60.0, size=points.shape)
    timing = _median_ms(lambda: long_region.signed_distance(points), repeat=3)
    print(f"signed_distance, 100,000 points, 998 blocks: {timing:.1f} ms")


if __name__ == "__main__":
    main()
