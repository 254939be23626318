"""What a controller raises: a refused request, a run refused before it moved, a failed link."""

from __future__ import annotations

from scdm.errors import ScdmError


class ControllerError(ScdmError):
    """A request the controller refuses (bad trajectory, wrong state, incompatible device)."""


class ApproachRefused(ControllerError):
    """A run refused before anything moved: the robot is beyond the start tolerance of the
    plan's first sample, or the approach there fails the controller's approach check."""


class ControllerFault(ScdmError):
    """Raised inside a controller when the hardware or link fails; becomes the fault state."""


__all__ = ["ApproachRefused", "ControllerError", "ControllerFault"]
