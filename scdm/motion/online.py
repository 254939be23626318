"""Online following: the head follows the operator's latest command, period by period, in limits.

The offline planner (:mod:`scdm.motion.optimal`) time-scales a whole known
move. A teleoperated robot does not know its move in advance: every control
period the operator may ask for a new target head length, a new signed head
speed, or a stop. :class:`OnlineFollower` answers each period with the next
sample, such that for *any* command sequence every joint point's speed and
acceleration, as the finite differences of the samples it returns
(:func:`scdm.motion.trajectory.finite_differences`), stay within v_max and
a_max (and, when the limits carry the robot's actuators, every cable's and
the drum's speed and acceleration as the controllers check them), the head
never leaves [0, path length], and a held target is reached exactly and held
at rest.

How. Joint velocity is J'(h) hdot and acceleration J''(h) hdot^2 + J'(h) hddot
(h the head sliding length), so the joint limits become limits of a 1-D
motion with state-dependent bounds. :class:`FollowerModel` computes them once
per control-point set on a fine grid of h (vectorised) with the offline
method's own model, :mod:`scdm.motion.timescaling`: a cap on x = hdot^2 at
every node (speed, curvature, and the kinks where the body changes control
lines or a joint leaves the drum), and a bound alpha on |hddot| on every
segment (the smaller of the speed-up and slow-down bounds: one bound either
way keeps the closed-form integration, :mod:`scdm.motion.integration`,
simple). It also runs the backward pass twice, once towards each end of the path: B_f(h) (resp.
B_b(h)) is the largest x from which the head can still brake to rest before
the end while holding every cap on the way.
Because a stop at a target t is a cap x = 0 there, the braking curve to t is
min(B_f(h), r(t) - r(h)) with r the running sum of 2 alpha dh, so a new
target costs nothing to plan.

Each period the follower then *integrates* the time-optimal rule of a 1-D
double integrator over the period in continuous time (accelerate at alpha
until the braking curve, follow it, brake at alpha when above it), in closed
form on the grid segments, and samples the result at the period's end. A
continuous motion with |hddot| <= alpha sampled every T has second differences
within alpha T^2, so the samples inherit the model's guarantees. The sample
is then VERIFIED by finite differences against the previous two samples, and
if it breaks a limit anyway (the grid is a model) the follower picks, among
constant-acceleration motions over the period, the feasible one closest to
the plan: the guarantee does not rest on the model alone.

The path may grow while the robot moves (:meth:`OnlineFollower.with_path`):
control points appended ahead of the head never move the body already
followed (the exit hand-over is causal, :mod:`scdm.scp.handover`), so the new
path takes effect at once. An edit that would move the body where it is now,
or that the head can no longer brake for, is refused with
:class:`PathEditError`; the robot is never moved there silently.

Where each part lives: the commands in :mod:`scdm.motion.commands`, the model
in :mod:`scdm.motion.follower_model`, the closed-form integration in
:mod:`scdm.motion.integration`; the follower here verifies and repairs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.errors import InputError, Problem
from scdm.motion.commands import Command, FollowerState, Target
from scdm.motion.follower_model import FollowerModel
from scdm.motion.integration import advance
from scdm.motion.limits import evaluate
from scdm.motion.plan import plan
from scdm.motion.trajectory import MotionLimits, Trajectory
from scdm.scene.scene_file import Scene
from scdm.scp.solver import SlidingControlPoints
from scdm.tolerances import LENGTH_RTOL

CANDIDATES = 33
"""Constant-acceleration motions tried when a planned sample fails its finite-difference check."""


EDIT_RTOL = 1e-9
"""Share of L by which an edited path may move the joints the follower already commanded."""


class PathEditError(InputError):
    """A path edit the follower refuses: it would move the body where it is now."""


@dataclasses.dataclass(frozen=True, eq=False)
class Sample:
    """One control period's output.

    Attributes:
        t: time (s), a multiple of the period after the start.
        head_length: L_H (mm).
        head_speed: signed head speed at the end of the period (mm/s).
        joints: (N + 1, 3) joint points (mm), tail first.
        joint_angles: (N, 2) joint angles (alpha, beta), radians (Eq. 3).
        drum_angle: drum rotation since L_H = 0 (rad); NaN for a feeder.
        state: see :data:`FollowerState`.
        speed_ratio: largest joint speed over v_max of the period that ended here.
        accel_ratio: largest joint acceleration over a_max at the previous sample.
    """

    t: float
    head_length: float
    head_speed: float
    joints: np.ndarray
    joint_angles: np.ndarray
    drum_angle: float
    state: FollowerState
    speed_ratio: float
    accel_ratio: float


@dataclasses.dataclass(frozen=True, eq=False)
class FollowerStatus:
    """The follower's state as a plain value (enough to resume it).

    Attributes:
        t: time of the last sample (s).
        head_length: L_H of the last sample (mm).
        head_speed: signed head speed (mm/s) of the continuous motion there.
        joints: (N + 1, 3) the last sample's joint points.
        previous_joints: (N + 1, 3) the sample before (equal to ``joints`` at rest).
        state: what the last sample was.
        previous_head_length: L_H of the sample before.
        actuators: (3N + 1,) cable lengths and drum angle of the last sample,
            when the limits hold the actuators (None: computed when needed).
        previous_actuators: the same of the sample before.
    """

    t: float
    head_length: float
    head_speed: float
    joints: np.ndarray
    previous_joints: np.ndarray
    state: FollowerState
    previous_head_length: float
    actuators: np.ndarray | None = None
    previous_actuators: np.ndarray | None = None


class OnlineFollower:
    """Follows the operator's latest command one control period at a time (see the module).

    Args:
        model: the path's :class:`FollowerModel` (or build one with :meth:`from_scene`).
        head_length: where the head is now (mm).
        head_speed: its signed speed now (mm/s); 0 at rest. Moving, the
            previous sample is taken one period back at that speed.
        t: the time of the current sample (s).

    Raises:
        InputError: the head is off the path, or moving too fast to stop
            within the limits before the path's end.
    """

    def __init__(
        self,
        model: FollowerModel,
        *,
        head_length: float,
        head_speed: float = 0.0,
        t: float = 0.0,
    ) -> None:
        self.model = model
        h, v = float(head_length), float(head_speed)
        length = model.path_length
        tol = LENGTH_RTOL * max(length, 1.0)
        problems = []
        if not (math.isfinite(h) and -tol <= h <= length + tol):
            problems.append(Problem("head_length", f"{h!r} is outside the path [0, {length:.3f}]"))
        if not (math.isfinite(v) and abs(v) <= model.head_speed):
            problems.append(
                Problem("head_speed", f"{v!r} mm/s is beyond the head speed {model.head_speed:g}")
            )
        if problems:
            raise InputError(problems)
        h = min(max(h, 0.0), length)
        if v != 0.0 and v * v > model.brake_curve(h, 1 if v > 0 else -1) * (1.0 + 1e-6):
            raise InputError(
                Problem(
                    "head_speed",
                    f"{v:g} mm/s at L_H={h:g} is faster than the limits allow "
                    "there (the head could not slow down in time for the path ahead)",
                )
            )
        joints = model.joints(h)
        back = min(max(h - v * model.limits.period, 0.0), length)
        previous = joints if v == 0.0 else model.joints(back)
        state: FollowerState = "moving" if v else "stopped"
        self._status = FollowerStatus(t, h, v, joints, previous, state, back)
        self._bounds = (0.0, length)
        self._status = self._with_actuators(self._status)

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        *,
        head_length: float = 0.0,
        head_speed: float = 0.0,
        limits: MotionLimits | None = None,
    ) -> OnlineFollower:
        """A follower on a scene's path and limits, from the given state."""
        model = FollowerModel.from_scene(scene, limits)
        return cls(model, head_length=head_length, head_speed=head_speed)

    @property
    def status(self) -> FollowerStatus:
        """The current state as a plain value."""
        return self._status

    @property
    def limits(self) -> MotionLimits:
        return self.model.limits

    @property
    def at_rest(self) -> bool:
        return self._status.state != "moving"

    @property
    def bounds(self) -> tuple[float, float]:
        """The head lengths the follower keeps to (mm): the whole path, or :meth:`keep_within`."""
        return self._bounds

    def keep_within(self, low: float, high: float) -> None:
        """Keep the head within [``low``, ``high``]: a target beyond is held at the bound.

        A keep-out for teleoperation, e.g. the obstacle-free span around the
        robot (:func:`scdm.safety.obstacle_free_span`): a target or a speed
        command towards a bound brakes to rest on it within the limits, as at
        a path end.

        Raises:
            InputError: the bounds are not an interval of the path holding
                the head, or the head, at its speed, cannot stop before them.
        """
        lo, hi = float(low), float(high)
        st, length = self._status, self.model.path_length
        h, v = st.head_length, st.head_speed
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= h <= hi <= length):
            raise InputError(
                Problem("bounds", f"[{lo!r}, {hi!r}] must lie in [0, {length:.3f}] and hold {h:g}")
            )
        if v != 0.0:
            room = (hi if v > 0 else lo) - h
            rate = self._brake_rate(h, 1 if v > 0 else -1)
            brake = v * v / (2.0 * rate) if rate > 0.0 else math.inf
            if brake > abs(room) * (1.0 + 1e-9) + 1e-9:
                raise InputError(
                    Problem("bounds", f"at {abs(v):.3g} mm/s the head cannot stop within {room:g}")
                )
        self._bounds = (lo, hi)

    def _brake_rate(self, h: float, direction: int) -> float:
        """The smallest deceleration bound (mm/s^2) of the grid ahead of ``h``."""
        model = self.model
        i = model.segment(h)
        alpha = model.alpha[i:] if direction > 0 else model.alpha[: i + 1]
        return float(np.min(alpha)) if len(alpha) else math.inf

    def restore(self, status: FollowerStatus) -> None:
        """Carry on from a state this follower (or one on the same path) produced."""
        self._status = status

    # -- one period -----------------------------------------------------------------------

    def step(self, command: Command) -> Sample:
        """The next sample under ``command`` (the operator's latest)."""
        model, st = self.model, self._status
        period = model.limits.period
        h1, v1, state = advance(
            model, st.head_length, st.head_speed, command, period, bounds=self._bounds
        )
        low, high = self._bounds
        h1 = min(max(h1, low), high)  # the closed-form integration's rounding at a bound
        st = self._with_actuators(st)
        joints = model.joints(h1)
        angles, drum = model.angles(joints, h1)
        positions = model.actuators(angles, drum)
        ratio_v, ratio_a = self._ratios(joints, positions)
        if ratio_v > 1.0 or ratio_a > 1.0:
            planned = h1
            h1, v1, joints, ratio_v, ratio_a = self._repair(h1)
            angles, drum = model.angles(joints, h1)
            positions = model.actuators(angles, drum)
            if h1 != planned or v1 != 0.0:
                state = "moving"
        self._status = FollowerStatus(
            st.t + period,
            h1,
            v1,
            joints,
            st.joints,
            state,
            st.head_length,
            positions,
            st.actuators,
        )
        return Sample(st.t + period, h1, v1, joints, angles, drum, state, ratio_v, ratio_a)

    def _with_actuators(self, st: FollowerStatus) -> FollowerStatus:
        """``st`` with its actuator positions filled in (a restored status may lack them)."""
        model = self.model
        if model.limits.actuators is None or (
            st.actuators is not None and st.previous_actuators is not None
        ):
            return st
        now = model.actuators(*model.angles(st.joints, st.head_length))
        before = model.actuators(*model.angles(st.previous_joints, st.previous_head_length))
        return dataclasses.replace(st, actuators=now, previous_actuators=before)

    def current(self) -> Sample:
        """The current sample again (what the robot was last told)."""
        st = self._status
        angles, drum = self.model.angles(st.joints, st.head_length)
        return Sample(
            st.t, st.head_length, st.head_speed, st.joints, angles, drum, st.state, 0.0, 0.0
        )

    def _ratios(
        self, joints: np.ndarray, positions: np.ndarray | None = None
    ) -> tuple[float, float]:
        """Largest speed and acceleration over their limits of a new sample (joints, actuators)."""
        st, lim = self._status, self.model.limits
        t = lim.period
        step = joints - st.joints
        bend = step - (st.joints - st.previous_joints)
        v = float(np.sqrt(np.einsum("ij,ij->i", step, step).max())) / t / lim.v_max
        a = float(np.sqrt(np.einsum("ij,ij->i", bend, bend).max())) / (t * t) / lim.a_max
        if positions is not None and st.actuators is not None:
            before = st.actuators if st.previous_actuators is None else st.previous_actuators
            av, aa = self.model.actuator_ratios(positions, st.actuators, before)
            v, a = max(v, av), max(a, aa)
        return v, a

    def _repair(self, planned: float) -> tuple[float, float, np.ndarray, float, float]:
        """The feasible constant-acceleration motion over the period closest to the plan."""
        model, st = self.model, self._status
        lim = model.limits
        t = lim.period
        h0, v0 = st.head_length, st.head_speed
        acc = lim.a_max * np.linspace(-1.0, 1.0, CANDIDATES)
        h = h0 + v0 * t + 0.5 * acc * t * t
        v = v0 + acc * t
        # A motion that turns within the period ends where the turn and the rest put it.
        inside = (h >= 0.0) & (h <= model.path_length)
        h, v = h[inside], v[inside]
        joints = model.joints_batch(h)
        step = joints - st.joints
        bend = step - (st.joints - st.previous_joints)
        rv = np.sqrt(np.einsum("kij,kij->ki", step, step).max(axis=1)) / t / lim.v_max
        ra = np.sqrt(np.einsum("kij,kij->ki", bend, bend).max(axis=1)) / t**2 / lim.a_max
        worst = np.maximum(rv, ra)
        if lim.actuators is not None:
            # Rare (the model already holds the actuators): the cable model per candidate.
            for k in range(h.size):
                positions = model.actuators(*model.angles(joints[k], float(h[k])))
                assert positions is not None
                worst[k] = max(worst[k], *self._ratios(joints[k], positions))
        ok = np.flatnonzero(worst <= 1.0 - 1e-6)
        # The feasible motion nearest the plan; if none (never seen), the least excess.
        pick = int(ok[np.argmin(np.abs(h[ok] - planned))]) if ok.size else int(np.argmin(worst))
        h1, v1 = float(h[pick]), float(v[pick])
        if v1 * v1 > model.brake_curve(h1, 1 if v1 > 0 else -1) and v1 != 0.0:
            v1 = math.copysign(math.sqrt(max(model.brake_curve(h1, 1 if v1 > 0 else -1), 0.0)), v1)
        joints1 = model.joints(h1)
        ratio_v, ratio_a = self._ratios(joints1, model.actuators(*model.angles(joints1, h1)))
        return h1, v1, joints1, ratio_v, ratio_a

    # -- a growing path -------------------------------------------------------------------

    def with_path(self, new: SlidingControlPoints | FollowerModel) -> OnlineFollower:
        """A follower on an edited path, carrying on from this one's state without a stop.

        Control points appended ahead of the head (or moved where the body has
        not been yet) take effect at once. Build the :class:`FollowerModel` in
        a worker and pass it here to keep the control loop free of the cost.

        Raises:
            PathEditError: the edit moves the joints already commanded (the
                body where it is now), the new path ends behind the head, or
                the head, at its speed, can no longer brake for the new path.
                Stop first and build a new follower from the robot's state.
        """
        model = new if isinstance(new, FollowerModel) else FollowerModel(new, self.model.limits)
        st = self._status
        where = f"L_H={st.head_length:.3f}"
        if st.head_length > model.path_length:
            raise PathEditError(
                Problem("path", f"the edited path ends at {model.path_length:.3f}, behind {where}")
            )
        tol = EDIT_RTOL * model.solver.link_length
        for name, h, old in (
            ("now", st.head_length, st.joints),
            ("one period ago", st.previous_head_length, st.previous_joints),
        ):
            moved = float(np.max(np.linalg.norm(model.joints(h) - old, axis=1)))
            if moved > tol:
                raise PathEditError(
                    Problem(
                        "path",
                        f"the edit moves the body where it is {name} ({where}) by {moved:.3g} mm; "
                        "edit only ahead of the head, or stop and start a new follower",
                    )
                )
        v = st.head_speed
        if v != 0.0:
            curve = model.brake_curve(st.head_length, 1 if v > 0 else -1)
            if v * v > curve * (1.0 + 1e-6) + 1e-12:
                raise PathEditError(
                    Problem(
                        "path",
                        f"at {abs(v):.3g} mm/s the head cannot brake in time for the edit "
                        f"ahead of {where}; edit farther ahead or slow down first",
                    )
                )
        out = OnlineFollower.__new__(OnlineFollower)
        out.model = model
        out._status = st
        out._bounds = (0.0, model.path_length)  # the caller keeps it within the new path's span
        return out


def follow_to(
    follower: OnlineFollower, target: float, *, max_samples: int = 10_000_000
) -> list[Sample]:
    """Samples from the follower's state until it is at rest on ``target`` (clipped to the path)."""
    out: list[Sample] = []
    command = Target(target)
    for _ in range(max_samples):
        sample = follower.step(command)
        out.append(sample)
        if sample.state == "at_target":
            return out
    raise InputError(Problem("target", f"not reached within {max_samples} samples"))


def plan_from_state(
    scene: Scene | SlidingControlPoints,
    *,
    head_length: float,
    stop: float | None,
    head_speed: float = 0.0,
    limits: MotionLimits | None = None,
) -> Trajectory:
    """A whole motion from the robot's current state to ``stop``: send from anywhere.

    At rest this is the offline time-optimal plan from the current head
    length (uncoiling or coiling back). Moving, the online follower first
    brakes or carries on within the limits and then goes to ``stop``; its
    samples start one period after the current state. Either way the result
    is a checked :class:`~scdm.motion.trajectory.Trajectory`, at rest at ``stop`` (None:
    the path's end)
    (its checks assume a rest before the first sample, so a moving start shows
    as an acceleration issue at sample 0; with the state before, it holds).

    Raises:
        InputError: a length off the path, a speed the limits cannot stop, bad limits.
    """
    if isinstance(scene, SlidingControlPoints):
        if limits is None:
            raise InputError(Problem("limits", "are required with a bare solver"))
        solver, lim = scene, limits
    else:
        solver = SlidingControlPoints.from_scene(scene)
        lim = MotionLimits.from_scene(scene) if limits is None else limits
    stop = solver.path_length if stop is None else stop
    if head_speed == 0.0:
        return plan(solver, start=head_length, stop=stop, limits=lim)
    follower = OnlineFollower(
        FollowerModel(solver, lim), head_length=head_length, head_speed=head_speed
    )
    heads = np.array([s.head_length for s in follow_to(follower, stop)])
    return evaluate(solver, heads, limits=lim, method="online", start_time=lim.period)


__all__ = [
    "CANDIDATES",
    "EDIT_RTOL",
    "FollowerStatus",
    "OnlineFollower",
    "PathEditError",
    "Sample",
    "follow_to",
    "plan_from_state",
]
