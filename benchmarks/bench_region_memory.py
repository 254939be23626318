"""Memory over a long drag: 10,000 frames of one control point, each a ``with_point``.

Run ``python -m benchmarks.bench_region_memory [FRAMES]``. Each frame moves
one control point of the bundled feeder scene at random (as the app's drag
does), derives the region with :meth:`ControlRegion.with_point` and draws
its mesh (the app draws the moved blocks), keeping only the latest region,
as the app does. Prints the process's resident memory (RSS, from
``/proc/self/statm``) and the shells the latest region reaches, every tenth
of the way; the target is RSS within 50 MB of where the drag started.
"""

from __future__ import annotations

import gc
import os
import sys
import time

import numpy as np

from scdm.safety import ControlRegion
from scdm.scene import Scene, bundled_scene_path
from scdm.scp.solver import SlidingControlPoints

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    """Resident set size of this process (MB)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE / 1e6


def main(frames: int = 10_000) -> None:
    scene = Scene.load(bundled_scene_path("feeder_cavity"))
    solver = SlidingControlPoints.from_scene(scene)
    points = np.asarray(solver.control_points)
    region = ControlRegion.from_points(points, diameter=scene.robot.link_diameter)
    index = len(points) // 2
    region.mesh(subdivisions=1)
    rng = np.random.default_rng(0)
    gc.collect()
    start_rss = rss_mb()
    started = time.perf_counter()
    peak = start_rss
    print(f"{len(points)} control points, {region.n_blocks} blocks; RSS {start_rss:.1f} MB")
    for frame in range(1, frames + 1):
        moved = points[index] + rng.normal(scale=20.0, size=3)
        region = region.with_point(index, moved)
        region.mesh(subdivisions=1)
        if frame % max(frames // 10, 1) == 0:
            gc.collect()
            now = rss_mb()
            peak = max(peak, now)
            print(
                f"  frame {frame:6d}: RSS {now:7.1f} MB (+{now - start_rss:5.1f}), "
                f"shells held {len(region._meshes)} + pool {len(getattr(region, '_recent', ()))}"
            )
    elapsed = time.perf_counter() - started
    growth = peak - start_rss
    verdict = "ok" if growth <= 50.0 else "FAILS"
    print(
        f"{frames} frames in {elapsed:.1f} s ({1e3 * elapsed / frames:.2f} ms a frame); "
        f"RSS grew at most {growth:.1f} MB (target <= 50 MB: {verdict}); "
        f"load {os.getloadavg()[0]:.2f}"
    )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10_000)
