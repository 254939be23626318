"""The planned motion over time, from scdm's R-SCP planner when it is installed.

The app plays, plots and exports one :class:`Motion`: head sliding lengths
against time with the joint points. With :mod:`scdm.motion.optimal` present it is the
time-scaled R-SCP trajectory (Algorithm 1 with motion smoothing), planned by
:class:`MotionPlanner` on its own thread because one plan can take seconds
on a long path and cannot be interrupted. Until it is ready (or without
R-SCP) the motion is the head sliding at the constant speed ``v_max``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import pathlib
import tempfile
import threading
import traceback
from collections.abc import Callable
from typing import Literal

import numpy as np

from scdm import MotionLimits, ScdmError, Scene, SlidingControlPoints, Trajectory, plan

from .kept import KeptPaths

MotionSource = Literal["R-SCP", "constant head speed"]

MAX_UNIFORM_SAMPLES = 20_000
"""Most samples of an exported constant-speed motion."""


@dataclasses.dataclass(frozen=True)
class Motion:
    """Head sliding lengths and joint points against time.

    Attributes:
        t: (T,) sample times (s), increasing.
        head_lengths: (T,) head sliding lengths (mm), non-decreasing.
        joints: (T, N + 1, 3) joint points (mm), tail first.
        planning_angles: (T, N - 1) planning angles (rad).
        source: how the timing was planned.
        trajectory: scdm's :class:`~scdm.motion.trajectory.Trajectory` (R-SCP), or None.
    """

    t: np.ndarray
    head_lengths: np.ndarray
    joints: np.ndarray
    planning_angles: np.ndarray
    source: MotionSource
    trajectory: Trajectory | None = None

    @property
    def duration(self) -> float:
        """Length of the motion (s)."""
        return float(self.t[-1] - self.t[0])

    def head_at(self, time: float) -> float:
        """Head sliding length at ``time`` (s), clamped to the motion."""
        return float(np.interp(time, self.t, self.head_lengths))

    def time_at(self, head: float) -> float:
        """When the head is at ``head`` (mm)."""
        return float(np.interp(head, self.head_lengths, self.t))

    def joint_speeds(self) -> np.ndarray:
        """(T, N + 1) speed of every joint point (mm/s) over the cycle from each sample.

        R-SCP's own finite differences (the ones its limits are checked on)
        when it planned the motion; the last sample repeats the last cycle.
        """
        if len(self.t) < 2:
            return np.zeros(self.joints.shape[:2])
        if self.trajectory is not None:
            v = np.asarray(self.trajectory.joint_speeds())
        else:
            step = np.linalg.norm(np.diff(self.joints, axis=0), axis=-1)
            v = step / np.diff(self.t)[:, None]
        return np.vstack([v, v[-1:]])


def plan_motion(scene: Scene) -> Motion:
    """The R-SCP motion over the scene's whole path.

    Raises:
        scdm.ScdmError: the path cannot be planned (the message says where).
    """
    solver = SlidingControlPoints.from_scene(scene)
    traj = plan(solver, limits=MotionLimits.from_scene(scene))
    return Motion(
        t=np.asarray(traj.t, dtype=float),
        head_lengths=np.asarray(traj.head_lengths, dtype=float),
        joints=np.asarray(traj.joints, dtype=float),
        planning_angles=np.asarray(traj.planning_angles, dtype=float),
        source="R-SCP",
        trajectory=traj,
    )


def uniform_motion(
    scene: Scene, solver: SlidingControlPoints, *, heads: np.ndarray | None = None
) -> Motion:
    """The head sliding at ``v_max`` along the whole path.

    Sampled at the control period unless ``heads`` (mm) are given.
    """
    length = solver.path_length
    v = scene.limits.v_max
    if heads is None:
        steps = np.ceil(length / (v * scene.limits.period))
        n = int(np.clip(steps, 1, MAX_UNIFORM_SAMPLES - 1)) + 1
        heads = np.linspace(0.0, length, n)
    sol = solver.solve(heads)
    return Motion(
        t=heads / v,
        head_lengths=heads,
        joints=sol.joints,
        planning_angles=sol.planning_angles,
        source="constant head speed",
    )


def export_motion(motion: Motion, fmt: Literal["csv", "json"]) -> bytes:
    """The motion as a CSV or JSON file's bytes (scdm's own format for an R-SCP motion).

    The constant-speed CSV has one row per sample: ``t, head_length`` then
    ``x_j, y_j, z_j`` of every joint, tail first; its JSON has the same
    arrays under ``t``, ``head_lengths`` and ``joints``.
    """
    traj = motion.trajectory
    if traj is not None:
        if fmt == "json":
            return traj.to_json().encode("utf-8")
        with tempfile.TemporaryDirectory() as tmp:
            file = pathlib.Path(tmp) / "trajectory.csv"
            traj.to_csv(file)
            return file.read_bytes()
    if fmt == "json":
        joints = np.where(np.isfinite(motion.joints), motion.joints, np.nan)
        return json.dumps(
            {
                "source": motion.source,
                "t": motion.t.tolist(),
                "head_lengths": motion.head_lengths.tolist(),
                "joints": [[[_num(x) for x in p] for p in row] for row in joints],
            }
        ).encode("utf-8")
    n = motion.joints.shape[1]
    header = ["t", "head_length"] + [f"J{j}_{c}" for j in range(n) for c in "xyz"]
    flat = motion.joints.reshape(len(motion.t), -1)
    table = np.column_stack([motion.t, motion.head_lengths, flat])
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    np.savetxt(buf, table, delimiter=",", fmt="%.6f")
    return buf.getvalue().encode("utf-8")


def _num(x: float) -> float | None:
    return None if not np.isfinite(x) else float(x)


PlanDone = Callable[[int, "Motion | None", "str | None"], None]


@dataclasses.dataclass(frozen=True)
class _Planned:
    """One finished plan: the scene it was planned for and what came of it."""

    scene: Scene
    motion: Motion | None
    error: str | None

    def answers(self, scene: Scene) -> bool:
        """True when ``scene`` is the planned one: the same path, robot, obstacles and limits.

        The path is the key it was kept under. Obstacles are compared by
        identity: every edit of the path passes the scene's own on, and a
        scene opened anew has new ones.
        """
        kept = self.scene
        return (
            kept.robot == scene.robot
            and kept.obstacles is scene.obstacles
            and kept.limits == scene.limits
        )


class MotionPlanner:
    """A thread planning R-SCP motions for the newest path version asked for.

    A plan cannot be interrupted; a request made while one runs replaces
    any request still waiting, and is planned when the running one ends.
    The plans of the last :data:`~scdm_app.compute.kept.KEPT_PATHS` paths are kept:
    asking again for one of them (an undo, a redo) answers at once, from the
    caller's thread. A plan that finishes after a newer version was
    answered is kept but not reported.

    Args:
        on_done: called with ``(version, motion, error)``, from the thread
            (or from :meth:`request`'s caller for a kept plan).
    """

    def __init__(self, on_done: PlanDone) -> None:
        self._on_done = on_done
        self._cond = threading.Condition()
        self._request: tuple[int, Scene] | None = None
        self._busy = False
        self._stopped = False
        self._answered = -1
        self._kept: KeptPaths[_Planned] = KeptPaths()
        self._thread = threading.Thread(target=self._run, name="scdm-app-rscp", daemon=True)
        self._thread.start()

    def request(self, version: int, scene: Scene) -> None:
        """Plan ``scene`` (the edited scene of path ``version``), or answer from a kept plan."""
        with self._cond:
            kept = self._kept.get(scene.path)
            if kept is None or not kept.answers(scene):
                self._request = (version, scene)
                self._cond.notify_all()
                return
            self._request = None  # a plan still waiting is older than this answer
            self._answered = max(self._answered, version)
        self._on_done(version, kept.motion, kept.error)

    def busy(self) -> bool:
        """True while a plan runs or waits."""
        with self._cond:
            return self._busy or self._request is not None

    def close(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        self._thread.join(2.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._request is None and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                version, scene = self._request  # type: ignore[misc]
                self._request = None
                self._busy = True
            try:
                motion, error = plan_motion(scene), None
            except ScdmError as exc:
                motion, error = None, "; ".join(str(p) for p in exc.problems)
            except Exception as exc:  # reported, never raised into the thread's death
                traceback.print_exc()
                motion, error = None, f"{type(exc).__name__}: {exc}"
            with self._cond:
                self._kept.put(scene.path, _Planned(scene, motion, error))
                stale = version < self._answered
                self._answered = max(self._answered, version)
            try:
                if not stale:
                    self._on_done(version, motion, error)
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()
