"""``scdm plan`` (an R-SCP motion for a scene) and ``scdm bench table1`` (Table I)."""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from scdm._errors import Problem, ScdmError
from scdm._rscp import plan
from scdm._scene import Scene
from scdm._trajectory import MotionLimits, Trajectory


def add_plan_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scdm plan`` and ``scdm bench`` (with ``table1``) on the main parser."""
    p = subparsers.add_parser(
        "plan",
        help="plan a motion with R-SCP (every joint within v_max and a_max)",
        description="Time-scale the head's motion from --from to --to so that every joint "
        "point holds the speed and acceleration limits at every control period. Exit 0 "
        "when every limit holds, 1 when some cannot be held (they are listed), 2 for "
        "unusable input.",
    )
    p.add_argument("scene", help="scene JSON file")
    p.add_argument("--v-max", type=float, help="joint speed limit, mm/s (default: the scene's)")
    p.add_argument("--a-max", type=float, help="joint acceleration limit, mm/s^2")
    p.add_argument("--period", type=float, help="control period, s")
    p.add_argument("--from", dest="start", type=float, default=None, help="first L_H (mm, 0)")
    p.add_argument("--to", dest="stop", type=float, default=None, help="last L_H (mm, path end)")
    p.add_argument(
        "--method",
        choices=("optimal", "paper"),
        default="optimal",
        help="optimal (default): forward-backward pass on the exact J(s); "
        "paper: Algorithms 1 and 3 as printed",
    )
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print the trajectory as JSON")
    out.add_argument("--csv", metavar="FILE", help="write the trajectory as CSV")
    p.set_defaults(func=cmd_plan)

    b = subparsers.add_parser("bench", help="benchmarks (table1: the paper's Table I)")
    bench = b.add_subparsers(dest="bench", required=True)
    t = bench.add_parser(
        "table1",
        help="GS, SEG, SCP and R-SCP on the demo and generated scenes, and R-SCP against toppra",
    )
    t.add_argument("--scenes", type=int, default=20, help="generated scenes (default 20)")
    t.add_argument("--seed", type=int, default=0, help="seed of the generated scenes")
    t.add_argument("--no-toppra", action="store_true", help="skip the time-optimal comparison")
    t.add_argument("--no-demo", action="store_true", help="generated scenes only")
    t.add_argument("--json", action="store_true", help="print the figures as JSON instead")
    t.set_defaults(func=cmd_table1)


def cmd_plan(args: argparse.Namespace) -> int:
    """Run ``scdm plan``; returns the exit status."""
    scene = Scene.load(args.scene)
    limits = MotionLimits.from_scene(scene, v_max=args.v_max, a_max=args.a_max, period=args.period)
    traj = plan(scene, start=args.start, stop=args.stop, limits=limits, method=args.method)
    if args.json:
        json.dump(_json(traj), sys.stdout)
        sys.stdout.write("\n")
    elif args.csv:
        traj.to_csv(args.csv)
        _print_summary(traj, file=sys.stdout)
    else:
        _print_summary(traj, file=sys.stdout)
    for issue in traj.issues[:50]:
        print(f"limit: {issue}", file=sys.stderr)
    if len(traj.issues) > 50:
        print(f"... and {len(traj.issues) - 50} more", file=sys.stderr)
    return 0 if traj.ok else 1


def _json(traj: Trajectory) -> dict:
    return {
        "t": traj.t.tolist(),
        "head_lengths": traj.head_lengths.tolist(),
        "joints": traj.joints.tolist(),
        "violations": [i.to_dict() for i in traj.issues],
        "ok": traj.ok,
        "period": traj.period,
        "method": traj.method,
    }


def _print_summary(traj: Trajectory, *, file) -> None:
    v = traj.joint_speeds()
    a = traj.joint_accelerations()
    lim = traj.limits
    print(
        f"R-SCP ({traj.method}): L_H {traj.head_lengths[0]:.3f} -> {traj.head_lengths[-1]:.3f} mm "
        f"in {traj.duration:.2f} s ({traj.n_samples} samples every {traj.period} s)",
        file=file,
    )
    print(
        f"max joint speed {v.max(initial=0.0):.3f} mm/s (limit {lim.v_max}), "
        f"max acceleration {a.max(initial=0.0):.3f} mm/s^2 (limit {lim.a_max})",
        file=file,
    )
    fixable = sum(1 for i in traj.issues if i.fixable)
    print(
        f"limits: {'all hold' if traj.ok else f'{len(traj.issues)} broken'}"
        + (f" ({fixable} of them speed/acceleration)" if fixable else ""),
        file=file,
    )


def cmd_table1(args: argparse.Namespace) -> int:
    """Run ``scdm bench table1``; returns the exit status."""
    from scdm._table1 import (
        default_scenes,
        generated_scenes,
        optimality_markdown,
        run_table,
        summary,
        table1_markdown,
    )

    if args.scenes < 0:
        raise ScdmError(Problem("--scenes", f"must not be negative, got {args.scenes}"))
    with_toppra = not args.no_toppra
    if with_toppra:
        try:
            import toppra  # noqa: F401
        except ImportError:
            print("toppra is not installed: skipping the time-optimal comparison", file=sys.stderr)
            with_toppra = False
    if args.no_demo:
        scenes = generated_scenes(args.scenes, seed=args.seed)
    else:
        scenes = default_scenes(generated=args.scenes, seed=args.seed)
    if not scenes:
        raise ScdmError(Problem("--scenes", "no scenes to run"))
    t0 = time.perf_counter()
    results = run_table(scenes, with_toppra=with_toppra)
    head = summary(results)
    if args.json:
        json.dump({"summary": head, "scenes": _per_scene(results)}, sys.stdout, default=_jsonable)
        sys.stdout.write("\n")
        return 0
    cycles = sum(r.metrics["SCP"].cycles for r in results)
    print(f"## Table I: {len(results)} scenes, {cycles} control cycles of SCP\n")
    print(table1_markdown(results))
    print()
    if with_toppra:
        print("## R-SCP against the time-optimal motion (toppra)\n")
        print(optimality_markdown(results))
        print()
    for key, value in head.items():
        text = "-" if value is None else f"{value:.4f}" if isinstance(value, float) else value
        print(f"| {key} | {text} |")
    print(f"\n({time.perf_counter() - t0:.1f} s)")
    return 0


def _per_scene(results: list) -> list[dict]:
    return [
        {
            "scene": r.name,
            "metrics": {k: m.to_dict() for k, m in r.metrics.items()},
            "rscp_duration": r.trajectory.duration,
            "paper_duration": r.paper.duration,
            "toppra": list(r.toppra) if r.toppra else None,
            "rscp_plan_ms": r.rscp_seconds * 1e3,
        }
        for r in results
    ]


def _jsonable(x: object) -> object:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


__all__ = ["add_plan_parser", "cmd_plan", "cmd_table1"]
