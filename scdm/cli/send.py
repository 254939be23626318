"""``scdm send``: plan a scene's motion and play it on a simulated or serial controller.

Exit status: 0 when every target was delivered and the run finished, 1 on a
fault (the reason is printed), 2 for unusable input (scene problems, a plan
that breaks a limit or drives the body into an obstacle, missing options, a
robot farther than ``--start-tolerance`` from the plan's start or an approach
there through an obstacle: refused before anything moves).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from scdm.cli.line import add_baud_argument, check_line
from scdm.cli.simulate import (
    CONTROLLERS,
    add_physics_arguments,
    open_recorder,
    physics_controller,
    recording_to,
)
from scdm.cli.start import add_start_argument, parse_start, start_head_length, start_tolerance
from scdm.errors import InputError, Problem, ScdmError
from scdm.hardware.controller import Controller, ControllerStatus
from scdm.hardware.errors import ControllerError
from scdm.hardware.plans import plan_from_current
from scdm.hardware.ports import port_problems
from scdm.hardware.serial import SerialController
from scdm.hardware.sim import SimController
from scdm.hardware.streaming import StreamingController
from scdm.hardware.telemetry import TrackingSummary
from scdm.hardware.trajectory import ControllerTrajectory
from scdm.safety import MotionContact, contact_check, first_contact
from scdm.scene.scene_file import Scene


def add_send_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scdm send`` on the main parser's sub-commands."""
    p = subparsers.add_parser(
        "send",
        help="plan a scene's motion and play it on a controller (sim or serial)",
        description="Plan the motion for head sliding lengths FROM..TO and stream it at the "
        "control period. Exit 0 on success, 1 on a fault, 2 for unusable input.",
    )
    p.add_argument("scene", help="scene JSON file")
    p.add_argument("--controller", choices=CONTROLLERS, default="sim")
    p.add_argument("--port", help="serial port for --controller serial (e.g. /dev/pts/3)")
    p.add_argument(
        "--allow-port",
        action="append",
        default=[],
        metavar="PATTERN",
        help="also allow port names matching this shell-style pattern (repeatable); by "
        "default only device paths (/dev/tty*, /dev/pts/N, /dev/serial/by-id/..., COMn)",
    )
    add_baud_argument(p)
    add_start_argument(p)
    p.add_argument(
        "--to",
        dest="stop",
        type=float,
        default=None,
        help="end head length (mm; below --from coils back); default the path's end",
    )
    add_physics_arguments(p)
    p.add_argument("--realtime", action="store_true", help="sim, mujoco: follow the wall clock")
    p.add_argument("--timeout", type=float, default=None, help="give up after this many seconds")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_send)


def cmd_send(args: argparse.Namespace) -> int:
    """Run ``scdm send``; returns the exit status."""
    try:
        start = _check(args)
        scene = Scene.load(args.scene)
        if args.controller == "serial":
            check_line(scene, args.baud)
        controller = _controller(args, scene)
        recorder = open_recorder(args, scene)
    except ScdmError as exc:
        return _fail(args, 2, [str(p) for p in exc.problems])
    with recording_to(controller, recorder), controller:
        try:
            controller.connect()
        except ControllerError as exc:
            return _fail(args, 1, [str(p) for p in exc.problems])
        try:
            head, located = start_head_length(controller, scene, start)
            trajectory = plan_from_current(scene, head_length=head, stop=args.stop)
        except ScdmError as exc:
            return _fail(args, 2, [str(p) for p in exc.problems])
        contact = first_contact(
            trajectory.joints, scene.obstacles, diameter=scene.robot.link_diameter
        )
        if contact is not None:
            return _fail(args, 2, [_contact_refusal(contact, trajectory)])
        try:
            controller.load(trajectory)
        except ControllerError as exc:
            return _fail(args, 2, [str(p) for p in exc.problems])
        wall = time.monotonic()
        status = _play(controller, args.timeout)
        refusal = controller.approach_refusal
        if refusal is not None and status.state == "stopped":  # nothing moved
            return _fail(args, 2, [refusal])
        report = _report(args, status, controller.tracking(), time.monotonic() - wall)
        stats = controller.period_stats()
        report["periods"] = None if stats is None else {**stats.to_dict(), "summary": str(stats)}
        report["trajectory_seconds"] = float(trajectory.t[-1] - trajectory.t[0])
        report["from"] = {"head_length": head, "located_error_mm": located}
    _print(args, report)
    return 0 if status.state == "finished" and not status.not_delivered else 1


def _contact_refusal(contact: MotionContact, trajectory: ControllerTrajectory) -> str:
    """Why a plan whose body meets an obstacle is not sent."""
    where = f"at t={trajectory.t[contact.row]:.2f} s of the plan"
    return (
        f"refused: {contact.describe(where)} ({contact.rows} of {trajectory.n_samples} "
        "samples in contact; `scdm check` lists the contacts)"
    )


def _check(args: argparse.Namespace) -> float | None:
    """Check the options before connecting; the start head length (None: 'current')."""
    if args.controller == "serial" and not args.port:
        raise InputError(Problem("--port", "is required with --controller serial"))
    if args.controller == "serial":
        problems = port_problems(args.port, allowed=args.allow_port, where="--port")
        if problems:
            raise InputError(problems)
    start_tolerance(args)
    return parse_start(args.start)


def _controller(args: argparse.Namespace, scene: Scene) -> StreamingController:
    """The controller, refusing a start beyond ``--start-tolerance`` or an approach move
    (from the measured pose to the plan's first sample) that meets the scene's obstacles."""
    check = contact_check(scene.obstacles, diameter=scene.robot.link_diameter)
    tolerance = start_tolerance(args)
    if args.controller == "serial":
        return SerialController(
            port=args.port,
            baudrate=args.baud,
            allowed_ports=tuple(args.allow_port),
            start_tolerance=tolerance,
            approach_check=check,
        )
    options = {"realtime": args.realtime, "start_tolerance": tolerance, "approach_check": check}
    if args.controller == "mujoco":
        return physics_controller(scene, args, **options)
    return SimController(**options)


def _play(controller: Controller, timeout: float | None) -> ControllerStatus:
    controller.start()
    try:
        status = controller.wait(timeout)
    except KeyboardInterrupt:
        controller.emergency_stop("interrupted by the user (Ctrl-C)")
        return controller.wait(5.0)
    if status.state in ("running", "paused"):
        controller.emergency_stop(f"timed out after {timeout} s")
        status = controller.wait(5.0)
    return status


def _report(
    args: argparse.Namespace,
    status: ControllerStatus,
    tracking: TrackingSummary | None,
    wall_seconds: float,
) -> dict[str, Any]:
    return {
        "ok": status.state == "finished" and not status.not_delivered,
        "controller": args.controller,
        "port": args.port,
        "state": status.state,
        "reason": status.reason,
        "targets": {
            "total": status.n_targets,
            "acked": status.targets_acked,
            "not_delivered": list(status.not_delivered),
            "not_sent": status.not_sent,
        },
        "frames": {
            "sent": status.frames_sent,
            "acked": status.frames_acked,
            "retried": status.retries,
        },
        "tracking_mm": None
        if tracking is None
        else {
            "max": tracking.max_error,
            "mean": tracking.mean_error,
            "max_tip": tracking.max_tip_error,
            "final_tip": tracking.final_tip_error,
            "worst_time": tracking.worst_time,
            "worst_joint": tracking.worst_joint,
        },
        "wall_seconds": wall_seconds,
    }


def _fail(args: argparse.Namespace, code: int, messages: list[str]) -> int:
    if args.json:
        print(json.dumps({"ok": False, "exit": code, "errors": messages}, indent=1))
    else:
        for message in messages:
            print(f"error: {message}", file=sys.stderr)
    return code


def _print(args: argparse.Namespace, report: dict[str, Any]) -> None:
    if args.json:
        print(json.dumps(report, indent=1))
        return
    targets, frames, tracking = report["targets"], report["frames"], report["tracking_mm"]
    start = report["from"]
    located = start["located_error_mm"]
    how = "" if located is None else f" (located from the measured pose, fit {located:.2f} mm)"
    print(f"from: head length {start['head_length']:.1f} mm{how}")
    print(f"state: {report['state']}" + (f" ({report['reason']})" if report["reason"] else ""))
    print(
        f"targets: {targets['acked']}/{targets['total']} acknowledged, "
        f"{len(targets['not_delivered'])} not delivered, {targets['not_sent']} not sent"
    )
    print(f"frames: {frames['sent']} sent, {frames['acked']} acked, {frames['retried']} retried")
    if tracking is not None:
        print(
            f"tracking error: max {tracking['max']:.2f} mm (joint {tracking['worst_joint']} "
            f"at t={tracking['worst_time']:.2f} s), mean {tracking['mean']:.2f} mm, "
            f"final tip {tracking['final_tip']:.2f} mm"
        )
    print(f"time: {report['trajectory_seconds']:.2f} s of motion in {report['wall_seconds']:.2f} s")
    if report["periods"] is not None:
        print(f"periods: {report['periods']['summary']}")
    if not report["ok"]:
        print(
            f"error: run did not complete: {report['reason'] or report['state']}", file=sys.stderr
        )
