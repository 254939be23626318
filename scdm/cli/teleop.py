"""``scdm teleop``: the robot follows commands read from stdin, one control period at a time.

One command per line: ``target L`` (mm), ``speed F`` (a signed fraction of the
maximum head speed, -1 .. 1), ``stop``, ``estop``, ``wait S`` (let S seconds
pass before reading the next line, for scripts; at most :data:`MAX_WAIT`,
600 s); blank lines and ``#`` comments are ignored. Numbers are written in
ASCII digits (``12``, ``-0.5``, ``1e3``): Python's ``float`` would also take
Arabic-Indic or fullwidth digits, underscores and ``inf``, which a script
typed by a person should not mean. A bad line is quoted in the error cut to
:data:`QUOTE_CHARS` (200) characters. Every period the latest command goes through the
online follower (:class:`scdm.motion.OnlineFollower`) and its sample is
streamed to the controller; one JSON line per period goes to stdout with
``t``, ``head_length``, ``head_speed``, ``joints`` (commanded, tail first),
``state``, ``command`` and ``tracking_error_mm`` (the latest measurement's
largest joint error, updated every :data:`TRACKING_EVERY` periods, null before
the first).

Period: the loop keeps the controller's period. At the end, stderr says what
the periods cost the host (median, p99, max) and how many overran (their
work ended after the next target was due, so it went out late); overruns
are counted, never absorbed silently.

Dead man: in ``speed`` mode the command must be repeated at least every
0.5 s (time inside a ``wait`` counts as commanded); otherwise the follower
brakes to rest within a_max. At end of input the last command is kept until
the robot is at rest (a held target reached, a path end, a stop), then the
run ends. Exit status: 0 at rest, 1 on a fault or an e-stop, 2 for unusable
input (a bad line names its number; the robot is first braked to rest).

Obstacles: the head is kept within the obstacle-free span around where it
starts (:func:`scdm.safety.obstacle_free_span`, said on stderr); a target or
a speed beyond it brakes to rest at its edge. A start where the body is not
clear of the obstacles is refused (exit 2), and so, before anything moves,
is a robot farther than ``--start-tolerance`` from the start or an approach
there (from the measured pose) that meets an obstacle.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import math
import queue
import re
import sys
import threading
from typing import IO, Any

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
from scdm.hardware.errors import ApproachRefused, ControllerError
from scdm.hardware.plans import sample_for_controller
from scdm.hardware.serial import SerialController
from scdm.hardware.sim import SimController
from scdm.hardware.streaming import StreamingController
from scdm.motion.commands import Command, Speed, Stop, Target
from scdm.motion.follower_model import FollowerModel
from scdm.motion.online import OnlineFollower, Sample
from scdm.safety import contact_check, obstacle_free_span
from scdm.scene.bounds import excerpt
from scdm.scene.scene_file import Scene

DEAD_MAN = 0.5
"""Seconds without a command after which a ``speed`` motion is braked to rest."""
MAX_WAIT = 600.0
"""The longest ``wait`` (s): a script that means to pause longer is cut off by it, loudly."""
QUOTE_CHARS = 200
"""Longest quotation of a bad line or word in an error message."""
NUMBER = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?", re.ASCII)
"""A decimal number in ASCII digits (``float``'s other spellings are refused)."""
TRACKING_EVERY = 5
"""Periods between updates of the printed tracking error (0.1 s at 50 Hz): turning a
measurement into joint points (the inverse cable model) costs more than the rest of a period."""


@dataclasses.dataclass(frozen=True)
class Wait:
    """Let ``seconds`` pass under the current command before reading the next line."""

    seconds: float


@dataclasses.dataclass(frozen=True)
class EStop:
    """Stop the motors at once (latched on the device)."""


Line = Command | Wait | EStop


def parse_line(text: str, number: int) -> Line | None:
    """One command line; None for a blank line or a comment.

    Raises:
        InputError: the line is not a command (the problem names the line).
    """
    words = text.split("#", 1)[0].split()
    where = f"line {number}"
    if not words:
        return None
    name, rest = words[0].lower(), words[1:]
    arity = {"target": 1, "speed": 1, "wait": 1, "stop": 0, "estop": 0}
    if name not in arity:
        raise InputError(
            Problem(where, f"unknown command {_quote(words[0])} (target, speed, stop, estop, wait)")
        )
    if len(rest) != arity[name]:
        raise InputError(Problem(where, f"{name} takes {arity[name]} value(s), got {len(rest)}"))
    if name == "stop":
        return Stop()
    if name == "estop":
        return EStop()
    word = rest[0]
    if word.lower() in ("nan", "inf", "+inf", "-inf", "infinity", "+infinity", "-infinity"):
        raise InputError(Problem(where, f"{name}: {_quote(word)} is not a finite number"))
    if len(word) > 64 or not NUMBER.fullmatch(word):  # no float() of a megabyte of digits
        hint = "; write numbers in ASCII digits 0-9" if not word.isascii() else ""
        raise InputError(Problem(where, f"{name}: {_quote(word)} is not a number{hint}"))
    value = float(word)
    if not math.isfinite(value):
        raise InputError(Problem(where, f"{name}: {_quote(word)} is not a finite number"))
    if name == "target":
        return Target(value)
    if name == "speed":
        if abs(value) > 1.0:
            raise InputError(Problem(where, f"speed {value:g} is outside -1 .. 1"))
        return Speed(value)
    if value < 0.0:
        raise InputError(Problem(where, f"wait {value:g}: seconds must not be negative"))
    if value > MAX_WAIT:
        raise InputError(Problem(where, f"wait {value:g}: at most {MAX_WAIT:g} s"))
    return Wait(value)


def _quote(word: str) -> str:
    """``word`` quoted for a message, cut to :data:`QUOTE_CHARS` characters."""
    return excerpt(word, limit=QUOTE_CHARS)


def add_teleop_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scdm teleop`` on the main parser's sub-commands."""
    p = subparsers.add_parser(
        "teleop",
        help="follow commands from stdin in real time on a controller (sim or serial)",
        description="Read target/speed/stop/estop/wait lines on stdin and stream the online "
        "follower's samples at the control period. Exit 0 at rest, 1 on a fault or e-stop, "
        "2 for unusable input.",
    )
    p.add_argument("scene", help="scene JSON file")
    p.add_argument("--controller", choices=CONTROLLERS, default="sim")
    p.add_argument("--port", help="serial port for --controller serial (e.g. /dev/pts/3)")
    add_baud_argument(p)
    add_start_argument(p)
    p.add_argument(
        "--fast", action="store_true", help="sim, mujoco: a virtual clock, as fast as possible"
    )
    add_physics_arguments(p)
    p.set_defaults(func=cmd_teleop)


def cmd_teleop(args: argparse.Namespace, *, stdin: IO[str] | None = None) -> int:
    """Run ``scdm teleop``; returns the exit status."""
    try:
        if args.controller == "serial" and not args.port:
            raise InputError(Problem("--port", "is required with --controller serial"))
        start = parse_start(args.start)
        tolerance = start_tolerance(args)
        scene = Scene.load(args.scene)
        if args.controller == "serial":
            check_line(scene, args.baud)
        model = FollowerModel.from_scene(scene)
    except ScdmError as exc:
        return _fail(2, [str(p) for p in exc.problems])
    # The first target is approached from the measured pose: refused beyond the start
    # tolerance or through an obstacle, before anything moves.
    guard = {
        "start_tolerance": tolerance,
        "approach_check": contact_check(scene.obstacles, diameter=scene.robot.link_diameter),
    }
    controller: StreamingController
    try:
        if args.controller == "serial":
            controller = SerialController(port=args.port, baudrate=args.baud, **guard)
        elif args.controller == "mujoco":
            controller = physics_controller(scene, args, realtime=not args.fast, **guard)
        else:
            controller = SimController(realtime=not args.fast, **guard)
        recorder = open_recorder(args, scene)
    except ScdmError as exc:
        return _fail(2, [str(p) for p in exc.problems])
    with recording_to(controller, recorder), controller:
        try:
            controller.connect()
        except ControllerError as exc:
            return _fail(1, [str(p) for p in exc.problems])
        try:
            head, _ = start_head_length(controller, scene, start)
            follower = OnlineFollower(model, head_length=head)
            low, high = obstacle_free_span(
                model.solver, scene.obstacles, diameter=scene.robot.link_diameter, head_length=head
            )
            follower.keep_within(low, high)
        except ScdmError as exc:
            return _fail(2, [str(p) for p in exc.problems])
        print(
            f"keeping the head within {low:.1f} .. {high:.1f} mm: the body is clear of the "
            "obstacles there",
            file=sys.stderr,
        )
        lines = _Reader(sys.stdin if stdin is None else stdin)
        code = Teleop(scene, follower, controller, lines).run()
        stats = controller.period_stats()
        if stats is not None:
            print(f"periods: {stats}", file=sys.stderr)
        return code


class _Reader:
    """Lines of stdin read by a thread, so the control loop never blocks on input."""

    def __init__(self, stream: IO[str]) -> None:
        self.lines: queue.Queue[tuple[int, str] | None] = queue.Queue()
        self.eof = False
        thread = threading.Thread(target=self._main, args=(stream,), daemon=True)
        thread.start()

    def _main(self, stream: IO[str]) -> None:
        for number, text in enumerate(stream, start=1):
            self.lines.put((number, text))
        self.lines.put(None)

    def next(self) -> tuple[int, str] | None:
        """The next line if one has arrived, else None (``eof`` tells the end)."""
        try:
            item = self.lines.get_nowait()
        except queue.Empty:
            return None
        if item is None:
            self.eof = True
        return item


class Teleop:
    """The control loop: the latest command, one follower sample, one streamed target."""

    def __init__(
        self,
        scene: Scene,
        follower: OnlineFollower,
        controller: StreamingController,
        lines: _Reader,
    ) -> None:
        self.scene, self.follower, self.controller, self.lines = scene, follower, controller, lines
        self.command: Command = Stop()
        self.text = "stop"
        self.wait_until: float | None = None
        self.last_command = 0.0
        self.tracking: float | None = None
        self.error: list[str] | None = None

    def run(self) -> int:
        sample = self.follower.current()
        gc.collect()
        gc.freeze()  # the model's arrays leave the collector's generations: no long pauses
        periods = 0
        while True:
            code = self._read(sample.t)
            if code is not None:
                return code
            if (
                isinstance(self.command, Speed)
                and self.wait_until is None
                and sample.t - self.last_command >= DEAD_MAN - 1e-9
                and sample.state == "moving"
            ):
                self.command, self.text = Stop(), "stop (dead man: no command for 0.5 s)"
            sample = self.follower.step(self.command)
            try:
                target = sample_for_controller(sample, self.scene, self.follower.model)
                self.controller.stream(target)
            except ControllerError as exc:
                status = self.controller.status()
                self._print(sample, state=status.state)
                refused = isinstance(exc, ApproachRefused)  # nothing moved: unusable input
                return _fail(2 if refused else 1, [str(p) for p in exc.problems])
            periods += 1
            if periods % TRACKING_EVERY == 0:
                telemetry = self.controller.telemetry()
                self.tracking = None if telemetry is None else telemetry.tracking_error
            self._print(sample)
            idle = self.wait_until is None and self.lines.eof
            if sample.state != "moving" and (idle or self.error is not None):
                self.controller.stop()
                if self.error is not None:
                    return _fail(2, self.error)
                return 0

    def _read(self, now: float) -> int | None:
        """Take every line that has arrived (up to a ``wait``); an exit status for an e-stop."""
        if self.wait_until is not None:
            if now < self.wait_until - 1e-9:
                return None
            self.wait_until, self.last_command = None, now
        while self.error is None and not self.lines.eof:
            item = self.lines.next()
            if item is None:
                return None
            number, text = item
            try:
                line = parse_line(text, number)
            except InputError as exc:
                self.error = [str(p) for p in exc.problems]
                self.command, self.text = Stop(), "stop (bad input)"
                return None
            if line is None:
                continue
            self.controller.note_command(text.split("#", 1)[0].strip(), source=f"line {number}")
            self.last_command = now
            if isinstance(line, EStop):
                self.controller.emergency_stop(f"estop on line {number}")
                status = self.controller.wait(1.0)
                return _fail(1, [f"line {number}: emergency stop ({status.state})"])
            if isinstance(line, Wait):
                self.wait_until = now + line.seconds
                return None
            self.command, self.text = line, text.split("#", 1)[0].strip()
        return None

    def _print(self, sample: Sample, *, state: str | None = None) -> None:
        record: dict[str, Any] = {
            "t": round(sample.t, 9),
            "head_length": sample.head_length,
            "head_speed": sample.head_speed,
            "joints": sample.joints.tolist(),
            "state": sample.state if state is None else state,
            "command": self.text,
            "tracking_error_mm": self.tracking,
        }
        print(json.dumps(record), flush=True)


def _fail(code: int, messages: list[str]) -> int:
    for message in messages:
        print(f"error: {message}", file=sys.stderr)
    return code


__all__ = [
    "DEAD_MAN",
    "MAX_WAIT",
    "QUOTE_CHARS",
    "EStop",
    "Teleop",
    "Wait",
    "add_teleop_parser",
    "cmd_teleop",
    "parse_line",
]
