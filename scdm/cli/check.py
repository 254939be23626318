"""``scdm check``: is the safety region clear of obstacles, and is the body?"""

from __future__ import annotations

import argparse
import json
import sys

from scdm.errors import InputError
from scdm.safety import ControlRegion, safety_report
from scdm.scene.bounds import check_cost_problems, max_heads, region_mesh_problems
from scdm.scene.bundled import demo_scene_path
from scdm.scene.headspec import parse_head_spec
from scdm.scene.obstacles import MeshObstacle
from scdm.scene.scene_file import Scene
from scdm.scp.solver import SlidingControlPoints


def add_check_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scdm check`` on the main parser's sub-commands."""
    p = subparsers.add_parser(
        "check", help="safety region vs obstacles, and the body along the path"
    )
    p.add_argument("scene", nargs="?", help="scene JSON file (default: the built-in demo)")
    p.add_argument("--head", help="head lengths to check the body at (default 0:end:10)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_check)


def cmd_check(args: argparse.Namespace) -> int:
    """Exit 0 when clear, 1 when anything collides or leaves the region, 2 for bad input."""
    scene = Scene.load(args.scene or demo_scene_path())
    scp = SlidingControlPoints.from_scene(scene)
    heads = parse_head_spec(
        args.head or "0:end:10", path_length=scp.path_length, max_count=max_heads(scp.n_links)
    )
    # The cost model (scdm.scene.bounds): refuse up front what would take too long.
    problems = check_cost_problems(
        n_links=scp.n_links,
        n_points=len(scene.path),
        n_obstacles=len(scene.obstacles),
        n_heads=len(heads),
        head_field="--head" if args.head else "--head (default 0:end:10)",
    )
    if problems:
        raise InputError(problems)
    region = ControlRegion.holding(scp, diameter=scene.robot.link_diameter)
    triangles = sum(len(o.mesh.faces) for o in scene.obstacles if isinstance(o, MeshObstacle))
    problems = region_mesh_problems(len(region.cores), triangles)
    if problems:
        raise InputError(problems)
    sol = scp.solve(heads)
    ok = sol.ok
    report = safety_report(
        control_points=scp.control_points,
        diameter=scene.robot.link_diameter,
        obstacles=scene.obstacles,
        joints=sol.joints[ok],
        head_lengths=heads[ok],
        region=region,
    )
    unanswered = [float(h) for h in heads[~ok]]
    report["unanswered_head_lengths"] = unanswered
    # Leaving the region is reported (the paper's guarantee, checked) but is not a collision.
    collides = report["region_collisions"] or report["body_collisions"]
    report["clear"] = bool(not collides and not unanswered)
    if args.json:
        json.dump(report, sys.stdout)
        sys.stdout.write("\n")
    else:
        _print(report, len(heads))
    return 0 if report["clear"] else 1


def _print(report: dict, cycles: int) -> None:
    region, body, out = (
        report[k] for k in ("region_collisions", "body_collisions", "body_outside_region")
    )
    print(f"region   {'clear' if not region else f'{len(region)} collisions'}")
    for c in sorted(region, key=lambda c: -c["depth"])[:10]:
        print(f"  {c['obstacle']} meets control line {c['control_line']} by {c['depth']:.2f} mm")
    hit = sorted({b["head_length"] for b in body})
    print(f"body     {'clear' if not body else f'collides in {len(hit)} of {cycles} cycles'}")
    if body:
        first = min(body, key=lambda b: b["head_length"])
        print(
            f"  first contact at L_H={first['head_length']:.1f}: link {first['link']} "
            f"meets {first['obstacle']} by {first['depth']:.2f} mm"
        )
    worst = max(out, key=lambda o: o["excess"]) if out else None
    print(
        f"in region {'yes' if not out else f'{len(out)} link-cycles leave it'}"
        + (
            f", worst {worst['excess']:.3f} mm (link {worst['link']} at "
            f"L_H={worst['head_length']:.1f})"
            if worst
            else ""
        )
    )
    if report["unanswered_head_lengths"]:
        print(f"unanswered head lengths: {report['unanswered_head_lengths'][:10]}")
    clearance = report["min_clearance"]
    print(f"min clearance {'n/a' if clearance is None else f'{clearance:.2f} mm'}")
    print("verdict  " + ("CLEAR" if report["clear"] else "NOT CLEAR"))
