"""``scdm route`` and ``scdm repair``: control points planned for the whole body."""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import tempfile

from scdm.errors import InputError, Problem
from scdm.route import DEFAULT_MARGIN, Assessment, NoRouteError, repair, route
from scdm.scene.bundled import demo_scene_path
from scdm.scene.scene_file import Scene


def add_route_parsers(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scdm route`` and ``scdm repair`` on the main parser's sub-commands."""
    p = subparsers.add_parser(
        "route",
        help="plan control points from path[0] to a goal, clear of obstacles, within limits",
        description="Replace the scene's path by one from path[0] to the goal that the whole "
        "body can follow: every head length answered within the angle limits, the region "
        "that holds the body clear of every obstacle by the margin, a plan within every "
        "limit. Exit 0 with a route, 1 when none exists (with the reason), 2 for unusable "
        "input.",
    )
    p.add_argument("scene", nargs="?", help="scene JSON file (default: the built-in demo)")
    p.add_argument("--goal", required=True, metavar="X,Y,Z", help="the head's goal (mm)")
    p.add_argument(
        "--direction", metavar="DX,DY,DZ", help="the head's direction at the goal (any length)"
    )
    _add_common(p)
    p.add_argument(
        "--tolerance", type=float, default=1.0, help="how near the goal the head ends (mm)"
    )
    p.set_defaults(func=cmd_route)
    p = subparsers.add_parser(
        "repair",
        help="the nearest path that passes every check, moving few points little",
        description="Move the path's control points (never path[0]) as little as possible "
        "until the path passes every check `route` makes; the points moved are listed. "
        "Exit 0 with a repaired path, 1 when none was found (with the reason), 2 for "
        "unusable input.",
    )
    p.add_argument("scene", nargs="?", help="scene JSON file (default: the built-in demo)")
    _add_common(p)
    p.set_defaults(func=cmd_repair)


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--margin",
        type=float,
        default=DEFAULT_MARGIN,
        help=f"clearance between the region and every obstacle (mm, default {DEFAULT_MARGIN:g})",
    )
    p.add_argument("--out", metavar="FILE", help="write the scene with the new path here")
    p.add_argument("--json", action="store_true", help="print JSON")


def parse_vector(text: str | None, flag: str) -> list[float] | None:
    """``"x,y,z"`` as three finite numbers (raises InputError naming ``flag``)."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(Problem(flag, f"must be three numbers X,Y,Z, got {text[:60]!r}")) from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise InputError(Problem(flag, f"must be three finite numbers X,Y,Z, got {text[:60]!r}"))
    return values


def cmd_route(args: argparse.Namespace) -> int:
    scene = Scene.load(args.scene or demo_scene_path())
    goal = parse_vector(args.goal, "--goal")
    direction = parse_vector(args.direction, "--direction")
    try:
        found = route(
            scene, goal, direction=direction, margin=args.margin, tolerance=args.tolerance
        )
    except NoRouteError as exc:
        return _refused(exc, args.json)
    if not _deliver(args, found.scene, {"route": found.to_json()}):
        print(
            f"route    {len(found.path)} control points, {found.length:.1f} mm "
            f"(straight {found.straight:.1f} mm, shortest free path {found.shortest:.1f} mm, "
            f"{found.ratio:.2f} x)"
        )
        _print_checks(found.assessment)
        _print_out(args.out)
    return 0


def cmd_repair(args: argparse.Namespace) -> int:
    scene = Scene.load(args.scene or demo_scene_path())
    try:
        fixed = repair(scene, margin=args.margin)
    except NoRouteError as exc:
        return _refused(exc, args.json)
    if not _deliver(args, fixed.scene, {"repair": fixed.to_json()}):
        if not fixed.moved:
            print("repair   nothing to repair: the path passes every check")
        else:
            print(f"repair   {len(fixed.moved)} control points moved (path[0] stays)")
            for point, distance in fixed.moved:
                print(f"  path[{point}] moved {distance:.1f} mm")
            print(f"  before: {fixed.before[0]}")
        _print_checks(fixed.assessment)
        _print_out(args.out)
    return 0


def _deliver(args: argparse.Namespace, scene: Scene, report: dict) -> bool:
    """Write ``scene`` to ``--out`` if asked; print ``report`` as JSON if asked (True then)."""
    if args.out:
        _write(scene, args.out)
    if args.json:
        _dump({**report, "out": args.out})
    return bool(args.json)


def _refused(exc: NoRouteError, as_json: bool) -> int:
    if as_json:
        _dump({"refused": [str(p) for p in exc.problems]})
    for problem in exc.problems:
        print(f"no route: {problem}", file=sys.stderr)
    return 1


def _print_checks(assessment: Assessment) -> None:
    duration = "n/a" if assessment.duration is None else f"{assessment.duration:.1f} s"
    if math.isfinite(assessment.min_clearance):
        region = f"region {assessment.min_clearance:.1f} mm from {assessment.nearest_obstacle}"
    else:
        region = "no obstacles"
    print(f"checks   every head length answered, {region}, plan within limits ({duration})")


def _print_out(out: str | None) -> None:
    print(f"wrote    {out}" if out else "(no --out: the scene was not written)")


def _dump(data: dict) -> None:
    json.dump(data, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")


def _write(scene: Scene, out: str) -> None:
    """Write the scene file whole or not at all (a temporary file renamed over it)."""
    target = pathlib.Path(out)
    folder = target.parent if str(target.parent) else pathlib.Path(".")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as exc:
        raise InputError(Problem("--out", f"cannot be written: {exc.strerror}")) from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(scene.to_json())
        os.replace(tmp, target)
    except OSError as exc:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise InputError(Problem("--out", f"cannot be written: {exc.strerror}")) from None


__all__ = ["add_route_parsers", "cmd_repair", "cmd_route", "parse_vector"]
