"""The selected control point's highlight: a white wire shell around it, whatever its colour.

A control point's colour says its status (fine, near or over a limit,
colliding); the selected one is drawn larger, and white only when it is
fine. So that the selection shows on a point of any status, a wire sphere
(:data:`NODE`) is drawn around the selected point: it is always there while
a point is selected, and sits on the point the next drag moves.
"""

from __future__ import annotations

import numpy as np
import viser

from scdm import Scene

from .._units import MM
from .scene import SELECTED_COLOR

NODE = "/path/selected"
"""The highlight's scene node."""
POINT_SIZE = 0.55
"""A control point's radius in link diameters (as the scene view draws them)."""
SHELL_SIZE = 2.2
"""The highlight's radius in control point radii (the selected point is drawn 1.5 times larger)."""


class SelectionMarker:
    """The highlight around the selected control point.

    Args:
        server: the viser server whose (shared) scene is drawn into.
    """

    def __init__(self, server: viser.ViserServer) -> None:
        self.api = server.scene
        self.handle: viser.IcosphereHandle | None = None
        self._radius = 0.0

    def show(self, scene: Scene, path: np.ndarray, selected: int) -> None:
        """Put the highlight on control point ``selected`` of ``path`` (mm); hide it for none."""
        if not 1 <= selected < len(path):
            if self.handle is not None:
                self.handle.visible = False
            return
        radius = scene.robot.link_diameter * MM * POINT_SIZE * SHELL_SIZE
        if self.handle is None or radius != self._radius:
            if self.handle is not None:
                self.handle.remove()
            self.handle = self.api.add_icosphere(
                NODE,
                radius=radius,
                color=SELECTED_COLOR,
                subdivisions=1,
                wireframe=True,
                cast_shadow=False,
                receive_shadow=False,
            )
            self._radius = radius
        self.handle.position = tuple(np.asarray(path[selected], dtype=float) * MM)
        self.handle.visible = True


__all__ = ["NODE", "SelectionMarker"]
