"""Follow the authors' demo path with the exact SCP solver and report the limits (library only).

Loads the built-in demo scene (12 links uncoiling from a drum, 80 spherical
obstacles), answers head sliding lengths along the whole path, and prints
where the head and the tail are, how far the drum has turned, the limits
broken by control point, and whether the body or the safety region meets an
obstacle. Run it with ``python examples/01_follow_demo.py``.
"""

from __future__ import annotations

import collections
import math

import numpy as np

import scdm


def main() -> None:
    scene = scdm.Scene.load(scdm.demo_scene_path())
    scp = scdm.SlidingControlPoints.from_scene(scene)
    print(f"{scene.name}: {scene.robot.n_links} links, path {scp.path_length:.1f} mm")
    heads = np.linspace(0.0, scp.path_length, 9)
    sol = scp.solve(heads)
    print("   L_H (mm)   head (mm)                      drum (deg)  wound")
    for h, joints, turn, wound in zip(heads, sol.joints, sol.drum_rotation, sol.wound, strict=True):
        head = np.array2string(joints[-1], precision=1, suppress_small=True)
        print(f"{h:10.1f}   {head:30s} {math.degrees(turn):8.1f}   {wound:4d}")

    dense = scp.solve(np.linspace(0.0, scp.path_length, 500))
    counts = collections.Counter((v.kind, v.where) for v in dense.violations)
    print("\nlimits broken (samples, kind, where):")
    for (kind, where), n in counts.most_common(8):
        print(f"  {n:4d}  {kind:15s} {where}")

    region = scdm.ControlRegion.from_points(scp.control_points, diameter=scene.robot.link_diameter)
    report = scdm.check_region(region, scene.obstacles)
    body = scdm.check_body(dense.joints, scene.obstacles, diameter=scene.robot.link_diameter)
    print(f"\nsafety region meets {len({c.obstacle for c in report.contacts})} obstacles")
    print(f"body meets an obstacle in {body.collision_rate:.0%} of the samples")


if __name__ == "__main__":
    main()
