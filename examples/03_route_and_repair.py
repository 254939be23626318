"""Route the demo's robot to a goal through its 80 spheres, then repair the demo's own path.

Plans control points from path[0] to a goal 150 mm beside the demo path's
end (``scdm.route.route``) and prints the route's length against the
straight line and the shortest free path of the body's tube, and its
clearance. Then repairs the hand-made demo path, which meets six spheres and
breaks the joint limit (``scdm.route.repair``), and prints which control
points moved and by how much. Run it with ``python examples/03_route_and_repair.py``
(a few seconds); ``scdm route`` and ``scdm repair`` do the same from the
command line.
"""

from __future__ import annotations

import numpy as np

import scdm
from scdm.route import repair, route


def main() -> None:
    scene = scdm.Scene.load(scdm.demo_scene_path())
    goal = scene.path[-1] + np.array([0.0, 150.0, 0.0])
    found = route(scene, goal)
    print(
        f"route: {len(found.path)} control points, {found.length:.0f} mm "
        f"(straight {found.straight:.0f} mm, shortest free path {found.shortest:.0f} mm), "
        f"region {found.assessment.min_clearance:.1f} mm from {found.assessment.nearest_obstacle}"
    )
    fixed = repair(scene)
    print(f"the demo path broke: {fixed.before[0]}")
    for point, distance in fixed.moved:
        print(f"  path[{point}] moved {distance:.1f} mm")
    print(
        f"repaired: region {fixed.assessment.min_clearance:.1f} mm from the nearest sphere, "
        f"plan {fixed.assessment.duration:.1f} s"
    )


if __name__ == "__main__":
    main()
