"""A MuJoCo model of a scene's robot: links, universal joints, cables through their holes, drum.

One body per link, a capsule of the link's diameter from joint i to joint i + 1;
two hinges at each joint in the order of the project's kinematics, Rot(Z,
alpha) then Rot(Y, beta) (Eq. 1: MuJoCo composes a body's joints in the order
they are listed), limited to the joint limit. At every joint a cable leaves the
hole ``h_before`` ahead of the joint centre on the body before it and enters the
hole ``h_after`` past it on the body after it (:mod:`scdm.model.cables`); the
3N spatial tendons run through these sites, tail first. A tendon's length is
therefore the cable model's length plus the straight runs inside the links,
``s (L - h1 - h2)`` for a cable of segment s.

The drum is a hinge about its axis at its centre, held by a position servo;
the tail's base frame rides on it. A feeder's base frame is a mocap body the
simulation moves along the plan's tail frames. Obstacles are static geoms
(spheres, capsules, boxes; meshes as MuJoCo's convex hull of them, which
covers the mesh and may act early on a concave one).

MuJoCo works in SI units here: metres, kilograms, seconds. :data:`MM` converts.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
import scipy.spatial

from scdm.errors import InputError, Problem
from scdm.physics._mujoco import mujoco
from scdm.physics.params import PhysicsParams
from scdm.scene.cable_geometry import CABLES_PER_SEGMENT
from scdm.scene.obstacles import Box, Capsule, MeshObstacle, Obstacle, Sphere
from scdm.scene.robot import DrumBase, Robot
from scdm.scene.scene_file import Scene

MM = 1e-3
"""Metres per millimetre: scene lengths times MM are MuJoCo's."""
PRETENSION_BAND = 0.1
"""How far short of its commanded length (mm) an inextensible cable's pretension fades out."""
LINK_GROUP = 1
OBSTACLE_GROUP = 2
# Links collide with obstacles only (contype & conaffinity): never with each other, whose
# capsules overlap at every joint by construction, nor with the drum they are wound on.
_LINK_CONTACT = {"contype": "1", "conaffinity": "0"}
_OBSTACLE_CONTACT = {"contype": "0", "conaffinity": "1"}


@dataclasses.dataclass(frozen=True)
class RobotModel:
    """A compiled MuJoCo model of a scene's robot and the indices the simulation reads.

    Attributes:
        model: the compiled ``mujoco.MjModel``.
        xml: the MJCF it was compiled from (open it in MuJoCo's viewer).
        n_links: N.
        link_bodies: (N,) body id of each link; link i's origin is joint i.
        alpha_qpos, beta_qpos: (N,) qpos address of each joint's hinges.
        alpha_dof, beta_dof: (N,) dof address of each joint's hinges.
        head_site: site id of the head joint J_{N+1}.
        link_geoms: (N,) geom id of each link's capsule.
        obstacle_geoms: (M,) geom ids of the obstacles' geoms.
        obstacle_of_geom: obstacle index of every geom id (-1 for the robot's own).
        obstacle_names: names of the scene's obstacles.
        straight_runs: (3N,) straight run inside the links of each cable (mm):
            tendon length = cable model length + straight run.
        drum_qpos: qpos address of the drum hinge, or -1 for a feeder.
        drum_dof: dof address of the drum hinge, or -1.
        drum_actuator: actuator id of the drum servo, or -1.
        cable_actuators: (3N,) actuator id of each cable's drive.
        base_mocap: mocap index of a feeder's base frame, or -1.
        base_offset: (3,) tail position at drum angle 0 (mm), the feeder's base.
        base_rotation: (3, 3) tail frame at drum angle 0.
        joint_limit: the hinges' limit (rad).
        limit_time_constant: time constant of the cables' length limits (s).
        params: the physics the model was built with.
    """

    model: Any  # mujoco.MjModel
    xml: str
    n_links: int
    link_bodies: np.ndarray
    alpha_qpos: np.ndarray
    beta_qpos: np.ndarray
    alpha_dof: np.ndarray
    beta_dof: np.ndarray
    head_site: int
    link_geoms: np.ndarray
    obstacle_geoms: np.ndarray
    obstacle_of_geom: np.ndarray
    obstacle_names: tuple[str, ...]
    straight_runs: np.ndarray
    drum_qpos: int
    drum_dof: int
    drum_actuator: int
    cable_actuators: np.ndarray
    base_mocap: int
    base_offset: np.ndarray
    base_rotation: np.ndarray
    joint_limit: float
    limit_time_constant: float
    params: PhysicsParams

    @property
    def has_drum(self) -> bool:
        return self.drum_qpos >= 0


def build_model(scene: Scene, params: PhysicsParams) -> RobotModel:
    """Compile the MuJoCo model of ``scene``'s robot and obstacles with ``params``."""
    xml = model_xml(scene, params)
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:  # MuJoCo's compiler: say so, never a traceback
        raise InputError(Problem("physics", f"MuJoCo cannot build this robot: {exc}")) from exc
    return _indexed(model, xml, scene, params)


def model_xml(scene: Scene, params: PhysicsParams) -> str:
    """The MJCF document of ``scene``'s robot and obstacles (SI units)."""
    robot = scene.robot
    root = ET.Element("mujoco", model=_name(scene.name))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    gravity = " ".join(_f(g * MM) for g in params.gravity)
    ET.SubElement(
        root,
        "option",
        timestep=_f(params.timestep),
        gravity=gravity,
        integrator="implicitfast",
        cone="elliptic",
    )
    asset = ET.SubElement(root, "asset")
    world = ET.SubElement(root, "worldbody")
    _add_obstacles(world, asset, scene.obstacles)
    parent = _add_base(world, robot, scene, params)
    sites = _add_links(parent, robot, params)
    _add_cables(root, robot, params, sites)
    if isinstance(robot.base, DrumBase):
        actuator = root.find("actuator")
        assert actuator is not None
        ET.SubElement(
            actuator,
            "general",
            name="drum",
            joint="drum",
            gainprm=_f(params.drum_stiffness),
            biastype="affine",
            biasprm=f"0 {_f(-params.drum_stiffness)} {_f(-params.drum_damping)}",
        )
    return ET.tostring(root, encoding="unicode")


def limit_time_constant(params: PhysicsParams) -> float:
    """Time constant (s) of an inextensible cable's length limit: MuJoCo's stiffest, 2 steps."""
    return 2.0 * params.timestep


def base_pose(robot: Robot, path_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tail position (mm) and frame T_1 at head length 0 (the drum at angle 0)."""
    base_points = robot.base_points(np.asarray(path_start, dtype=float))
    return base_points[0], robot.initial_tail_frame(base_points)


def _add_base(world: ET.Element, robot: Robot, scene: Scene, params: PhysicsParams) -> ET.Element:
    position, rotation = base_pose(robot, scene.path[0])
    quat = _quat(rotation)
    drum = robot.base
    if not isinstance(drum, DrumBase):
        return ET.SubElement(world, "body", name="base", mocap="true", pos=_v(position), quat=quat)
    body = ET.SubElement(world, "body", name="drum", pos=_v(drum.center))
    # A disc of the drum's radius about its axis: I = m r^2 / 2 on the axis, m r^2 / 4 across.
    r = drum.radius * MM
    ET.SubElement(
        body,
        "inertial",
        pos="0 0 0",
        mass=_f(params.drum_mass),
        diaginertia=_plain(np.array([0.25, 0.25, 0.5]) * params.drum_mass * r * r),
        quat=_quat(_frame_with_z(drum.axis)),
    )
    ET.SubElement(body, "joint", name="drum", type="hinge", axis=_plain(drum.axis))
    return ET.SubElement(body, "body", name="base", pos=_v(position - drum.center), quat=quat)


def _add_links(base: ET.Element, robot: Robot, params: PhysicsParams) -> dict:
    """The chain of link bodies; returns the cable sites' names by (joint, side, phi)."""
    n, length = robot.n_links, robot.link_length * MM
    geometry = robot.cable_geometry()
    phi = geometry.hole_angles(n)
    radius = robot.link_diameter * MM / 2.0
    limit = _f(robot.joint_limit)
    sites: dict[tuple[int, str, float], str] = {}
    parent, bodies = base, []
    for i in range(n):
        pos = "0 0 0" if i == 0 else f"{_f(length)} 0 0"
        body = ET.SubElement(parent, "body", name=f"link{i}", pos=pos)
        for name, axis in ((f"alpha{i}", "0 0 1"), (f"beta{i}", "0 1 0")):
            ET.SubElement(
                body,
                "joint",
                name=name,
                type="hinge",
                axis=axis,
                range=f"-{limit} {limit}",
                damping=_f(params.joint_damping),
                armature=_f(params.joint_armature),
            )
        ET.SubElement(
            body,
            "geom",
            name=f"link{i}",
            type="capsule",
            fromto=f"0 0 0 {_f(length)} 0 0",
            size=_f(radius),
            mass=_f(params.link_mass),
            group=str(LINK_GROUP),
            rgba="0.85 0.55 0.2 1",
            attrib=_LINK_CONTACT,
        )
        bodies.append(body)
        parent = body
    ET.SubElement(parent, "site", name="head", pos=f"{_f(length)} 0 0", size=_f(radius / 4))
    h1, h2, r = geometry.h_before * MM, geometry.h_after * MM, geometry.radius * MM
    for s in range(n):
        for k in range(CABLES_PER_SEGMENT):
            angle = float(phi[s, k])
            y, z = r * math.cos(angle), r * math.sin(angle)
            for j in range(s + 1):
                # Leaving joint j: the hole h1 before its centre, on the body before it.
                before, x_a = (base, -h1) if j == 0 else (bodies[j - 1], length - h1)
                _site(sites, before, (j, "a", angle), f"{x_a} {y} {z}")
                _site(sites, bodies[j], (j, "b", angle), f"{h2} {y} {z}")
    return sites


def _site(sites: dict, body: ET.Element, key: tuple[int, str, float], pos: str) -> None:
    if key in sites:
        return
    name = f"hole_{key[0]}{key[1]}_{len(sites)}"
    sites[key] = name
    x, y, z = (float(v) for v in pos.split())
    ET.SubElement(body, "site", name=name, pos=f"{_f(x)} {_f(y)} {_f(z)}", size="0.002")


def _add_cables(root: ET.Element, robot: Robot, params: PhysicsParams, sites: dict) -> None:
    n = robot.n_links
    geometry = robot.cable_geometry()
    phi = geometry.hole_angles(n)
    tendons = ET.SubElement(root, "tendon")
    actuators = ET.SubElement(root, "actuator")
    for s in range(n):
        for k in range(CABLES_PER_SEGMENT):
            c = CABLES_PER_SEGMENT * s + k
            angle = float(phi[s, k])
            tendon = ET.SubElement(
                tendons,
                "spatial",
                name=f"cable{c}",
                width="0.001",
                rgba="0.2 0.4 0.9 1",
                # A stiff one-sided limit (the inextensible cable's commanded length; the
                # range is set every step); 2 ms is MuJoCo's shortest time constant at 1 ms.
                limited="true" if params.cables == "inextensible" else "false",
                range="0 100",
                solreflimit=f"{_f(limit_time_constant(params))} 1",
                solimplimit="0.99 0.999 0.0001",
            )
            for j in range(s + 1):
                ET.SubElement(tendon, "site", site=sites[(j, "a", angle)])
                ET.SubElement(tendon, "site", site=sites[(j, "b", angle)])
            # A cable of segment s is s L + h1 + h2 long on a straight chain.
            length = (s * robot.link_length + geometry.h_before + geometry.h_after) * MM
            _add_drive(actuators, c, params, stiffness=params.cable_ea / length)


def _add_drive(
    actuators: ET.Element, cable: int, params: PhysicsParams, *, stiffness: float
) -> None:
    """The cable's drive on its tendon: force = gain ctrl + b0 + b1 length + b2 speed.

    Negative force pulls (shortens the tendon); ctrl is the commanded tendon length.
    Inextensible: the pretension, fading to nothing over :data:`PRETENSION_BAND` short of the
    commanded length (a slack cable pulls nothing, whatever its drive holds); the length
    limit carries the rest. Elastic: k (ctrl - length) - c speed minus the pretension,
    clamped to pull only.
    """
    if params.cables == "inextensible":
        k = params.pretension / (PRETENSION_BAND * MM)
        gain, bias = _f(k), f"{_f(-params.pretension)} {_f(-k)} 0"
        force = params.pretension
    else:
        k, c = stiffness, params.cable_damping
        gain, bias = _f(k), f"{_f(-params.pretension)} {_f(-k)} {_f(-c)}"
        force = params.tension_cap
    attrs = {
        "name": f"cable{cable}",
        "tendon": f"cable{cable}",
        "gainprm": gain,
        "biastype": "affine",
        "biasprm": bias,
    }
    attrs["forcerange"] = f"{_f(-force)} 0"
    ET.SubElement(actuators, "general", attrs)


def _add_obstacles(world: ET.Element, asset: ET.Element, obstacles: tuple[Obstacle, ...]) -> None:
    for index, obstacle in enumerate(obstacles):
        attrs = {"name": f"obstacle{index}", "group": str(OBSTACLE_GROUP), **_OBSTACLE_CONTACT}
        attrs["rgba"] = "0.5 0.5 0.55 1"
        if isinstance(obstacle, Sphere):
            attrs |= {
                "type": "sphere",
                "pos": _v(obstacle.center),
                "size": _f(obstacle.radius * MM),
            }
        elif isinstance(obstacle, Capsule) and np.linalg.norm(obstacle.b - obstacle.a) < 1e-6:
            # A capsule of one point is a ball (MuJoCo refuses a capsule that short).
            attrs |= {"type": "sphere", "pos": _v(obstacle.a), "size": _f(obstacle.radius * MM)}
        elif isinstance(obstacle, Capsule):
            fromto = np.concatenate([obstacle.a, obstacle.b])
            attrs |= {"type": "capsule", "fromto": _v(fromto), "size": _f(obstacle.radius * MM)}
        elif isinstance(obstacle, Box):
            attrs |= {
                "type": "box",
                "pos": _v(obstacle.center),
                "size": _v(np.asarray(obstacle.size) / 2.0),
                "quat": _quat(obstacle.rotation),
            }
        elif isinstance(obstacle, MeshObstacle):
            hull = _collision_hull(obstacle, index)  # MuJoCo takes the hull of the vertices
            ET.SubElement(asset, "mesh", name=f"mesh{index}", vertex=_v(hull))
            attrs |= {"type": "mesh", "mesh": f"mesh{index}"}
        ET.SubElement(world, "geom", attrs)


def _collision_hull(obstacle: MeshObstacle, index: int) -> np.ndarray:
    """The vertices of the convex hull MuJoCo collides with (mm), checked to have a volume."""
    vertices = np.asarray(obstacle.mesh.vertices, dtype=float)
    flat = Problem(
        f"obstacles[{index}] ({obstacle.name})",
        "a flat mesh: MuJoCo collides with a mesh's convex hull, and this one has no volume "
        "(give it a thickness)",
    )
    try:
        hull = scipy.spatial.ConvexHull(vertices)
    except (scipy.spatial.QhullError, ValueError) as exc:  # coplanar, or too few vertices
        raise InputError(flat) from exc
    if not hull.volume > 1e-9 * max(float(np.ptp(vertices, axis=0).max()), 1.0) ** 3:
        raise InputError(flat)
    return vertices[hull.vertices]


def _indexed(model: Any, xml: str, scene: Scene, params: PhysicsParams) -> RobotModel:
    robot, n = scene.robot, scene.robot.n_links
    geometry = robot.cable_geometry()
    jid = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
    alpha = np.array([jid(f"alpha{i}") for i in range(n)])
    beta = np.array([jid(f"beta{i}") for i in range(n)])
    obstacle_geoms = np.array(
        [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{i}")
            for i in range(len(scene.obstacles))
        ],
        dtype=int,
    )
    obstacle_of_geom = np.full(model.ngeom, -1)
    obstacle_of_geom[obstacle_geoms] = np.arange(len(obstacle_geoms))
    segments = np.repeat(np.arange(n), CABLES_PER_SEGMENT)
    drum = jid("drum") if isinstance(robot.base, DrumBase) else -1
    base_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
    position, rotation = base_pose(robot, scene.path[0])
    aid = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)  # noqa: E731
    return RobotModel(
        model=model,
        xml=xml,
        n_links=n,
        link_bodies=np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"link{i}") for i in range(n)]
        ),
        alpha_qpos=model.jnt_qposadr[alpha].copy(),
        beta_qpos=model.jnt_qposadr[beta].copy(),
        alpha_dof=model.jnt_dofadr[alpha].copy(),
        beta_dof=model.jnt_dofadr[beta].copy(),
        head_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "head"),
        link_geoms=np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"link{i}") for i in range(n)]
        ),
        obstacle_geoms=obstacle_geoms,
        obstacle_of_geom=obstacle_of_geom,
        obstacle_names=tuple(o.name for o in scene.obstacles),
        straight_runs=segments * (robot.link_length - geometry.h_before - geometry.h_after),
        drum_qpos=int(model.jnt_qposadr[drum]) if drum >= 0 else -1,
        drum_dof=int(model.jnt_dofadr[drum]) if drum >= 0 else -1,
        drum_actuator=aid("drum") if drum >= 0 else -1,
        cable_actuators=np.array([aid(f"cable{c}") for c in range(CABLES_PER_SEGMENT * n)]),
        base_mocap=int(model.body_mocapid[base_body]),
        base_offset=position,
        base_rotation=rotation,
        joint_limit=robot.joint_limit,
        limit_time_constant=limit_time_constant(params),
        params=params,
    )


def _frame_with_z(axis: np.ndarray) -> np.ndarray:
    z = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _quat(rotation: np.ndarray) -> str:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=float).ravel())
    return " ".join(_f(q) for q in quat)


def _plain(values: np.ndarray) -> str:
    return " ".join(_f(v) for v in np.asarray(values, dtype=float).ravel())


def _v(values: np.ndarray) -> str:
    """Millimetre coordinates as metres."""
    return " ".join(_f(v * MM) for v in np.asarray(values, dtype=float).ravel())


def _f(value: float) -> str:
    return repr(float(value))


def _name(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in name)[:60] or "scene"


__all__ = ["MM", "RobotModel", "base_pose", "build_model", "model_xml"]
