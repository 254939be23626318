"""Physics: the robot in MuJoCo, with cables through their holes, gravity and contact.

Data flows one way, as elsewhere: a :class:`~scdm.Scene` and its ``physics``
section (:class:`PhysicsParams`) give a :class:`RobotModel`
(:func:`build_model`); a :class:`RobotSimulation` steps it under cable and drum
commands and reads its :class:`GroundTruth`; :func:`simulate_plan` plays a
plan through it (:class:`SimulationReport`); :class:`PhysicsController` is the
simulated controller with this physics behind its drives. May import every
stage before it; never :mod:`scdm.cli`.
"""

from __future__ import annotations

from scdm.physics.controller import PhysicsController
from scdm.physics.model import MM, RobotModel, build_model, model_xml
from scdm.physics.params import CABLE_MODES, CableMode, PhysicsParams, parse_physics, scene_physics
from scdm.physics.run import SampleContact, SimulationReport, simulate_plan
from scdm.physics.simulation import Contact, GroundTruth, PhysicsFault, RobotSimulation

__all__ = [
    "CABLE_MODES",
    "MM",
    "CableMode",
    "Contact",
    "GroundTruth",
    "PhysicsController",
    "PhysicsFault",
    "PhysicsParams",
    "RobotModel",
    "RobotSimulation",
    "SampleContact",
    "SimulationReport",
    "build_model",
    "model_xml",
    "parse_physics",
    "scene_physics",
    "simulate_plan",
]
