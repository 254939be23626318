"""Hardware: the cable model, controllers (simulated and serial), the protocol, the emulator.

Owns everything that talks to actuators: cable lengths from joint angles
and back, actuator limits, the controller state machine and its
trajectory, the wire protocol, its line budget, an emulated device and the
recording of runs (MCAP). May import every
stage before it (:mod:`scdm.errors` .. :mod:`scdm.motion`); never
:mod:`scdm.safety` or :mod:`scdm.cli`.
"""

from __future__ import annotations

from scdm.hardware.approach import START_TOLERANCE, ApproachCheck
from scdm.hardware.cables import (
    LimitViolation,
    cable_lengths_to_joint_angles,
    check_actuator_limits,
    check_joint_limits,
    joint_angles_to_cable_lengths,
)
from scdm.hardware.clock import SteppedClock, clock_reading
from scdm.hardware.controller import Controller, ControllerState, ControllerStatus
from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.errors import ApproachRefused, ControllerError, ControllerFault
from scdm.hardware.plans import plan_for_controller, plan_from_current, sample_for_controller
from scdm.hardware.ports import port_problems
from scdm.hardware.protocol import PROTOCOL_VERSION, ProtocolError, crc16_ccitt
from scdm.hardware.recording import Recording, RunRecorder, read_recording
from scdm.hardware.serial import LinkStats, SerialController
from scdm.hardware.sim import SimController, SimulatedActuators
from scdm.hardware.telemetry import Telemetry, TrackingSummary
from scdm.hardware.timing import PeriodStats
from scdm.hardware.trajectory import ControllerTrajectory, trajectory_from_angles
from scdm.hardware.wire import (
    DEFAULT_BAUD,
    DEFAULT_TELEMETRY_EVERY,
    MAX_LINE_USE,
    WireBudget,
    WireFit,
    what_fits,
    wire_budget,
    wire_problems,
    wire_refusal,
)

__all__ = [
    "port_problems",
    "START_TOLERANCE",
    "ApproachCheck",
    "ApproachRefused",
    "Controller",
    "DEFAULT_BAUD",
    "DEFAULT_TELEMETRY_EVERY",
    "MAX_LINE_USE",
    "ControllerError",
    "ControllerFault",
    "ControllerState",
    "ControllerStatus",
    "ControllerTrajectory",
    "DeviceEmulator",
    "LimitViolation",
    "LinkStats",
    "PROTOCOL_VERSION",
    "PeriodStats",
    "ProtocolError",
    "Recording",
    "RunRecorder",
    "SerialController",
    "SimController",
    "SimulatedActuators",
    "SteppedClock",
    "clock_reading",
    "Telemetry",
    "TrackingSummary",
    "WireBudget",
    "WireFit",
    "cable_lengths_to_joint_angles",
    "check_actuator_limits",
    "check_joint_limits",
    "crc16_ccitt",
    "joint_angles_to_cable_lengths",
    "plan_for_controller",
    "plan_from_current",
    "read_recording",
    "sample_for_controller",
    "trajectory_from_angles",
    "what_fits",
    "wire_budget",
    "wire_problems",
    "wire_refusal",
]
