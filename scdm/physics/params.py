"""The physics a scene asks for: its ``physics`` section (:mod:`scdm.scene.physics`)."""

from __future__ import annotations

from scdm.scene.physics import CABLE_MODES, CableMode, PhysicsParams, parse_physics
from scdm.scene.scene_file import Scene


def scene_physics(scene: Scene) -> PhysicsParams:
    """The physics of ``scene``: its ``physics`` section (checked when it loaded), or the
    defaults of :class:`~scdm.scene.physics.PhysicsParams`."""
    return parse_physics(scene.extra.get("physics"))


__all__ = ["CABLE_MODES", "CableMode", "PhysicsParams", "parse_physics", "scene_physics"]
