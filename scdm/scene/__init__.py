"""The input stage: the robot, its base, scene files, obstacles and the bundled scenes.

Owns what a scene file says (validated, with every problem located) and
plain data about the robot (its links, base and cable geometry). The
bundled scenes are package data (``scdm/scene/scenes/*.json``), found with
:func:`bundled_scene_path`. May import :mod:`scdm.errors`,
:mod:`scdm.tolerances` and the kinematics primitives of :mod:`scdm.model`
(frames and rotations, which import nothing), nothing later.
"""

from __future__ import annotations

from scdm.scene.bundled import (
    APP_SCENE,
    app_scene_path,
    bundled_scene_names,
    bundled_scene_path,
    demo_scene_path,
)
from scdm.scene.cable_geometry import (
    CableGeometry,
    default_cable_geometry,
    geometry_problems,
    parse_cable_geometry,
    parse_robot_cables,
)
from scdm.scene.headspec import parse_head_spec
from scdm.scene.obstacles import (
    Box,
    Capsule,
    MeshObstacle,
    Obstacle,
    Sphere,
    load_sphere_list,
    obstacle_to_json,
    parse_obstacles,
)
from scdm.scene.robot import Base, DrumBase, DrumCircle, PointsBase, Robot
from scdm.scene.scene_file import Limits, Scene

__all__ = [
    "APP_SCENE",
    "Base",
    "Box",
    "CableGeometry",
    "Capsule",
    "DrumBase",
    "DrumCircle",
    "Limits",
    "MeshObstacle",
    "Obstacle",
    "PointsBase",
    "Robot",
    "Scene",
    "Sphere",
    "app_scene_path",
    "bundled_scene_names",
    "bundled_scene_path",
    "default_cable_geometry",
    "demo_scene_path",
    "geometry_problems",
    "load_sphere_list",
    "obstacle_to_json",
    "parse_cable_geometry",
    "parse_robot_cables",
    "parse_head_spec",
    "parse_obstacles",
]
