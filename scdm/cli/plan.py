"""``scdm plan``: an R-SCP motion for a scene."""

from __future__ import annotations

import argparse
import json
import sys

from scdm.errors import InputError, Problem
from scdm.hardware.cables import LimitViolation
from scdm.hardware.plans import controller_trajectory
from scdm.hardware.trajectory import check_trajectory
from scdm.motion.plan import plan
from scdm.motion.trajectory import MotionLimits, Trajectory
from scdm.scene.bounds import MAX_COORDINATE, finite_float, limit_problems
from scdm.scene.scene_file import Scene


def add_plan_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scdm plan`` on the main parser."""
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


def cmd_plan(args: argparse.Namespace) -> int:
    """Run ``scdm plan``; returns the exit status."""
    flags = {"v_max": args.v_max, "a_max": args.a_max, "period": args.period}
    problems = limit_problems(flags, prefix="--")
    for flag, value in (("--from", args.start), ("--to", args.stop)):
        if value is not None and (finite_float(value) is None or abs(value) > MAX_COORDINATE):
            problems.append(Problem(flag, f"must be a length within +-{MAX_COORDINATE:g} mm"))
    if problems:
        raise InputError(problems)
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
    actuators = _actuator_violations(traj, scene)
    if not args.json:
        print(
            "actuators: "
            + (
                "all within their limits"
                if not actuators
                else f"{len(actuators)} limits broken (a controller refuses this plan)"
            ),
            file=sys.stdout,
        )
    for issue in traj.issues[:50]:
        print(f"limit: {issue}", file=sys.stderr)
    if len(traj.issues) > 50:
        print(f"... and {len(traj.issues) - 50} more", file=sys.stderr)
    for violation in actuators[:50]:
        print(f"actuator: {violation}", file=sys.stderr)
    return 0 if traj.ok and not actuators else 1


def _actuator_violations(traj: Trajectory, scene: Scene) -> list[LimitViolation]:
    """Cable and drum speed and acceleration limits (``robot.cables``) the plan breaks.

    R-SCP holds v_max and a_max on the joint points; the actuators have
    limits of their own, checked as the controller checks them.
    """
    found = check_trajectory(controller_trajectory(traj, scene))
    return [v for v in found if v.quantity != "joint angle"]  # the plan reports those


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


__all__ = ["add_plan_parser", "cmd_plan"]
