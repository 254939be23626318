"""scdm: follow-the-leader motion for snake-like, cable-driven manipulators (R-SCP).

The names most users need. Data flows one way: a :class:`Scene` (file)
gives the robot and the path; :class:`SlidingControlPoints` turns head
sliding lengths into joint points (Algorithm 2, diagnostics in
:class:`SCPSolution`); :func:`plan` times the motion so that every joint
holds its limits (R-SCP) and returns a :class:`Trajectory`; the safety
region (:class:`ControlRegion`) and the checks say whether it is clear of
the obstacles. Everything else is importable from the stage that owns it::

    scdm.scene     robot, scene files, obstacles, bundled scenes
    scdm.model     kinematics, control points, planning angle
    scdm.scp       windows and the SCP solver
    scdm.motion    sequences, limits, time scaling, trajectories
    scdm.safety    distance kernels, the control region, checks
    scdm.hardware  cables, controllers, protocol, device emulator
    scdm.cli       the ``scdm`` command
"""

from __future__ import annotations

from scdm.errors import InputError, Problem, ScdmError, SceneError, SolverError
from scdm.motion import MotionLimits, Trajectory, plan
from scdm.safety import ControlRegion, check_body, check_body_in_region, check_region
from scdm.scene import DrumBase, PointsBase, Robot, Scene, demo_scene_path
from scdm.scp import SCPSolution, SlidingControlPoints

__all__ = [
    "ControlRegion",
    "DrumBase",
    "InputError",
    "MotionLimits",
    "PointsBase",
    "Problem",
    "Robot",
    "SCPSolution",
    "ScdmError",
    "Scene",
    "SceneError",
    "SlidingControlPoints",
    "SolverError",
    "Trajectory",
    "check_body",
    "check_body_in_region",
    "check_region",
    "demo_scene_path",
    "plan",
]
