"""Live mode: the robot follows the operator continuously through scdm's online follower.

GUI callbacks only record the operator's latest command (a target head
length, a signed speed fraction or stop) under :attr:`LiveLoop.lock`; one
thread (``scdm-app-live``) reads it once per control period, steps the
:class:`scdm.motion.OnlineFollower` and streams the sample to the controller
(:meth:`scdm.hardware.StreamingController.stream`, which waits out the
period). The follower keeps every joint within v_max and a_max whatever the
commands, so the loop only decides *which* command counts:

- Control: one client holds it at a time (:meth:`LiveLoop.take_control`,
  :meth:`LiveLoop.release`); a command from any other client is refused with
  a message that says who holds it.
- Dead man: when the holder's browser disconnects, or a speed command is not
  repeated within :data:`DEAD_MAN` seconds, the command becomes Stop and the
  follower brakes to rest within a_max. A held target needs no repetition
  (it stops by itself), but a disconnect stops it too.
- The path may be edited while moving (:meth:`LiveLoop.edit`, every kind of
  edit): an edit that changes the path where the body is, or where the head
  gets before it could take the new path, is refused at once with the
  reason; any other is handed on: its model is built on a helper thread and
  taken with ``follower.with_path`` without a stop. An edit the follower
  still refuses then is reported in :attr:`LiveLoop.refusals` with the path
  the robot goes on following, so the screen can be put back to it.
- Obstacles: the follower keeps the head within the obstacle-free span
  around the robot (:func:`scdm.safety.obstacle_free_span`), computed with
  each path off the loop's thread, so a target or a speed into an obstacle
  brakes to rest before the body meets it.

The loop starts from the head length the robot was last commanded to, never
from L_H = 0 unless that is where it is.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import math
import threading
from collections.abc import Callable
from typing import Literal

import numpy as np

from scdm import ScdmError, Scene
from scdm.errors import InputError
from scdm.hardware import ControllerError, Telemetry, sample_for_controller
from scdm.hardware.streaming import StreamingController
from scdm.hardware.timing import PeriodStats
from scdm.motion import (
    Command,
    FollowerModel,
    OnlineFollower,
    Sample,
    Speed,
    Stop,
    Target,
)
from scdm.safety import obstacle_free_span
from scdm.scene import Limits

DEAD_MAN = 0.5
"""Seconds without a repeated speed command after which the robot is braked to rest."""
HISTORY = 3000
"""Commanded samples kept (60 s at 50 Hz) for the view and the tests."""
EDIT_LEAD_S = 0.5
"""Seconds of head travel an edit must leave before it: the new path's model is built meanwhile."""

ClientId = int
LiveEnd = Literal["released", "estop", "fault", "closed"]


@dataclasses.dataclass(frozen=True)
class LiveView:
    """What the loop last did, as one value (read by the poll thread to draw it).

    Attributes:
        sample: the last commanded sample (None before the first).
        telemetry: the latest measurement against the previous target (turned into
            the robot's shape here, on the reader's thread, never in the loop).
        command: the command in force, in words (with the dead man's reason).
        owner: the client holding control (None: nobody; the robot is braked).
        running: the streaming thread is on.
        error: why the loop ended, when it ended on its own (fault, e-stop).
        span: the head lengths the robot keeps to (mm): the body is clear of
            the obstacles there (None before the follower is built).
        periods: what the control periods cost and how many overran (None
            before the first period).
    """

    sample: Sample | None
    telemetry: Telemetry | None
    command: str
    owner: ClientId | None
    running: bool
    error: str | None
    span: tuple[float, float] | None = None
    periods: PeriodStats | None = None


class LiveLoop:
    """The Live-mode control loop on a connected streaming controller.

    Args:
        controller: the connected controller (simulated or serial).
        scene: the scene whose path the robot follows.
        head_length: where the robot is now (mm): the last commanded head length.
        owner: the client turning Live on; it holds control.
        on_end: called (on the loop's thread) with the reason when the loop ends.
        on_brake: called with the reason each time the dead man brakes the robot
            (its browser left, or no command came for :data:`DEAD_MAN` s while moving).

    The follower is built on the loop's thread (it costs a solve of the
    path); when it cannot start there (head off the path, unusable path) the
    loop ends at once with ``on_end("fault", why)``.
    """

    def __init__(
        self,
        controller: StreamingController,
        scene: Scene,
        *,
        head_length: float,
        owner: ClientId | None,
        on_end: Callable[[LiveEnd, str | None], None] | None = None,
        on_brake: Callable[[str], None] | None = None,
    ) -> None:
        self._on_brake = on_brake
        self.controller = controller
        self.lock = threading.Lock()
        self._scene = scene
        self._start = float(head_length)
        self._follower: OnlineFollower | None = None
        self._command: Command = Stop()
        self._text = "stop"
        self._commanded_at = controller.now()
        self._owner = owner
        self._want = True
        self._pending_model: tuple[Scene, FollowerModel, tuple[float, float]] | None = None
        self._building = False
        self._build_request: Scene | None = None
        self._handed = scene.path  # the newest path accepted: the follower's, or on its way
        self._sample: Sample | None = None
        self._error: str | None = None
        self._running = True
        self._on_end = on_end
        self.samples: collections.deque[Sample] = collections.deque(maxlen=HISTORY)
        # Edits the follower refused after :meth:`edit` accepted them: (reason, the path it
        # goes on following).
        self.refusals: collections.deque[tuple[str, np.ndarray]] = collections.deque(maxlen=50)
        self._thread = threading.Thread(target=self._run, name="scdm-app-live", daemon=True)
        self._thread.start()

    # -- requests (GUI callbacks; cheap, never block on the loop) ------------------------------

    def command(self, command: Command, *, client: ClientId | None) -> str | None:
        """Record ``command`` from ``client`` as the latest; the refusal message, or None.

        The values come from a browser: a target that is not a finite number
        or a speed fraction outside -1 .. 1 is refused (a target beyond the
        path is clipped to it by the follower).
        """
        problem = _command_problem(command)
        if problem is not None:
            return problem
        with self.lock:
            refusal = self._refusal(client)
            if refusal is None:
                self._command, self._commanded_at = command, self.controller.now()
                self._text = _describe(command)
        return refusal

    def take_control(self, client: ClientId | None) -> str | None:
        """Give control to ``client`` if nobody holds it; the refusal message, or None."""
        with self.lock:
            if self._owner is not None and self._owner != client:
                return f"browser {self._owner} holds control; it must release it first"
            self._owner = client
        return None

    def take_over(self, client: ClientId) -> ClientId | None:
        """Emergency hand-over: ``client`` takes control whoever holds it; the robot brakes.

        Returns:
            The browser that held control before (None: nobody, or ``client`` itself).
        """
        with self.lock:
            before = self._owner
            self._owner = client
            self._command, self._text = Stop(), f"stop (browser {client} took over)"
        return None if before == client else before

    def release(self, client: ClientId | None) -> str | None:
        """``client`` gives control up: the robot brakes to rest; the refusal, or None."""
        with self.lock:
            refusal = self._refusal(client)
            if refusal is None:
                self._owner = None
                self._command, self._text = Stop(), "stop (control released)"
        return refusal

    def client_gone(self, client: ClientId) -> None:
        """A browser disconnected: if it held control, brake to rest (the dead man)."""
        with self.lock:
            gone = self._owner == client
            if gone:
                self._owner = None
                self._command, self._text = Stop(), "stop (dead man: the browser disconnected)"
        if gone:
            self._braked(f"browser {client}, which held control, disconnected")

    def edit(self, scene: Scene) -> str | None:
        """The path was edited (``scene`` has the new one): hand it on, or the refusal.

        Refused at once when the edit changes the path behind the point the
        head reaches before it could take the new path: where the body is
        now, plus :data:`EDIT_LEAD_S` of travel and the braking distance.
        Otherwise the new path's model is built off the loop and taken ahead
        of the head; should the follower still refuse it, the reason and the
        path it keeps following are put in :attr:`refusals`.
        """
        new = np.asarray(scene.path, dtype=float)
        with self.lock:
            follower = self._follower
            if follower is None:
                head, speed = self._start, 0.0
            else:
                status = follower.status
                head, speed = status.head_length, status.head_speed
            refusal = _edit_refusal(self._handed, new, head, speed, self._scene.limits)
            if refusal is not None:
                return refusal
            self._handed = new
        self._hand(scene)
        return None

    def _hand(self, scene: Scene) -> None:
        """Build ``scene``'s model off the loop; the loop takes it when it is ready."""
        with self.lock:
            self._build_request = scene
            if self._building:
                return
            self._building = True
        threading.Thread(target=self._build, name="scdm-app-live-model", daemon=True).start()

    def finish(self) -> None:
        """Brake to rest, hold the controller and end the loop (returns at once)."""
        with self.lock:
            self._want = False

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the loop to end; True once it has."""
        self._thread.join(timeout)
        return not self._thread.is_alive()

    # -- reading -------------------------------------------------------------------------------

    @property
    def owner(self) -> ClientId | None:
        with self.lock:
            return self._owner

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def head_length(self) -> float:
        """Where the robot was last commanded to (mm)."""
        with self.lock:
            follower = self._follower
        return self._start if follower is None else follower.status.head_length

    def view(self) -> LiveView:
        """The loop's latest output as one value."""
        telemetry = self.controller.telemetry()
        periods = self.controller.period_stats()
        with self.lock:
            follower = self._follower
            return LiveView(
                self._sample,
                telemetry,
                self._text,
                self._owner,
                self._running,
                self._error,
                None if follower is None else follower.bounds,
                periods,
            )

    # -- the loop ------------------------------------------------------------------------------

    def _refusal(self, client: ClientId | None) -> str | None:
        if self._owner is None:
            return "nobody holds control: take control first"
        if client != self._owner:
            return f"browser {self._owner} holds control; you are watching"
        return None

    def _latest(self, moving: bool) -> tuple[Command, bool]:
        """The command that counts this period (the dead man applied) and whether Live is on."""
        braked = False
        with self.lock:
            command = self._command
            # Also at rest (a path end): a stale speed must not start a motion later.
            now = self.controller.now()  # the robot's time: virtual on a stepped clock
            if isinstance(command, Speed) and now - self._commanded_at >= DEAD_MAN:
                command, self._command = Stop(), Stop()
                braked = moving
                if moving:
                    self._text = f"stop (dead man: no command for {DEAD_MAN:g} s)"
                else:
                    self._text = "stop"
            if not self._want:
                command = Stop()
            want, owner = self._want, self._owner
        if braked:
            self._braked(f"no command from browser {owner} for {DEAD_MAN:g} s")
        return command, want

    def _braked(self, why: str) -> None:
        if self._on_brake is not None:
            with contextlib.suppress(Exception):  # a log that fails never holds the loop up
                self._on_brake(why)

    def _run(self) -> None:
        end: LiveEnd = "released"
        error: str | None = None
        try:
            model = FollowerModel.from_scene(self._scene)
            follower = OnlineFollower(model, head_length=self._start)
            follower.keep_within(*_clear_span(self._scene, model, self._start))
            with self.lock:
                self._follower = follower
            while True:
                follower = self._take_new_path(follower)
                command, want = self._latest(not follower.at_rest)
                sample = follower.step(command)
                target = sample_for_controller(sample, self._scene, follower.model)
                try:
                    self.controller.stream(target)
                except ControllerError as exc:
                    state = self.controller.status().state
                    end = "estop" if state.startswith("estop") else "fault"
                    error = "; ".join(str(p) for p in exc.problems)
                    break
                with self.lock:
                    self._sample = sample
                    self.samples.append(sample)
                if not want and sample.state != "moving":
                    self.controller.stop()
                    break
        except ScdmError as exc:
            end, error = "fault", "; ".join(str(p) for p in exc.problems)
            self._hold()
        except Exception as exc:  # the loop must end cleanly: the robot is held
            end, error = "fault", f"{type(exc).__name__}: {exc}"
            self._hold()
        with self.lock:
            self._running = False
            self._error = error
        if self._on_end is not None:
            self._on_end(end, error)

    def _hold(self) -> None:
        with contextlib.suppress(ScdmError):
            self.controller.stop()

    def _take_new_path(self, follower: OnlineFollower) -> OnlineFollower:
        """The follower on the newest built path, if one is waiting and it may be taken."""
        with self.lock:
            pending, self._pending_model = self._pending_model, None
            if pending is not None and not np.array_equal(pending[0].path, self._handed):
                pending = None  # built for a path refused since, or superseded by a newer one
        if pending is None:
            return follower
        scene, model, span = pending
        try:
            new = follower.with_path(model)
            new.keep_within(*span)
        except InputError as exc:  # PathEditError, or a span the head has left or cannot keep
            self._refuse(scene, "; ".join(str(p) for p in exc.problems))
            return follower
        with self.lock:
            self._follower, self._scene = new, scene
        return new

    def _build(self) -> None:
        while True:
            with self.lock:
                scene, self._build_request = self._build_request, None
                if scene is None:
                    self._building = False
                    return
            try:
                model = FollowerModel.from_scene(scene)
                span = _clear_span(scene, model, self.head_length())
            except ScdmError as exc:
                self._refuse(scene, "; ".join(str(p) for p in exc.problems))
                continue
            with self.lock:
                self._pending_model = (scene, model, span)

    def _refuse(self, scene: Scene, reason: str) -> None:
        """The follower cannot take ``scene``'s path: it keeps its own, and says so."""
        with self.lock:
            if not np.array_equal(scene.path, self._handed):
                return  # a newer edit was handed meanwhile: it is built next
            followed = self._scene.path
            self._handed = followed
            self._build_request = None
            self.refusals.append((reason, followed))


def _edit_refusal(
    old: np.ndarray, new: np.ndarray, head: float, speed: float, limits: Limits
) -> str | None:
    """Why the edit from path ``old`` to ``new`` cannot be taken at ``head`` (mm), or None.

    Control point ``d``, the first that differs, turns the control lines
    from point ``d - 1`` on; the body lies on the control lines behind the
    head, so the edit is clear of it when that line starts where the head
    cannot be before the new path is taken.
    """
    n = min(len(old), len(new))
    differ = np.flatnonzero(np.any(old[:n] != new[:n], axis=1))
    first = int(differ[0]) if differ.size else n
    if first >= len(old) and len(old) == len(new):
        return None  # the same path
    if first == 0:
        return "path[0] is where the head leaves the base; it cannot change"
    starts = float(np.linalg.norm(np.diff(new[:first], axis=0), axis=1).sum())
    reach = head + abs(speed) * EDIT_LEAD_S + speed * speed / (2.0 * limits.a_max)
    if starts >= reach:
        return None
    return (
        f"it changes the path from control point {first} on, and that control line starts at "
        f"{starts:.1f} mm, where the body already is (head at {head:.1f} mm"
        + (f", reaching {reach:.1f} mm before it could take the new path" if reach > head else "")
        + "); edit only ahead of the head, or stop Live first"
    )


def _clear_span(scene: Scene, model: FollowerModel, head_length: float) -> tuple[float, float]:
    """The obstacle-free head lengths around ``head_length`` on ``model``'s path (raises)."""
    return obstacle_free_span(
        model.solver, scene.obstacles, diameter=scene.robot.link_diameter, head_length=head_length
    )


def _command_problem(command: Command) -> str | None:
    if isinstance(command, Target) and not math.isfinite(command.head_length):
        return f"target {command.head_length!r} is not a finite head length"
    if isinstance(command, Speed) and not (
        math.isfinite(command.fraction) and -1.0 <= command.fraction <= 1.0
    ):
        return f"speed {command.fraction!r} is outside -1 .. 1"
    return None


def _describe(command: Command) -> str:
    if isinstance(command, Target):
        return f"target {command.head_length:.1f} mm"
    if isinstance(command, Speed):
        return f"speed {command.fraction:+.2f}"
    return "stop"


__all__ = ["DEAD_MAN", "ClientId", "LiveEnd", "LiveLoop", "LiveView"]
