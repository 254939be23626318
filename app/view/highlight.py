"""Highlight nodes: the control point and the obstacle a problem is about, in 3D.

A problem row or the verdict's "go there" names a control point and maybe an
obstacle; they get a yellow wire cage a little larger than the thing itself
(``/highlight/point``, ``/highlight/obstacle``) so they stand out from the
status colours. The cages are removed when the problem no longer applies
(the path was edited and analysed again, or another scene was opened).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh
import viser

from scdm import Scene
from scdm.scene.obstacles import Box, Sphere

from .._units import MM
from .scene import _obstacle_mesh, quat_from_matrix

HIGHLIGHT_COLOR = (255, 215, 0)
GROW = 1.08
"""How much larger than the obstacle its cage is drawn."""


class Highlight:
    """The highlight cages of one app.

    Args:
        server: the viser server (its shared scene).
    """

    def __init__(self, server: viser.ViserServer) -> None:
        self.api = server.scene
        self.nodes: dict[str, Any] = {}
        self.point: int | None = None
        self.obstacle: int | None = None

    def show(
        self, scene: Scene, path: np.ndarray, *, point: int | None, obstacle: int | None
    ) -> None:
        """Cage control point ``point`` of ``path`` and obstacle ``obstacle`` of ``scene``."""
        self.clear()
        if point is not None and 0 <= point < len(path):
            radius = max(scene.robot.link_diameter * 1.5, 25.0) * MM
            self.nodes["point"] = self.api.add_icosphere(
                "/highlight/point",
                radius=radius,
                color=HIGHLIGHT_COLOR,
                wireframe=True,
                position=tuple(np.asarray(path[point], dtype=float) * MM),
            )
            self.point = point
        if obstacle is not None and 0 <= obstacle < len(scene.obstacles):
            self.nodes["obstacle"] = self._obstacle_node(scene.obstacles[obstacle])
            self.obstacle = obstacle

    def _obstacle_node(self, ob: object) -> Any:
        if isinstance(ob, Sphere):
            return self.api.add_icosphere(
                "/highlight/obstacle",
                radius=float(ob.radius) * GROW * MM,
                color=HIGHLIGHT_COLOR,
                wireframe=True,
                position=tuple(np.asarray(ob.center) * MM),
            )
        if isinstance(ob, Box):
            unit = trimesh.creation.box(extents=np.asarray(ob.size) * GROW)
            return self.api.add_mesh_simple(
                "/highlight/obstacle",
                vertices=np.asarray(unit.vertices) * MM,
                faces=np.asarray(unit.faces),
                color=HIGHLIGHT_COLOR,
                wireframe=True,
                wxyz=tuple(quat_from_matrix(ob.rotation)),
                position=tuple(np.asarray(ob.center) * MM),
            )
        mesh = _obstacle_mesh(ob)
        if mesh is None:
            return None
        center = np.asarray(mesh.vertices).mean(axis=0)
        vertices = center + (np.asarray(mesh.vertices) - center) * GROW
        return self.api.add_mesh_simple(
            "/highlight/obstacle",
            vertices=vertices * MM,
            faces=np.asarray(mesh.faces),
            color=HIGHLIGHT_COLOR,
            wireframe=True,
        )

    def clear(self) -> None:
        """Remove the cages."""
        for node in self.nodes.values():
            if node is not None:
                node.remove()
        self.nodes = {}
        self.point = self.obstacle = None


__all__ = ["HIGHLIGHT_COLOR", "Highlight"]
