"""Stepping the physical robot: cable and drum commands in, the body's ground truth out.

:class:`RobotSimulation` owns one ``mujoco.MjData`` of a :class:`RobotModel`.
Commands are what the drives hold: the 3N cable lengths of the cable model
(mm), the drum angle (rad) and, for a feeder, the base frame. Each step checks
MuJoCo's warning counters, because MuJoCo silently resets the state when it
diverges: a divergence is a :class:`PhysicsFault`, never a reset. Positions
are read after ``mj_forward``, so they are the state's own (right after
``mj_step`` the derived positions are one step behind ``qpos``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

import numpy as np

from scdm.physics._mujoco import mujoco
from scdm.physics.model import MM, PRETENSION_BAND, RobotModel

SLACK_TOLERANCE = PRETENSION_BAND
"""A cable shorter than commanded by more than this (mm) is slack: it pulls nothing (its
pretension has faded out over this band)."""
CLEARANCE_REACH = 1000.0
"""Clearances are measured up to this distance (mm); farther obstacles report it."""
_DIVERGENCE = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
)


class PhysicsFault(RuntimeError):
    """The simulation cannot go on: it diverged, or a joint overran its limit."""


@dataclasses.dataclass(frozen=True)
class Contact:
    """A link touching an obstacle.

    Attributes:
        link: the link's index (tail first).
        obstacle: the obstacle's name.
        depth: how far the link is inside the obstacle (mm, >= 0).
        force: the normal contact force (N).
        position: (3,) the contact point (mm).
    """

    link: int
    obstacle: str
    depth: float
    force: float
    position: np.ndarray


@dataclasses.dataclass(frozen=True)
class GroundTruth:
    """The physical robot at one instant, as no encoder sees it.

    Attributes:
        time: simulated time (s).
        joint_angles: (N, 2) true joint angles (alpha, beta), radians.
        joints: (N + 1, 3) true joint points (mm), tail first.
        drum_angle: true drum angle (rad; 0 for a feeder).
        drum_torque: the drum servo's torque (N m; 0 for a feeder).
        cable_lengths: (3N,) true cable lengths of the cable model (mm).
        commanded: (3N,) the lengths the drives hold (mm).
        tensions: (3N,) cable tensions (N).
        contacts: links touching obstacles.
        clearance: the body's least distance to any obstacle (mm), up to
            :data:`CLEARANCE_REACH`; negative inside one.
        nearest: the obstacle at that distance ("" when none is in reach).
    """

    time: float
    joint_angles: np.ndarray
    joints: np.ndarray
    drum_angle: float
    drum_torque: float
    cable_lengths: np.ndarray
    commanded: np.ndarray
    tensions: np.ndarray
    contacts: tuple[Contact, ...]
    clearance: float
    nearest: str

    @property
    def slack(self) -> np.ndarray:
        """(3N,) True where a cable is shorter than commanded: it does not pull."""
        return self.cable_lengths < self.commanded - SLACK_TOLERANCE

    def to_json(self) -> dict[str, Any]:
        """Plain JSON values (a recording's ``/scdm/ground_truth`` message)."""
        return {
            "joints": self.joints.tolist(),
            "joint_angles": self.joint_angles.tolist(),
            "tensions": self.tensions.tolist(),
            "slack": self.slack.tolist(),
            "drum_angle": self.drum_angle,
            "drum_torque": self.drum_torque,
            "clearance": self.clearance,
            "nearest": self.nearest,
            "contacts": [
                {
                    "link": c.link,
                    "obstacle": c.obstacle,
                    "depth_mm": c.depth,
                    "force_n": c.force,
                    "position_mm": c.position.tolist(),
                }
                for c in self.contacts
            ],
        }


class RobotSimulation:
    """One physical robot: set a pose, command the drives, step, read the truth.

    Args:
        robot: the compiled model (:func:`~scdm.physics.build_model`).
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        # Its own copy: the commands write the model's tendon limits, which no other
        # simulation of the same robot may share.
        self.model = copy.copy(robot.model)
        self.data = mujoco.MjData(self.model)
        # The contacts of the first step since the last look in which a link met an obstacle
        # (None: none did): a touch between two reads of the state is not lost.
        self.touch: tuple[Contact, ...] | None = None
        self._commanded = np.zeros(3 * robot.n_links)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def set_pose(
        self,
        joint_angles: np.ndarray,
        *,
        drum_angle: float = 0.0,
        base_position: np.ndarray | None = None,
        base_rotation: np.ndarray | None = None,
    ) -> None:
        """Put the robot at rest in a pose, its cables commanded to that pose's lengths."""
        mujoco.mj_resetData(self.model, self.data)
        angles = np.asarray(joint_angles, dtype=float)
        self.data.qpos[self.robot.alpha_qpos] = angles[:, 0]
        self.data.qpos[self.robot.beta_qpos] = angles[:, 1]
        if self.robot.has_drum:
            self.data.qpos[self.robot.drum_qpos] = drum_angle
        self._set_base(base_position, base_rotation)
        mujoco.mj_forward(self.model, self.data)
        self.command(self.cable_lengths(), drum_angle=drum_angle)
        mujoco.mj_forward(self.model, self.data)

    def command(
        self,
        cable_lengths: np.ndarray,
        *,
        drum_angle: float,
        cable_speeds: np.ndarray | None = None,
        drum_speed: float = 0.0,
        base_position: np.ndarray | None = None,
        base_rotation: np.ndarray | None = None,
    ) -> None:
        """What the drives hold from now on: cable lengths (3N,) mm and speeds (mm/s), the drum
        angle (rad) and speed (rad/s), a feeder's base frame."""
        lengths = np.asarray(cable_lengths, dtype=float)
        self._commanded = lengths.copy()
        tendon = (lengths + self.robot.straight_runs) * MM
        self.data.ctrl[self.robot.cable_actuators] = tendon
        if self.robot.params.cables == "inextensible":
            # MuJoCo's soft limit trails a moving limit by about damping / stiffness x speed,
            # 2 time constants (solreflimit, critically damped): the limit is set that far
            # ahead, so that the cable's length, not its limit, follows the command.
            lead = 2.0 * self.robot.limit_time_constant
            speeds = 0.0 if cable_speeds is None else np.asarray(cable_speeds, dtype=float)
            self.model.tendon_range[:, 1] = tendon + lead * speeds * MM
        if self.robot.has_drum:
            # Fed forward by the speed: the servo's damping then adds no lag.
            p = self.robot.params
            self.data.ctrl[self.robot.drum_actuator] = (
                drum_angle + p.drum_damping / p.drum_stiffness * drum_speed
            )
        self._set_base(base_position, base_rotation)

    def step(self, duration: float) -> None:
        """Advance ``duration`` s (a whole number of timesteps, at least one).

        Raises:
            PhysicsFault: the simulation diverged.
        """
        dt = self.model.opt.timestep
        steps = max(1, round(duration / dt))
        start = self.time
        for i in range(steps):
            mujoco.mj_step(self.model, self.data)
            self._check_divergence(start + (i + 1) * dt)
            # Links collide with obstacles only, and with no margin: any contact is a touch.
            if self.touch is None and self.data.ncon > 0:
                self.touch = self.contacts()

    def take_touch(self) -> tuple[Contact, ...]:
        """The contacts of the first step that had any since the last call (and forget them)."""
        touch, self.touch = self.touch, None
        return () if touch is None else touch

    def check_joint_limits(self) -> None:
        """Raise :class:`PhysicsFault` when a hinge is past the limit by more than allowed."""
        angles = self.joint_angles()
        over = np.abs(angles) - self.robot.joint_limit
        allowed = math.radians(self.robot.params.joint_overrun_deg)
        if np.max(over) > allowed:
            joint, which = np.unravel_index(int(np.argmax(over)), over.shape)
            name = ("alpha", "beta")[int(which)]
            raise PhysicsFault(
                f"joint {int(joint)} {name} overran its limit by "
                f"{math.degrees(float(over[joint, which])):.2f} deg at t={self.time:.3f} s "
                f"(allowed {self.robot.params.joint_overrun_deg:g} deg): the cables pull harder "
                "than the joint's stop holds"
            )

    # -- reading -----------------------------------------------------------------------------

    def joint_angles(self) -> np.ndarray:
        """(N, 2) true joint angles (rad)."""
        q = self.data.qpos
        return np.column_stack([q[self.robot.alpha_qpos], q[self.robot.beta_qpos]])

    def joints(self) -> np.ndarray:
        """(N + 1, 3) true joint points (mm) of the state as it is (right after ``mj_step``
        MuJoCo's positions are a step behind ``qpos``: the kinematics run first)."""
        mujoco.mj_kinematics(self.model, self.data)
        return self._points()

    def _points(self) -> np.ndarray:
        """The joint points MuJoCo's last kinematics left (mm)."""
        points = np.vstack(
            [self.data.xpos[self.robot.link_bodies], self.data.site_xpos[self.robot.head_site]]
        )
        return points / MM

    def cable_lengths(self) -> np.ndarray:
        """(3N,) true cable lengths of the cable model (mm): tendons less their straight runs."""
        return self.data.ten_length / MM - self.robot.straight_runs

    def tensions(self) -> np.ndarray:
        """(3N,) cable tensions (N): the pull of the drive plus the length limit's force."""
        drive = -self.data.actuator_force[self.robot.cable_actuators]
        if self.robot.params.cables != "inextensible":
            return drive
        d = self.data
        limit = np.zeros(self.model.ntendon)
        rows = np.flatnonzero(d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)
        np.add.at(limit, d.efc_id[rows], d.efc_force[rows])
        return drive + limit

    def state(self) -> GroundTruth:
        """The robot's ground truth now."""
        mujoco.mj_forward(self.model, self.data)
        clearance, nearest = self.clearance()
        drum = self.robot.has_drum
        return GroundTruth(
            time=self.time,
            joint_angles=self.joint_angles(),
            joints=self._points(),  # mj_forward ran the kinematics
            drum_angle=float(self.data.qpos[self.robot.drum_qpos]) if drum else 0.0,
            drum_torque=float(self.data.actuator_force[self.robot.drum_actuator]) if drum else 0.0,
            cable_lengths=self.cable_lengths(),
            commanded=self._commanded.copy(),
            tensions=self.tensions(),
            contacts=self.contacts(),
            clearance=clearance,
            nearest=nearest,
        )

    def contacts(self) -> tuple[Contact, ...]:
        """Every link-obstacle contact of the state (MuJoCo's contact list)."""
        d, m, r = self.data, self.model, self.robot
        found = []
        force = np.zeros(6)
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            obstacle = max(r.obstacle_of_geom[g1], r.obstacle_of_geom[g2])
            link_geom = g2 if r.obstacle_of_geom[g1] >= 0 else g1
            links = np.flatnonzero(r.link_geoms == link_geom)
            if obstacle < 0 or not len(links) or con.dist > 0:
                continue
            mujoco.mj_contactForce(m, d, i, force)
            found.append(
                Contact(
                    link=int(links[0]),
                    obstacle=r.obstacle_names[obstacle],
                    depth=float(-con.dist / MM),
                    force=float(abs(force[0])),
                    position=np.array(con.pos) / MM,
                )
            )
        return tuple(found)

    def clearance(self) -> tuple[float, str]:
        """Least link-obstacle distance (mm, MuJoCo's ``mj_geomDistance``) and its obstacle.

        Contact margins make MuJoCo's contacts act early, so clearance is measured, not
        read off the contact list. Pairs go nearest bounding spheres first and stop once
        no sphere can be nearer than the best distance found.
        """
        r, d, m = self.robot, self.data, self.model
        if not len(r.obstacle_geoms):
            return CLEARANCE_REACH, ""
        links, obstacles = r.link_geoms, r.obstacle_geoms
        gap = (
            np.linalg.norm(d.geom_xpos[links][:, None] - d.geom_xpos[obstacles][None], axis=-1)
            - m.geom_rbound[links][:, None]
            - m.geom_rbound[obstacles][None]
        )
        order = np.argsort(gap, axis=None)
        best, nearest = CLEARANCE_REACH * MM, ""
        fromto = np.zeros(6)
        for flat in order:
            if gap.flat[flat] >= best:
                break
            i, j = np.unravel_index(int(flat), gap.shape)
            dist = mujoco.mj_geomDistance(m, d, int(links[i]), int(obstacles[j]), best, fromto)
            if dist < best:
                best, nearest = dist, r.obstacle_names[int(j)]
        return float(best / MM), nearest

    # -- internals ---------------------------------------------------------------------------

    def _set_base(self, position: np.ndarray | None, rotation: np.ndarray | None) -> None:
        if self.robot.base_mocap < 0 or position is None:
            return
        self.data.mocap_pos[self.robot.base_mocap] = np.asarray(position, dtype=float) * MM
        if rotation is not None:
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=float).ravel())
            self.data.mocap_quat[self.robot.base_mocap] = quat

    def _check_divergence(self, when: float) -> None:
        # MuJoCo resets the state and then counts the warning, so a count above zero is a
        # divergence since the last look; the counts are cleared to see the next one.
        found = [w for w in _DIVERGENCE if self.data.warning[w].number > 0]
        if not found:
            return
        for w in found:
            self.data.warning[w].number = 0
        raise PhysicsFault(
            f"the physics diverged at t={when:.3f} s (MuJoCo reset its state): a step too "
            "long for the cables' stiffness, or forces out of bounds"
        )


__all__ = ["CLEARANCE_REACH", "Contact", "GroundTruth", "PhysicsFault", "RobotSimulation"]
