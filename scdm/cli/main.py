"""The ``scdm`` command line: follow and info here; check, plan, send and device-sim next door."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence

import numpy as np

from scdm.cli.check import add_check_parser
from scdm.cli.plan import add_plan_parser
from scdm.cli.route import add_route_parsers
from scdm.cli.send import add_send_parser
from scdm.cli.simulate import add_simulate_parser
from scdm.cli.teleop import add_teleop_parser
from scdm.errors import ScdmError
from scdm.hardware.emulator import add_device_sim_parser
from scdm.hardware.wire import (
    BAUD_RATES_TEXT,
    DEFAULT_BAUD,
    DEFAULT_TELEMETRY_EVERY,
    MAX_LINE_USE,
    baud_rate,
    wire_status,
    wire_table,
)
from scdm.scene.bounds import max_heads
from scdm.scene.bundled import demo_scene_path
from scdm.scene.headspec import parse_head_spec
from scdm.scene.robot import DrumBase
from scdm.scene.scene_file import Scene
from scdm.scp.solver import SlidingControlPoints


def _load(scene: str | None) -> Scene:
    return Scene.load(scene if scene else demo_scene_path())


def cmd_follow(args: argparse.Namespace) -> int:
    scene = _load(args.scene)
    scp = SlidingControlPoints.from_scene(scene)
    spec = args.head or f"0:end:{scp.link_length / 4}"
    heads = parse_head_spec(spec, path_length=scp.path_length, max_count=max_heads(scp.n_links))
    sol = scp.solve(heads, raw=args.raw)
    messages = [str(v) for v in sol.violations]
    if args.json:
        joints = [j.tolist() if ok else None for j, ok in zip(sol.joints, sol.ok, strict=True)]
        out = {
            "head_lengths": heads.tolist(),
            "joints": joints,
            "ok": sol.ok.tolist(),
            "messages": messages,
        }
        if not args.raw and isinstance(scene.robot.base, DrumBase):
            rotation = np.degrees(sol.drum_rotation)
            out["drum_rotation_deg"] = [None if np.isnan(r) else float(r) for r in rotation]
        json.dump(out, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        for h, ok, joints in zip(heads, sol.ok, sol.joints, strict=True):
            head = " ".join(f"{x:.3f}" for x in joints[-1]) if ok else "-"
            print(f"L_H={h:10.3f}  {'ok ' if ok else 'NO '} head at {head}")
        for m in messages[:50]:
            print(m, file=sys.stderr)
        if len(messages) > 50:
            print(f"... and {len(messages) - 50} more", file=sys.stderr)
    return 0 if sol.ok.all() else 1


def cmd_info(args: argparse.Namespace) -> int:
    scene = _load(args.scene)
    if args.wire:
        print(
            f"serial line use at a {scene.limits.period * 1e3:g} ms period: worst period "
            f"(average); bold fits with {100 - 100 * MAX_LINE_USE:.0f} % spare"
        )
        print(wire_table(period=scene.limits.period))
        return 0
    scp = SlidingControlPoints.from_scene(scene)
    r = scene.robot
    base = r.base
    print(f"scene        {scene.name}")
    print(
        f"robot        {r.n_links} links x {r.link_length} mm, diameter {r.link_diameter} mm, "
        f"joint limit {math.degrees(r.joint_limit):.1f} deg"
    )
    if isinstance(base, DrumBase):
        step = math.degrees(base.angle_step(r.link_length))
        print(
            f"base         drum r={base.radius} at {base.center.tolist()} axis "
            f"{base.axis.tolist()} (wound joints bend {step:.2f} deg)"
        )
    else:
        print(f"base         feeder of {len(base.points)} points")
    print(f"path         {len(scene.path)} control points, length {scp.path_length:.3f} mm")
    print(f"windows      {scp.n_windows}")
    print(f"obstacles    {len(scene.obstacles)}")
    print(
        f"limits       v_max {scene.limits.v_max} mm/s, a_max {scene.limits.a_max} mm/s^2, "
        f"period {scene.limits.period} s"
    )
    status = wire_status(
        n_links=r.n_links,
        baud=args.baud,
        period=scene.limits.period,
        telemetry_every=args.telemetry_every,
    )
    print(f"serial line  {status}")
    heads = np.linspace(0.0, scp.path_length, max(2, int(scp.path_length / 5.0) + 1))
    sol = scp.solve(heads)
    problems = _summarise(sol.violations)
    print(
        f"limit problems (sampled every {heads[1] - heads[0]:.2f} mm): "
        f"{'none' if not problems else len(problems)}"
    )
    for p in problems:
        print(f"  {p}")
    return 0


def _summarise(violations: list) -> list[str]:
    """One line per (kind, place): the range of head lengths and the worst value."""
    groups: dict[tuple[str, str], list] = {}
    for v in violations:
        groups.setdefault((v.kind, v.where), []).append(v)
    lines = []
    for (kind, where), vs in groups.items():
        worst = max(vs, key=lambda v: v.excess)
        lines.append(
            f"{kind} at {where}: L_H {vs[0].head_length:.1f}..{vs[-1].head_length:.1f}, "
            f"worst at {worst}"
        )
    return lines


Command = Callable[[argparse.Namespace], int]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scdm", description="Follow-the-leader planning for snake-like manipulators (R-SCP)."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("follow", help="joint points for head sliding lengths (SCP, Algorithm 2)")
    p.add_argument("scene", nargs="?", help="scene JSON file (default: the built-in demo)")
    p.add_argument(
        "--head",
        help="lengths: '0,100,250.5' or START:STOP:STEP, 'end' for the path length "
        "(default 0:end:L/4; write --head=-5,0 for a list starting with a minus)",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument(
        "--raw",
        action="store_true",
        help="Algorithm 2's points before the wound joints are put on the drum",
    )
    p.set_defaults(func=cmd_follow)
    p = sub.add_parser(
        "info", help="robot, path length, windows, serial line use and limit problems"
    )
    p.add_argument("scene", nargs="?", help="scene JSON file (default: the built-in demo)")
    p.add_argument(
        "--baud",
        type=baud_rate,
        default=DEFAULT_BAUD,
        metavar="B",
        help=f"baud rate for the serial line's use, one of {BAUD_RATES_TEXT} "
        f"(default {DEFAULT_BAUD})",
    )
    p.add_argument(
        "--telemetry-every",
        type=int,
        default=DEFAULT_TELEMETRY_EVERY,
        help=f"telemetry every this many periods (default {DEFAULT_TELEMETRY_EVERY})",
    )
    p.add_argument(
        "--wire",
        action="store_true",
        help="print the serial line's use for 12 .. 200 links, three baud rates and "
        "telemetry rates at the scene's period, and nothing else",
    )
    p.set_defaults(func=cmd_info)
    for register in (
        add_check_parser,
        add_plan_parser,
        add_route_parsers,
        add_send_parser,
        add_simulate_parser,
        add_teleop_parser,
        add_device_sim_parser,
    ):
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for unusable input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ScdmError as exc:
        for problem in exc.problems:
            print(f"error: {problem}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into head
        return 0
    except MemoryError:
        # Never a traceback: say what ran out and what to make smaller.
        print(
            f"error: scdm {args.command} ran out of memory; the scene is too large for this "
            "machine (fewer links, control points, obstacles or mesh triangles, or a "
            "smaller extent)",
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
