"""``scdm simulate``: a scene's plan through the physics; and the physics options of
``scdm send`` and ``scdm teleop`` (``--controller mujoco``, ``--cables``, ``--record``).

Exit status of ``scdm simulate``: 0 when the physical motion stayed inside the
region, met no obstacle, did not buckle or fault and kept every budget given;
1 when it did not (each reason is printed); 2 for unusable input.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from collections.abc import Iterator
from typing import Any

from scdm.errors import InputError, Problem, ScdmError
from scdm.hardware.plans import plan_for_controller
from scdm.hardware.recording import RunRecorder
from scdm.hardware.streaming import StreamingController
from scdm.hardware.trajectory import check_trajectory
from scdm.safety import ControlRegion, check_body_in_region
from scdm.scene.scene_file import Scene
from scdm.scp.solver import SlidingControlPoints

CONTROLLERS = ("sim", "serial", "mujoco")


def add_physics_arguments(parser: argparse.ArgumentParser) -> None:
    """``--cables`` (and ``--record FILE``) for the commands that run a robot."""
    parser.add_argument(
        "--cables",
        choices=("inextensible", "elastic"),
        default=None,
        help="mujoco: cable model (default: the scene's physics section, else inextensible)",
    )
    parser.add_argument(
        "--record",
        metavar="FILE",
        default=None,
        help="write the run (targets, measurements, ground truth) to this MCAP file",
    )


def physics_controller(
    scene: Scene, args: argparse.Namespace, **options: Any
) -> StreamingController:
    """The MuJoCo-backed controller for ``scene`` (imports MuJoCo only when asked for)."""
    physics = _physics()
    params = _params(physics, scene, args)
    return physics.PhysicsController(scene=scene, params=params, **options)


def _params(physics: Any, scene: Scene, args: argparse.Namespace) -> Any:
    """The scene's physics section, with the cable model of ``--cables`` if given."""
    params = physics.scene_physics(scene)
    return params if args.cables is None else params.with_cables(args.cables)


def open_recorder(args: argparse.Namespace, scene: Scene) -> RunRecorder | None:
    """The recorder of ``--record FILE``, or None without it.

    Raises:
        InputError: the file cannot be written (``--record``).
    """
    path = getattr(args, "record", None)
    if path is None:
        return None
    metadata = {"scene": scene.name, "controller": args.controller, "command": args.command}
    return RunRecorder(path, metadata=metadata)


@contextlib.contextmanager
def recording_to(
    controller: StreamingController, recorder: RunRecorder | None
) -> Iterator[RunRecorder | None]:
    """Record the controller's run while the block runs, then close the file."""
    if recorder is None:
        yield None
        return
    controller.record_to(recorder)
    try:
        yield recorder
    finally:
        controller.record_to(None)
        recorder.close()


def _physics(where: str = "--controller mujoco") -> Any:
    """:mod:`scdm.physics`, or a clear error (at ``where``) when MuJoCo is not installed."""
    try:
        import scdm.physics as physics
    except ImportError as exc:
        raise InputError(
            Problem(
                where,
                f"needs MuJoCo ({exc.name} is not installed): pip install 'scdm[physics]'",
            )
        ) from exc
    return physics


def add_simulate_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scdm simulate`` on the main parser's sub-commands."""
    p = subparsers.add_parser(
        "simulate",
        help="run a scene's plan through the physics (MuJoCo): sag, slack, contacts",
        description="Plan the motion for head lengths FROM..TO with R-SCP and play its cable "
        "lengths and drum angle through a physical robot: gravity, cables through their "
        "holes, contact. Reports the tip error, sag, slack cables, contacts and clearance. "
        "Exit 0 when the body stayed in the region, touched nothing, did not buckle and kept "
        "every budget; 1 when not; 2 for unusable input.",
    )
    p.add_argument("scene", help="scene JSON file")
    p.add_argument("--from", dest="start", type=float, default=None, help="start head length (mm)")
    p.add_argument("--to", dest="stop", type=float, default=None, help="end head length (mm)")
    add_physics_arguments(p)
    p.add_argument("--max-tip-error", type=float, default=None, metavar="MM", help="budget (mm)")
    p.add_argument("--max-sag", type=float, default=None, metavar="MM", help="budget (mm)")
    p.add_argument(
        "--region-margin",
        type=float,
        default=0.0,
        metavar="MM",
        help="how far the physical body may reach out of the safety region before it counts as "
        "leaving it (default 0: the region holds the planned body, so any sag out of it counts)",
    )
    p.add_argument(
        "--every", type=int, default=1, metavar="K", help="read the truth every K samples"
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--samples", action="store_true", help="with --json: every sample's figures")
    p.set_defaults(func=cmd_simulate, controller="mujoco")


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run ``scdm simulate``; returns the exit status."""
    try:
        physics = _physics("scdm simulate")
        _check_budgets(args)
        scene = Scene.load(args.scene)
        params = _params(physics, scene, args)
        trajectory = plan_for_controller(scene, start=args.start, stop=args.stop)
        robot = physics.build_model(scene, params)
        recorder = open_recorder(args, scene)
    except ScdmError as exc:
        return _fail(args, [str(p) for p in exc.problems])
    try:
        report = physics.simulate_plan(
            robot, trajectory, sample_every=args.every, recorder=recorder
        )
    finally:
        if recorder is not None:
            recorder.close()
    region = ControlRegion.holding(
        SlidingControlPoints.from_scene(scene), diameter=scene.robot.link_diameter
    )
    exits = check_body_in_region(report.joints, region, diameter=scene.robot.link_diameter)
    out = report.to_json(samples=args.samples)
    out["cables"] = params.cables
    # What `scdm send` refuses before anything moves: the plan's own joint and actuator limits.
    out["limits"] = [str(v) for v in check_trajectory(trajectory)]
    out["region"] = {
        "inside": exits.max_excess <= args.region_margin,
        "max_excess_mm": exits.max_excess,
        "margin_mm": args.region_margin,
    }
    reasons = _reasons(args, out)
    out["ok"], out["reasons"] = not reasons, reasons
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        _print(out, scene)
    return 1 if reasons else 0


def _check_budgets(args: argparse.Namespace) -> None:
    for name in ("max_tip_error", "max_sag", "region_margin"):
        value = getattr(args, name)
        if value is not None and not (value >= 0 and math.isfinite(value)):
            flag = "--" + name.replace("_", "-")
            raise InputError(Problem(flag, f"must be a distance of 0 mm or more, got {value:g}"))
    if args.every < 1:
        raise InputError(Problem("--every", f"must be 1 or more, got {args.every}"))


def _reasons(args: argparse.Namespace, out: dict[str, Any]) -> list[str]:
    worst, reasons = out["worst"], []
    reasons += [f"the plan breaks a limit: {v}" for v in out["limits"]]
    if out["fault"]:
        reasons.append(f"fault: {out['fault']}")
    if not out["region"]["inside"]:
        reasons.append(f"the body left the region by up to {out['region']['max_excess_mm']:.2f} mm")
    if out["contacts"]:
        first = out["contacts"][0]
        reasons.append(
            f"link {first['link']} met {first['obstacle']} at sample {first['sample']} "
            f"({len(out['contacts'])} contacts)"
        )
    if out["buckled"]:
        reasons.append(f"the body buckled: a joint {worst['angle_error_deg']:.2f} deg off plan")
    if args.max_tip_error is not None and worst["tip_error_mm"] > args.max_tip_error:
        reasons.append(
            f"tip error {worst['tip_error_mm']:.2f} mm over the budget {args.max_tip_error:g} mm"
        )
    if args.max_sag is not None and worst["sag_mm"] > args.max_sag:
        reasons.append(f"sag {worst['sag_mm']:.2f} mm over the budget {args.max_sag:g} mm")
    return reasons


def _print(out: dict[str, Any], scene: Scene) -> None:
    w = out["worst"]
    print(f"scene        {scene.name} ({out['cables']} cables, {out['samples']} samples)")
    print(f"tip error    worst {w['tip_error_mm']:.3f} mm at t={w['tip_error_t']:.2f} s")
    print(f"joint error  worst {w['joint_error_mm']:.3f} mm, {w['angle_error_deg']:.3f} deg")
    print(f"sag          worst {w['sag_mm']:.3f} mm")
    print(f"cables       up to {w['slack_cables']} slack, tension up to {w['max_tension_n']:.1f} N")
    print(f"drum         torque up to {w['drum_torque_nm']:.2f} N m")
    nearest = f" ({w['nearest']})" if w["nearest"] else ""
    print(f"clearance    least {w['min_clearance_mm']:.2f} mm{nearest}")
    print(f"contacts     {len(out['contacts'])}")
    print(f"speed        {out['real_time_factor']:.1f} x real time (CPU)")
    for reason in out["reasons"]:
        print(f"error: {reason}", file=sys.stderr)


def _fail(args: argparse.Namespace, messages: list[str]) -> int:
    if args.json:
        print(json.dumps({"ok": False, "exit": 2, "errors": messages}, indent=1))
    else:
        for message in messages:
            print(f"error: {message}", file=sys.stderr)
    return 2


__all__ = [
    "CONTROLLERS",
    "add_physics_arguments",
    "add_simulate_parser",
    "cmd_simulate",
    "open_recorder",
    "physics_controller",
    "recording_to",
]
