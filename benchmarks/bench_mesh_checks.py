"""Body checks against obstacles: ball pruning, and mesh obstacles through a BVH.

Run ``python -m benchmarks.bench_mesh_checks``. Figures are medians of a few
runs after a warm-up (the mesh's BVH and KD-trees are built once per
obstacle and cached on it; "cold" is that first build):

- ``check_body`` of the bundled feeder plan against the scene's obstacles,
  evaluating every link-obstacle pair (as before) and with ball pruning;
- ``check_body`` of the first_reach plan (2,400 link samples, and the whole
  plan) against a sphere-like mesh of about 1k, 10k and 100k triangles
  beside the path, through the BVH and (up to 10k) through the former
  all-centroids pass.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np
import trimesh

import scdm
import scdm.safety.kernels as kernels
from benchmarks.bench_safety import _median_ms
from scdm.safety import check_body
from scdm.safety.kernels import obstacle_signed_distances
from scdm.scene import Scene, bundled_scene_path
from scdm.scene.obstacles import MeshObstacle, Obstacle, Sphere

MESH_SIZES = {"1k": 24, "10k": 50, "100k": 160}
"""uv_sphere counts giving about 2,100, 9,600 and 101,000 triangles."""


def _median_s(fn: Callable[[], object], *, repeat: int = 3) -> float:
    """Median wall time of ``fn`` in seconds, after one warm-up call (bench_safety's timer)."""
    return 1e-3 * _median_ms(fn, repeat=repeat)


def _every_pair(joints: np.ndarray, obstacles: list[Obstacle], diameter: float) -> np.ndarray:
    """The former check_body: every link against every obstacle, then the minimum."""
    a = joints[:, :-1].reshape(-1, 3)
    b = joints[:, 1:].reshape(-1, 3)
    cores = np.stack([a, b, b], axis=1)
    return (obstacle_signed_distances(cores, obstacles, segments=True) - diameter / 2).min(axis=1)


def _load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def feeder() -> None:
    scene = Scene.load(bundled_scene_path("feeder_cavity"))
    joints = scdm.plan(scene).joints
    obstacles = list(scene.obstacles)
    diameter = scene.robot.link_diameter
    links = joints.shape[0] * (joints.shape[1] - 1)
    before = _median_s(lambda: _every_pair(joints, obstacles, diameter))
    after = _median_s(lambda: check_body(joints, obstacles, diameter=diameter))
    same = np.abs(
        check_body(joints, obstacles, diameter=diameter).clearance.ravel()
        - _every_pair(joints, obstacles, diameter)
    ).max()
    print(
        f"feeder plan, {links} links x {len(obstacles)} obstacles: every pair {before:.2f} s, "
        f"ball-pruned {after:.2f} s (max difference {same:.1e} mm; {_load()})"
    )


def meshes() -> None:
    scene = Scene.load(bundled_scene_path("first_reach"))
    joints = scdm.plan(scene).joints
    diameter = scene.robot.link_diameter
    ball = next(ob for ob in scene.obstacles if isinstance(ob, Sphere))
    few = joints[:200]
    print(
        f"first_reach plan: {joints.shape[0]} cycles x {joints.shape[1] - 1} links; "
        f"a mesh ball of radius {1.5 * ball.radius:.0f} mm around its sphere obstacle"
    )
    for label, count in MESH_SIZES.items():
        blob = trimesh.creation.uv_sphere(radius=1.5 * ball.radius, count=[count, count])
        blob.apply_translation(ball.center)
        mesh = MeshObstacle(blob, f"blob{label}")
        start = time.perf_counter()
        check_body(few[:1], [mesh], diameter=diameter)  # builds the KD-trees and the BVH
        cold = time.perf_counter() - start
        small = _median_s(lambda m=mesh: check_body(few, [m], diameter=diameter))
        whole = _median_s(lambda m=mesh: check_body(joints, [m], diameter=diameter), repeat=1)
        line = (
            f"  {len(blob.faces):7d} triangles: build {cold:.2f} s; "
            f"2,400 links {small:.3f} s; whole plan ({joints.shape[0] * 12} links) {whole:.2f} s"
        )
        if len(blob.faces) <= 20_000:
            kernels.BVH_MIN_TRIANGLES = 10**12
            try:
                old = _median_s(lambda m=mesh: check_body(few, [m], diameter=diameter), repeat=1)
                slow = check_body(few, [mesh], diameter=diameter).clearance
            finally:
                kernels.BVH_MIN_TRIANGLES = 256
            diff = np.abs(check_body(few, [mesh], diameter=diameter).clearance - slow).max()
            line += f"; all-centroids pass, 2,400 links {old:.2f} s (max difference {diff:.1e} mm)"
        print(line + f" ({_load()})")


def main() -> None:
    feeder()
    meshes()


if __name__ == "__main__":
    main()
