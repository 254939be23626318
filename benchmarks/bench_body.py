"""Figures of the executed body: the exit hand-over and the region that holds it.

Run ``python -m benchmarks.bench_body`` (also part of ``benchmarks/run.py``).
On the bundled scenes and on 20 generated drum scenes like the ones the
hand-over was designed against (12 links of 200 mm, drum r = 420 mm, 20 lines
of 20 to 300 mm turning up to 20 degrees; seeds 0..19), it prints:

* continuity: the largest joint move between head lengths 0.5 mm apart,
  divided by 0.5 mm (the bound is 5);
* exactness: the worst relative link-length error and the worst distance of
  a wound joint from the drum circle;
* the deviation of the free joints from Algorithm 2's (max, mean) and the
  largest miss of the exit at a release (Algorithm 2's corner cut there);
* the region: pieces beyond the paper's blocks, its volume against the
  paper's region (Monte Carlo, 50,000 points), build time, and whether
  every link at 3,000 random head lengths lies inside;
* R-SCP: the uncoil of each scene checked by finite differences.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from scdm import Scene, SlidingControlPoints
from scdm.motion import MotionLimits, rscp
from scdm.motion.sequences import head_sequence
from scdm.motion.trajectory import finite_differences
from scdm.safety import ControlRegion, check_body_in_region
from scdm.scene import bundled_scene_names, bundled_scene_path
from scdm.scene.robot import DrumBase

STEP = 0.5  # mm between the head lengths of the continuity sweep


def generated_scene(seed: int) -> SlidingControlPoints:
    """A drum scene of the issue's kind: lines 20-300 mm, turns up to 20 degrees."""
    rng = np.random.default_rng(seed)
    n, big_l, radius = 12, 200.0, 420.0
    drum = DrumBase(np.zeros(3), radius, np.array([0.0, 1.0, 0.0]))
    base = drum.base_points(np.array([radius, 0.0, 0.0]), n, big_l)
    heading = base[-1] - base[-2]
    heading /= np.linalg.norm(heading)
    points = [base[-1]]
    for _ in range(20):
        normal = rng.normal(size=3)
        normal -= normal.dot(heading) * heading
        normal /= np.linalg.norm(normal)
        turn = np.radians(rng.uniform(0.0, 20.0))
        heading = np.cos(turn) * heading + np.sin(turn) * normal
        points.append(points[-1] + rng.uniform(20.0, 300.0) * heading)
    return SlidingControlPoints(base, np.array(points), big_l, drum=drum)


def body_figures(scp: SlidingControlPoints) -> dict[str, float]:
    """Continuity, exactness and deviation from Algorithm 2 over the whole path."""
    h = np.linspace(0.0, scp.path_length, int(np.ceil(scp.path_length / STEP)) + 1)
    sol = scp.solve(h)
    joints, raw = sol.joints, scp.follow(h, raw=True)
    move = np.linalg.norm(np.diff(joints, axis=0), axis=2).max(axis=1) / np.diff(h)
    links = np.linalg.norm(np.diff(joints, axis=1), axis=2) / scp.link_length - 1.0
    out = {
        "ratio": float(move.max()),
        "link_error": float(np.abs(links).max()),
        "circle_error": 0.0,
        "dev_max": 0.0,
        "dev_mean": 0.0,
        "exit_miss": 0.0,
    }
    schedule = scp.query().schedule
    if scp.drum is None or schedule is None:
        return out
    wound = np.arange(scp.n_links + 1)[None, :] < sol.wound[:, None]
    rel = joints - scp.drum.center
    axial = rel @ scp.drum.axis
    radial = np.linalg.norm(rel - axial[..., None] * scp.drum.axis, axis=-1)
    off = np.hypot(axial, radial - scp.drum.radius)
    dev = np.linalg.norm(joints - raw, axis=2)[~wound]
    out.update(
        circle_error=float(np.where(wound, off, 0.0).max()),
        dev_max=float(dev.max()),
        dev_mean=float(dev.mean()),
        exit_miss=float(np.linalg.norm(schedule.offset, axis=1).max()),
    )
    return out


def region_figures(scp: SlidingControlPoints, diameter: float) -> dict[str, float]:
    """The region that holds the body: pieces, volume ratio, build time, containment."""
    ControlRegion.holding(scp, diameter=diameter)  # warm-up: imports, windows, schedule
    start = time.perf_counter()
    region = ControlRegion.holding(scp, diameter=diameter)
    build = time.perf_counter() - start
    paper = ControlRegion.from_points(scp.control_points, diameter=diameter)
    rng = np.random.default_rng(0)
    points = scp.control_points
    lo, hi = points.min(axis=0) - diameter, points.max(axis=0) + diameter
    sample = rng.uniform(lo, hi, size=(50_000, 3))
    ratio = (region.signed_distance(sample) <= 0).sum() / max(
        (paper.signed_distance(sample) <= 0).sum(), 1
    )
    sol = scp.solve(rng.uniform(0.0, scp.path_length, 3000))
    held = check_body_in_region(sol.joints[sol.ok], region, diameter=diameter).all_inside
    paper_excess = check_body_in_region(sol.joints[sol.ok], paper, diameter=diameter).max_excess
    return {
        "pieces": float(region.n_pieces),
        "volume_ratio": float(ratio),
        "build_ms": 1e3 * build,
        "held": float(held),
        "paper_excess": float(paper_excess),
    }


def motion_figures(scp: SlidingControlPoints) -> dict[str, float]:
    """R-SCP uncoil at v_max 50 mm/s, a_max 500 mm/s^2, T = 20 ms, checked on its samples."""
    lim = MotionLimits(v_max=50.0, a_max=500.0, period=0.02)
    request = head_sequence(start=0.0, stop=scp.path_length, speed=lim.v_max, period=lim.period)
    traj = rscp(scp, request, limits=lim)
    v, a = finite_differences(traj.joints, lim.period)
    return {"v_ratio": float(v.max() / lim.v_max), "a_ratio": float(a.max() / lim.a_max)}


def main() -> None:
    scenes = [Scene.load(bundled_scene_path(name)) for name in bundled_scene_names()]
    rows = [
        (scene.name, SlidingControlPoints.from_scene(scene), scene.robot.link_diameter)
        for scene in scenes
    ]
    rows += [(f"generated {seed}", generated_scene(seed), 40.0) for seed in range(20)]
    print("## The executed body (python -m benchmarks.bench_body)")
    print(
        "| scene | move / head | link err | circle err (mm) | dev. from Alg. 2 max / mean (mm)"
        " | exit miss (mm) | pieces | volume / paper | region build (ms) | body inside"
        " | paper region excess (mm) | R-SCP v / v_max, a / a_max |"
    )
    print("|" + " --- |" * 12)
    summary: dict[str, list[float]] = {}
    for name, scp, diameter in rows:
        body = body_figures(scp)
        region = region_figures(scp, diameter)
        motion = motion_figures(scp)
        for key, value in {**body, **region, **motion}.items():
            summary.setdefault(key, []).append(value)
        print(
            f"| {name} | {body['ratio']:.2f} | {body['link_error']:.1e} | "
            f"{body['circle_error']:.1e} | {body['dev_max']:.1f} / {body['dev_mean']:.2f} | "
            f"{body['exit_miss']:.1f} | {region['pieces']:.0f} | {region['volume_ratio']:.2f} | "
            f"{region['build_ms']:.0f} | {'yes' if region['held'] else 'NO'} | "
            f"{region['paper_excess']:.1f} | {motion['v_ratio']:.3f}, {motion['a_ratio']:.3f} |"
        )
    generated = slice(len(rows) - 20, len(rows))
    print()
    print("Generated scenes, worst (median):")
    for key in ("ratio", "dev_max", "dev_mean", "exit_miss", "volume_ratio", "build_ms"):
        values = summary[key][generated]
        print(f"- {key}: {max(values):.3g} ({statistics.median(values):.3g})")
    print(f"- body inside the region on all: {all(summary['held'])}")


if __name__ == "__main__":
    main()
