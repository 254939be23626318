"""Whether Send can be executed, judged before it is pressed (as MoveIt does before Execute).

:func:`plan_send` is what Send sends: the motion from where the robot is
(the head length it was last commanded to) to the chosen end (the path's end
or the head slider), uncoiling or coiling back, planned by
:func:`scdm.hardware.plan_from_current`. The controller adds the approach to
its first sample within its limits. :func:`judge` checks that motion as the
controller will (:func:`scdm.hardware.trajectory.check_trajectory`), and the
body along it against the obstacles (:func:`scdm.safety.first_contact`), and
returns a :class:`Verdict`: executable, or the first blocking problem in time
with where it is (control point, joint or obstacle, head length).

:class:`VerdictRunner` computes verdicts on its own thread, latest request
wins (:class:`~scdm_app.compute.worker.LatestWorker`), so the GUI never waits for a
plan; the controller panel asks it again whenever the path, the chosen end,
the robot's head length or the controller's state changes.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable

import numpy as np

from scdm import ScdmError, Scene
from scdm.errors import InputError, Problem
from scdm.hardware import ControllerTrajectory, plan_from_current
from scdm.hardware.cables import CABLES_PER_SEGMENT, LimitViolation
from scdm.hardware.trajectory import check_trajectory
from scdm.motion import plan_from_state
from scdm.motion.trajectory import Trajectory
from scdm.safety import MotionContact, first_contact

from .problems import point_near
from .worker import LatestWorker

STARTABLE = frozenset({"idle", "finished", "stopped"})
"""Controller states a trajectory can be loaded and started in."""
SAME_HEAD_MM = 1e-6
"""A send whose start and end are this close moves nothing."""


@dataclasses.dataclass(frozen=True)
class SendRequest:
    """What Send would send, and to what.

    Attributes:
        scene: the edited scene.
        start: the robot's head length (mm): where the motion starts.
        stop: the chosen end (mm), or None for the path's end.
        controller: the controller's state, None when none is connected.
        live: Live mode is on (Send is refused then).
        reason: why the controller is in its state (a fault's words), "" if none.
    """

    scene: Scene
    start: float
    stop: float | None
    controller: str | None
    live: bool
    reason: str = ""

    def key(self) -> tuple[object, ...]:
        """Equal for requests with the same answer (the scene by its path and identity)."""
        scene = self.scene
        return (
            scene.name,
            scene.path.tobytes(),
            round(self.start, 6),
            None if self.stop is None else round(self.stop, 6),
            self.controller,
            self.live,
        )


@dataclasses.dataclass(frozen=True)
class SendPlan:
    """The motion Send sends.

    Attributes:
        start: first head length (mm).
        stop: last head length (mm).
        trajectory: the planned motion (its head lengths place a problem).
        controller: the same motion as the controller takes it.
    """

    start: float
    stop: float
    trajectory: Trajectory
    controller: ControllerTrajectory


@dataclasses.dataclass(frozen=True)
class Verdict:
    """Can Send be executed, and if not, why and where.

    Attributes:
        executable: the motion passes every check the controller makes.
        sendable: executable, and the connected controller can take it now.
        text: one line in words (plain text: escape it for markdown).
        head: the head length of the blocking problem (mm), if located.
        point: the path control point it is near (never 0: path[0] is fixed).
        joint: the joint concerned, if any.
        obstacle: the obstacle the body meets (its index in the scene), if that is it.
    """

    executable: bool
    sendable: bool
    text: str
    head: float | None = None
    point: int | None = None
    joint: int | None = None
    obstacle: int | None = None


def path_length(scene: Scene) -> float:
    """The path's arc length (mm): the head slides along the polyline of control points."""
    return float(np.linalg.norm(np.diff(scene.path, axis=0), axis=1).sum())


def send_range(scene: Scene, *, start: float, stop: float | None) -> tuple[float, float]:
    """``(first, last)`` head lengths of the send, both clamped to the path."""
    length = path_length(scene)
    last = length if stop is None else stop
    return min(max(start, 0.0), length), min(max(last, 0.0), length)


def plan_send(scene: Scene, *, start: float, stop: float | None) -> SendPlan:
    """The motion Send sends: from the robot's head length ``start`` to ``stop``.

    Raises:
        ScdmError: the path or the lengths are unusable.
    """
    first, last = send_range(scene, start=start, stop=stop)
    controller = plan_from_current(scene, head_length=first, stop=last)
    trajectory = plan_from_state(scene, head_length=first, stop=last)
    return SendPlan(first, last, trajectory, controller)


def judge(request: SendRequest) -> Verdict:
    """The verdict on what Send would send for ``request`` (never raises for bad input)."""
    scene = request.scene
    state = request.controller
    if state is not None and state not in STARTABLE:
        if state in ("running", "paused"):
            text = f"A run is in progress ({state}): wait for its end, or stop it."
        elif "link is down" in request.reason:
            text = (
                f"The controller's {request.reason}: Reset cannot bring it back; "
                "disconnect, check the cable and the device, and connect again."
            )
        else:
            text = f"The controller is {state}: reset it first."
        return Verdict(False, False, text)
    try:
        first, last = send_range(scene, start=request.start, stop=request.stop)
        if abs(last - first) <= SAME_HEAD_MM:
            return Verdict(False, False, f"Nothing to send: the robot is at {last:.1f} mm already.")
        sent = plan_send(scene, start=request.start, stop=request.stop)
    except ScdmError as exc:
        problem = exc.problems[0] if exc.problems else None
        point = None if problem is None else problem.control_point
        text = "; ".join(str(p) for p in exc.problems[:2]) or "the path cannot be planned"
        return Verdict(False, False, f"Cannot plan: {text}", point=point)
    blocked = blocking(sent, scene)
    if blocked is not None:
        return blocked
    way = "uncoil" if sent.stop > sent.start else "coil back"
    motion = (
        f"{sent.start:.1f} -> {sent.stop:.1f} mm ({way}), "
        f"{float(sent.trajectory.t[-1] - sent.trajectory.t[0]):.1f} s"
    )
    if request.live:
        return Verdict(True, False, f"Executable ({motion}); turn Live off to send.")
    if request.controller is None:
        return Verdict(True, False, f"Executable ({motion}); connect a controller to send.")
    return Verdict(True, True, f"Executable: {motion}.")


def _blocked(sent: SendPlan, violations: list[LimitViolation], scene: Scene) -> Verdict:
    """The first problem in time, placed on the path."""
    v = min(violations, key=lambda x: (x.first_time, x.index))
    traj = sent.trajectory
    head = float(np.interp(v.first_time, traj.t, traj.head_lengths))
    row = int(np.clip(np.searchsorted(traj.t, v.first_time), 0, len(traj.t) - 1))
    joint = _joint_of(v, scene.robot.n_links)
    point = None
    if joint is not None:
        point = point_near(scene.path, traj.joints[row, joint])
    else:  # the drum: the body leaving it
        point = point_near(scene.path, scene.path[0])
    scale = math.degrees(1.0) if v.quantity == "joint angle" else 1.0
    unit = {"joint angle": "deg", "speed": "/s", "acceleration": "/s^2"}[v.quantity]
    if v.quantity != "joint angle":
        unit = ("rad" if v.name == "drum" else "mm") + unit
    more = _more_limits([x for x in violations if x is not v])
    text = (
        f"Blocked: {v.name}: {v.quantity} {abs(v.worst_value) * scale:.1f} {unit} over "
        f"{v.limit * scale:.1f} {unit}, from head {head:.0f} mm, near control point "
        f"{point}{more}; sending {sent.start:.1f} -> {sent.stop:.1f} mm"
    )
    return Verdict(False, False, text, head=head, point=point, joint=joint)


def blocking(sent: SendPlan, scene: Scene) -> Verdict | None:
    """The first problem in time that blocks ``sent``: a limit or an obstacle, or None."""
    violations = check_trajectory(sent.controller)
    contact = first_contact(
        sent.trajectory.joints, scene.obstacles, diameter=scene.robot.link_diameter
    )
    if contact is not None and (
        not violations or sent.trajectory.t[contact.row] <= min(v.first_time for v in violations)
    ):
        return _meets(sent, contact, scene, limits=violations)
    return _blocked(sent, violations, scene) if violations else None


def send_refusal(sent: SendPlan, scene: Scene) -> InputError | None:
    """Why Send must not send ``sent`` (what the verdict says), or None."""
    blocked = blocking(sent, scene)
    if blocked is None:
        return None
    return InputError(
        Problem("", blocked.text.removeprefix("Blocked: "), control_point=blocked.point)
    )


def _meets(
    sent: SendPlan, contact: MotionContact, scene: Scene, *, limits: list[LimitViolation]
) -> Verdict:
    """The body meets an obstacle before any limit is broken: where, and which obstacle."""
    traj = sent.trajectory
    head = float(traj.head_lengths[contact.row])
    point = point_near(scene.path, traj.joints[contact.row, contact.link + 1])
    also = _more_limits(limits)
    text = (
        f"Blocked: {contact.describe(f'at head {head:.0f} mm')}, near control point {point}"
        f"{also}; sending {sent.start:.1f} -> {sent.stop:.1f} mm"
    )
    return Verdict(False, False, text, head=head, point=point, obstacle=contact.obstacle_index)


def _more_limits(others: list[LimitViolation], shown: int = 3) -> str:
    """The other limits this motion breaks, named, so that no bare count is read as the
    Problems tab's (which lists the path's problems by control point, not the motion's)."""
    if not others:
        return ""
    names = ", ".join(f"{x.name} {x.quantity}" for x in others[:shown])
    tail = ", ..." if len(others) > shown else ""
    word = "limit" if len(others) == 1 else "limits"
    return f" (and {len(others)} more {word} of this motion: {names}{tail})"


def _joint_of(v: LimitViolation, n_links: int) -> int | None:
    """The joint a limit belongs to: the joint itself, or the one a cable segment ends at."""
    if v.quantity == "joint angle":
        return int(min(max(v.index, 0), n_links))
    if v.name == "drum":
        return None
    return int(min(v.index // CABLES_PER_SEGMENT, n_links))


class VerdictRunner:
    """Computes verdicts on its own thread; the newest request wins.

    Args:
        on_verdict: called (on the runner's thread) with each verdict and its request.
        on_error: called with a traceback when judging raised.
    """

    def __init__(
        self,
        on_verdict: Callable[[Verdict, SendRequest], None],
        *,
        on_error: Callable[[str], None] | None = None,
    ) -> None:
        self._on_verdict = on_verdict
        self._lock = threading.Lock()
        self._request: SendRequest | None = None
        self._asked: tuple[object, ...] | None = None
        self._done: tuple[object, ...] | None = None
        self.computed = 0
        self._worker = LatestWorker(frame=self._run, on_error=on_error, name="scdm-app-verdict")

    def request(self, request: SendRequest) -> None:
        """Judge ``request`` (cheap; a request equal to the last one is not judged again)."""
        key = request.key()
        with self._lock:
            if key == self._asked:
                return
            self._asked = key
            self._request = request
        self._worker.poke()

    def forget(self) -> None:
        """Judge the next request even if it equals the last one (e.g. after a refusal)."""
        with self._lock:
            self._asked = None

    def _run(self) -> None:
        with self._lock:
            request = self._request
        if request is None:
            return
        verdict = judge(request)
        self.computed += 1
        with self._lock:
            current = self._asked == request.key()
        if current:
            self._on_verdict(verdict, request)

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until every request so far is judged (tests)."""
        return self._worker.wait_idle(timeout)

    def close(self) -> None:
        """Stop the thread."""
        self._worker.stop()


__all__ = [
    "blocking",
    "send_refusal",
    "SendPlan",
    "SendRequest",
    "Verdict",
    "VerdictRunner",
    "judge",
    "plan_send",
    "send_range",
]
