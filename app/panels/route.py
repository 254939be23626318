"""The *Route* folder: a goal marker, *Route to goal*, *Repair path*, and the candidate.

The goal is a translation gizmo in the scene (shared, like every edit: the
browser in control moves it; a watcher's move snaps back). *Route to goal*
plans control points from path[0] to it for the whole body and *Repair path*
moves the edited path's points as little as possible until it passes every
check (:mod:`scdm.route`). Both run off the GUI thread
(:mod:`scdm_app.compute.routing`) while the editor stays usable; the
candidate is drawn beside the current path with its region, and *Accept*
makes it the path as one undo step, *Discard* drops it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import viser

from .._markup import md_text
from .._units import MM
from ..compute.routing import Candidate, RouteKind
from ..view.tools import translation_gizmo
from .props import assign

CANDIDATE_COLOR = (235, 140, 20)
"""The candidate path and its region (orange: not the path yet)."""
GOAL_GIZMO_PX = 90.0
"""Length of the goal gizmo's arrows on screen (CSS px)."""


class RouteActions(Protocol):
    """What the panel asks of the app (each checks who may, and never raises)."""

    def request_route(self, kind: RouteKind, *, client: Any | None) -> None: ...

    def accept_candidate(self, *, client: Any | None) -> None: ...

    def discard_candidate(self, *, client: Any | None) -> None: ...

    def goal_at_end(self, *, client: Any | None) -> None: ...


class RoutePanel:
    """The folder, the goal gizmo and the candidate's preview nodes.

    Args:
        server: the viser server.
        container: the GUI container the folder goes in (the Path tab).
        actions: the app.
        guarded: wraps a callback so that it never raises.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        container: Any,
        actions: RouteActions,
        guarded: Callable[[Callable[[Any], Any]], Callable[[Any], Any]],
    ) -> None:
        self.server = server
        gui = server.gui
        with container:
            self.folder = gui.add_folder("Route")
        with self.folder:
            self.route_button = gui.add_button(
                "Route to goal",
                icon=viser.Icon.ROUTE,
                hint="Plan control points from path[0] to the goal marker for the whole body",
            )
            self.repair_button = gui.add_button(
                "Repair path",
                icon=viser.Icon.TOOL,
                hint="Move the path's points as little as possible until it passes every check",
            )
            self.goal_button = gui.add_button("Goal to path end", icon=viser.Icon.TARGET)
            self.progress = gui.add_progress_bar(100.0, animated=True, visible=False)
            self.status = gui.add_markdown("Drag the goal marker, then *Route to goal*.")
            self.accept_button = gui.add_button("Accept", icon=viser.Icon.CHECK, disabled=True)
            self.discard_button = gui.add_button("Discard", icon=viser.Icon.X, disabled=True)
        self.route_button.on_click(
            guarded(lambda e: actions.request_route("route", client=e.client))
        )
        self.repair_button.on_click(
            guarded(lambda e: actions.request_route("repair", client=e.client))
        )
        self.goal_button.on_click(guarded(lambda e: actions.goal_at_end(client=e.client)))
        self.accept_button.on_click(guarded(lambda e: actions.accept_candidate(client=e.client)))
        self.discard_button.on_click(guarded(lambda e: actions.discard_candidate(client=e.client)))
        self.goal = translation_gizmo(server, "/route/goal", scale=GOAL_GIZMO_PX, opacity=0.9)
        self._shown: object = None
        self._nodes: list[Any] = []

    def place_goal(self, goal_mm: np.ndarray) -> None:
        self.goal.position = tuple(np.asarray(goal_mm, dtype=float) * MM)

    def show(self, candidate: Candidate | None, *, busy: RouteKind | None) -> None:
        """The panel's state and the preview (call inside ``server.atomic()``)."""
        ready = candidate is not None and candidate.path is not None
        assign(self.progress, visible=busy is not None)
        if busy is not None:
            doing = "Routing to the goal" if busy == "route" else "Repairing the path"
            assign(self.status, content=f"{doing} ... (the editor stays usable)")
        elif candidate is not None:
            verdict = "" if ready else "No candidate: "
            text = f"{verdict}{md_text(candidate.text)} ({candidate.seconds:.1f} s)"
            assign(self.status, content=text)
        assign(self.accept_button, disabled=not ready or busy is not None)
        assign(self.discard_button, disabled=candidate is None)
        key = candidate.ticket if ready and candidate is not None else None
        if key != self._shown:
            self._shown = key
            self._draw(candidate if ready else None)

    def _draw(self, candidate: Candidate | None) -> None:
        for node in self._nodes:
            node.remove()
        self._nodes = []
        if candidate is None or candidate.path is None:
            return
        path = candidate.path * MM
        api = self.server.scene
        self._nodes.append(
            api.add_line_segments(
                "/route/candidate/path",
                points=np.stack([path[:-1], path[1:]], axis=1),
                colors=CANDIDATE_COLOR,
                thickness=3.0,
                thickness_units="screen",
            )
        )
        self._nodes.append(
            api.add_point_cloud(
                "/route/candidate/points",
                points=path,
                colors=CANDIDATE_COLOR,
                point_size=0.02,
                point_shape="circle",
                precision="float32",
            )
        )
        if candidate.region is not None:
            vertices, faces = candidate.region
            self._nodes.append(
                api.add_mesh_simple(
                    "/route/candidate/region",
                    vertices=vertices * MM,
                    faces=faces,
                    color=CANDIDATE_COLOR,
                    opacity=0.15,
                    cast_shadow=False,
                    receive_shadow=False,
                )
            )


__all__ = ["CANDIDATE_COLOR", "RouteActions", "RoutePanel"]
