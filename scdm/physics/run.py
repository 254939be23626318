"""A plan played through the physics: what the body really does, sample by sample.

:func:`simulate_plan` commands the plan's cable lengths and drum angle
(:func:`~scdm.hardware.trajectory.trajectory_targets`) to the physical robot,
moving them linearly over each control period as the drives do, and records
the ground truth at every control sample. :class:`SimulationReport` holds the
per-sample figures (tip error, sag, slack cables, contacts, clearance) and
their worst, and says whether the body buckled.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from scdm.hardware.recording import RunRecorder
from scdm.hardware.trajectory import ControllerTrajectory, trajectory_targets
from scdm.physics.model import RobotModel
from scdm.physics.simulation import Contact, GroundTruth, PhysicsFault, RobotSimulation


@dataclasses.dataclass(frozen=True)
class SampleContact:
    """A contact at control sample ``sample``."""

    sample: int
    contact: Contact

    def to_json(self) -> dict[str, Any]:
        c = self.contact
        return {
            "sample": self.sample,
            "link": c.link,
            "obstacle": c.obstacle,
            "depth_mm": c.depth,
            "force_n": c.force,
            "position_mm": [float(v) for v in c.position],
        }


@dataclasses.dataclass(frozen=True)
class SimulationReport:
    """What the physical body did along a plan (one row per control sample reached).

    Attributes:
        t: (K,) sample times (s).
        joints: (K, N + 1, 3) true joint points (mm).
        planned: (K, N + 1, 3) the plan's joint points (mm).
        joint_angles: (K, N, 2) true joint angles (rad).
        tensions: (K, 3N) cable tensions (N).
        slack: (K, 3N) cables that do not pull.
        drum_torque: (K,) the drum servo's torque (N m).
        clearance: (K,) the body's least distance to an obstacle (mm).
        nearest: (K,) the obstacle at that distance.
        contacts: every contact of the first pose, then those of the first step of every
            period that had any, with its sample.
        angle_error: (K,) the largest joint-angle error against the plan (rad).
        gravity: (3,) gravity the run had (mm/s^2).
        buckle_angle: a joint this far from plan (rad) counts as buckled.
        fault: why the run stopped early (divergence, joint overrun), or None.
        cpu_seconds: process time the simulation took.
    """

    t: np.ndarray
    joints: np.ndarray
    planned: np.ndarray
    joint_angles: np.ndarray
    tensions: np.ndarray
    slack: np.ndarray
    drum_torque: np.ndarray
    clearance: np.ndarray
    nearest: tuple[str, ...]
    contacts: tuple[SampleContact, ...]
    angle_error: np.ndarray
    gravity: np.ndarray
    buckle_angle: float
    fault: str | None
    cpu_seconds: float

    @property
    def joint_errors(self) -> np.ndarray:
        """(K, N + 1) distance of every true joint from plan (mm)."""
        return np.linalg.norm(self.joints - self.planned, axis=-1)

    @property
    def tip_error(self) -> np.ndarray:
        """(K,) distance of the head from plan (mm)."""
        return self.joint_errors[:, -1]

    @property
    def sag(self) -> np.ndarray:
        """(K,) the largest drop of a joint below plan along gravity (mm; 0 without gravity)."""
        g = np.linalg.norm(self.gravity)
        if g == 0:
            return np.zeros(len(self.t))
        down = (self.joints - self.planned) @ (self.gravity / g)
        return np.maximum(down.max(axis=1), 0.0)

    @property
    def buckled(self) -> bool:
        """True when a joint came ``buckle_angle`` or more off plan: the cables lost the shape."""
        return bool(np.any(self.angle_error >= self.buckle_angle))

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per CPU second."""
        span = float(self.t[-1] - self.t[0]) if len(self.t) > 1 else 0.0
        return span / self.cpu_seconds if self.cpu_seconds > 0 else math.inf

    def to_json(self, *, samples: bool = False) -> dict[str, Any]:
        """The worst figures (and with ``samples`` every sample's)."""
        worst_tip = int(np.argmax(self.tip_error))
        out: dict[str, Any] = {
            "samples": len(self.t),
            "fault": self.fault,
            "buckled": self.buckled,
            "worst": {
                "tip_error_mm": float(self.tip_error[worst_tip]),
                "tip_error_t": float(self.t[worst_tip]),
                "joint_error_mm": float(self.joint_errors.max()),
                "sag_mm": float(self.sag.max()),
                "angle_error_deg": math.degrees(float(self.angle_error.max())),
                "slack_cables": int(self.slack.sum(axis=1).max()),
                "max_tension_n": float(self.tensions.max()),
                "drum_torque_nm": float(np.abs(self.drum_torque).max()),
                "min_clearance_mm": float(self.clearance.min()),
                "nearest": self.nearest[int(np.argmin(self.clearance))],
            },
            "contacts": [c.to_json() for c in self.contacts],
            "real_time_factor": (
                self.real_time_factor if math.isfinite(self.real_time_factor) else None
            ),
        }
        if samples:
            out["per_sample"] = {
                "t": self.t.tolist(),
                "tip_error_mm": self.tip_error.tolist(),
                "sag_mm": self.sag.tolist(),
                "slack_cables": self.slack.sum(axis=1).tolist(),
                "clearance_mm": self.clearance.tolist(),
            }
        return out


def simulate_plan(
    robot: RobotModel,
    trajectory: ControllerTrajectory,
    *,
    sample_every: int = 1,
    recorder: RunRecorder | None = None,
) -> SimulationReport:
    """Play ``trajectory`` through the physics from rest at its first sample.

    Args:
        robot: the physical robot (:func:`~scdm.physics.build_model` of the plan's scene).
        trajectory: the plan as a controller plays it.
        sample_every: read the ground truth every this many samples (the last always);
            contacts are taken in every period (the first step of each that has any).
        recorder: writes the plan, every target and every ground truth read, if given.

    Returns:
        The report; a divergence or a joint overrun ends it early with ``fault`` set.
    """
    sim = RobotSimulation(robot)
    targets = trajectory_targets(trajectory).positions
    sim.set_pose(
        trajectory.joint_angles[0],
        drum_angle=float(trajectory.drum_angle[0]),
        base_position=trajectory.base_position[0],
        base_rotation=trajectory.base_rotation[0],
    )
    rows: list[tuple[int, GroundTruth]] = [(0, sim.state())]
    if recorder is not None:
        recorder.plan(trajectory, time=float(trajectory.t[0]))
        _log(recorder, trajectory, targets, *rows[0])
    fault = None
    touches: list[SampleContact] = []
    sim.take_touch()  # a contact of the first pose is in the first row
    started = time.process_time()
    last = trajectory.n_samples - 1
    for k in range(1, trajectory.n_samples):
        try:
            follow(sim, trajectory, targets, k)
            sim.check_joint_limits()
        except PhysicsFault as exc:
            fault = str(exc)
            break
        # Met in this period, whatever sample_every reads.
        touches += [SampleContact(k, c) for c in sim.take_touch()]
        if k % sample_every == 0 or k == last:
            rows.append((k, sim.state()))
            if recorder is not None:
                _log(recorder, trajectory, targets, *rows[-1])
    cpu = time.process_time() - started
    return _report(robot, trajectory, rows, touches, fault, cpu)


def follow(
    sim: RobotSimulation, trajectory: ControllerTrajectory, targets: np.ndarray, k: int
) -> None:
    """Move the commands from sample k - 1 to sample k over one period, one step at a time."""
    period = trajectory.period
    steps = max(1, round(period / sim.model.opt.timestep))
    before, after = targets[k - 1], targets[k]
    speed = (after - before) / period
    for i in range(1, steps + 1):
        f = i / steps
        now = before + f * (after - before)
        sim.command(
            now[:-1],
            cable_speeds=speed[:-1],
            drum_angle=float(now[-1]),
            drum_speed=float(speed[-1]),
            base_position=(1 - f) * trajectory.base_position[k - 1]
            + f * trajectory.base_position[k],
            base_rotation=trajectory.base_rotation[k],
        )
        sim.step(period / steps)


def _log(
    recorder: RunRecorder,
    trajectory: ControllerTrajectory,
    targets: np.ndarray,
    k: int,
    truth: GroundTruth,
) -> None:
    time = float(trajectory.t[k])
    recorder.target(time, k, targets[k])
    message = {"index": k, "planned_joints": trajectory.joints[k].tolist()}
    recorder.write("/scdm/ground_truth", time, message | truth.to_json())


def _report(
    robot: RobotModel,
    trajectory: ControllerTrajectory,
    rows: list[tuple[int, GroundTruth]],
    touches: list[SampleContact],
    fault: str | None,
    cpu: float,
) -> SimulationReport:
    index = np.array([k for k, _ in rows])
    states = [s for _, s in rows]
    angles = np.stack([s.joint_angles for s in states])
    error = np.abs(angles - trajectory.joint_angles[index]).max(axis=(1, 2))
    return SimulationReport(
        t=trajectory.t[index],
        joints=np.stack([s.joints for s in states]),
        planned=trajectory.joints[index],
        joint_angles=angles,
        tensions=np.stack([s.tensions for s in states]),
        slack=np.stack([s.slack for s in states]),
        drum_torque=np.array([s.drum_torque for s in states]),
        clearance=np.array([s.clearance for s in states]),
        nearest=tuple(s.nearest for s in states),
        contacts=tuple(SampleContact(0, c) for c in rows[0][1].contacts) + tuple(touches),
        angle_error=error,
        gravity=np.array(robot.params.gravity, dtype=float),
        buckle_angle=math.radians(robot.params.buckle_deg),
        fault=fault,
        cpu_seconds=cpu,
    )


__all__ = ["SampleContact", "SimulationReport", "follow", "simulate_plan"]
