"""What an operator asks of the online follower each period: a target, a speed or a stop."""

from __future__ import annotations

import dataclasses
from typing import Literal

FollowerState = Literal["moving", "at_target", "at_end", "stopped"]
"""What a sample is: moving, or at rest on a held target, at a path end, or after a stop."""


@dataclasses.dataclass(frozen=True)
class Target:
    """Go to head length ``head_length`` (mm) and stay there; clipped to the path."""

    head_length: float


@dataclasses.dataclass(frozen=True)
class Speed:
    """Slide at ``fraction`` of the maximum head speed (-1 .. 1; negative coils back)."""

    fraction: float


@dataclasses.dataclass(frozen=True)
class Stop:
    """Brake to rest as fast as the limits allow, wherever that is."""


Command = Target | Speed | Stop


__all__ = ["Command", "FollowerState", "Speed", "Stop", "Target"]
