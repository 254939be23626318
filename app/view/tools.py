"""The view and drag tools: framing, following the head, snapping and the head target.

A "View and drag" folder at the end of the Path tab holds them. Camera moves
are per browser: "Frame all" and "Frame selection" turn the clicking
browser's camera, "Follow the head" is a checkbox each browser has for itself
(a client-scoped element inside the shared folder), and every browser is
framed when it connects and when a scene opens. Snapping and the head target
change the shared path, so their settings are shared like every other edit.

The head target is a second translation gizmo a step ahead of the path's
end: dragging it grows the path toward it by step moves
(:func:`scdm_app.state.drag.extend_toward`), the snake following live; with Live
teleoperation on, the robot is handed the grown path as after "Append step".
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import threading
import traceback
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import viser

from scdm import Scene

from .._units import MM
from ..server.ordered import InOrder
from ..server.viser_compat import handle_uuid, queue_javascript
from ..state.drag import (
    SNAP_MODES,
    SNAP_WORDS,
    SnapMode,
    drag_gain,
    extend_toward,
    snap_point,
    tangent_at,
)
from ..state.editing import PathEditor
from .camera import DEFAULT_BACK, VIEW_GEOMETRY_JS, Cameras, with_radius
from .scene import obstacle_corners

DRAG_MM_PER_PX = 3.0
"""A drag moves a point at most this far per pixel by default (zoom in for finer moves)."""
SELECTION_LINKS = 1.5
"""Frame selection shows this many link lengths around the point (about 1 mm a pixel)."""
FOLLOW_LINKS = 3.0
"""Following the head starts from a view this many link lengths around it."""
CONTEXT = 0.25
"""Obstacles are framed only within this share of the path's extent around it."""


class ViewHost(Protocol):
    """What the view tools need of the app."""

    lock: threading.RLock
    editor: PathEditor
    scene: Scene

    def up_hint(self) -> np.ndarray: ...

    def redraw(self) -> None: ...

    def step_length(self) -> float: ...

    def grow_path(
        self, keep: int, points: np.ndarray, *, record: bool, generation: int, drag: object
    ) -> bool: ...

    def report(self, title: str, body: str, *, client: Any | None = None) -> None: ...

    def internal_error(self, text: str) -> None: ...


TARGET_GIZMO_PX = 80.0
"""Length of the head target's arrows on screen (CSS px; a fixed-size gizmo)."""
STANDARD_VIEWS: dict[str, np.ndarray] = {
    # A top view tilts by 0.06 deg: a camera looking straight down its up axis has no "up".
    "Top": np.array([0.0, -1e-3, 1.0]) / np.linalg.norm([0.0, -1e-3, 1.0]),
    "Front": np.array([0.0, -1.0, 0.0]),
    "Side": np.array([1.0, 0.0, 0.0]),
}
"""Directions from the scene to the camera of the standard views (z is up)."""


def translation_gizmo(
    server: viser.ViserServer, name: str, *, scale: float, opacity: float, visible: bool = True
) -> viser.TransformControlsHandle:
    """A fixed-size, translation-only gizmo drawn over everything (a target to drag)."""
    return server.scene.add_transform_controls(
        name,
        scale=scale,
        fixed=True,
        disable_rotations=True,
        depth_test=False,
        line_width=2.0,
        opacity=opacity,
        translation_limits=((-1e4, 1e4), (-1e4, 1e4), (-1e4, 1e4)),
        visible=visible,
    )


def frame_points_mm(scene: Scene, path: np.ndarray) -> np.ndarray:
    """Points (mm) that "Frame all" fits in the view: path, base, and obstacles near them.

    Obstacles are clipped to the bounding box of the path and the base grown
    by :data:`CONTEXT` of its diagonal, so a floor or wall much larger than
    the workspace does not shrink the robot to a few pixels.
    """
    robot = scene.robot
    core = np.vstack([np.asarray(path, dtype=float), robot.base_points(path[0])])
    lo, hi = core.min(axis=0), core.max(axis=0)
    pad = float(np.linalg.norm(hi - lo)) * CONTEXT
    lo_c, hi_c = lo - pad, hi + pad
    extra = []
    for ob in scene.obstacles:
        corners = obstacle_corners(ob)
        if corners is not None:
            extra.append(np.clip(corners, lo_c, hi_c))
    return np.vstack([core, *extra])


@dataclasses.dataclass
class _PointDrag:
    start: np.ndarray
    tangent: np.ndarray
    gain: float = 1.0


@dataclasses.dataclass
class _TargetDrag:
    keep: int
    base: np.ndarray
    generation: int  # the scene it began on: another scene's path is never grown from it
    recorded: bool = False


class ViewTools:
    """The "View and drag" folder, the head target gizmo and the per-browser cameras.

    Args:
        server: the viser server.
        host: the app.
        container: the GUI container the folder is added to (the Path tab).
        on_point_radius: called with the control points' new minimum radius (m).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        host: ViewHost,
        container: Any,
        on_point_radius: Callable[[float], None],
    ) -> None:
        self.server = server
        self.host = host
        self.cameras = Cameras(server, on_point_radius=on_point_radius)
        self._point_drags: dict[object, _PointDrag] = {}
        self._target_drags: dict[object, _TargetDrag] = {}
        self._target_at: tuple[float, float, float] | None = None
        self._head: np.ndarray | None = None
        gui = server.gui
        with container:
            self.folder = gui.add_folder("View and drag")
        with self.folder:
            self.frame_all_button = gui.add_button("Frame all", icon=viser.Icon.ZOOM_RESET)
            self.frame_selection_button = gui.add_button("Frame selection", icon=viser.Icon.ZOOM_IN)
            self.view_buttons = gui.add_button_group("Standard view", tuple(STANDARD_VIEWS))
            self.snap = gui.add_dropdown(
                "Snap drags", tuple(SNAP_WORDS[m] for m in SNAP_MODES), initial_value="off"
            )
            self.snap_step = gui.add_number("Snap step (mm)", 10.0, min=0.0, max=1e4, step=1.0)
            self.drag_scale = gui.add_number(
                "Drag mm per pixel",
                DRAG_MM_PER_PX,
                min=0.0,
                max=1e3,
                step=0.5,
                hint="A drag moves a point at most this far per screen pixel (0: as the mouse)",
            )
            self.head_target_box = gui.add_checkbox(
                "Head target",
                initial_value=True,
                hint="Drag the gizmo ahead of the path's end: the path grows toward it",
            )
        self.frame_all_button.on_click(self._guard(lambda e: self.frame_all(e.client)))
        self.frame_selection_button.on_click(self._guard(lambda e: self.frame_selection(e.client)))
        self.view_buttons.on_click(
            self._guard(lambda e: self.standard_view(e.client, e.target.value))
        )
        self.head_target_box.on_update(self._guard(lambda _: self.host.redraw()))
        self.target = translation_gizmo(
            server, "/path/head_target", scale=TARGET_GIZMO_PX, opacity=0.8, visible=False
        )
        self.target_events = InOrder(self.handle_target, name="scdm-app-target")
        self.target.on_update(self.target_events.submit)
        server.on_client_connect(self._connected)
        server.on_client_disconnect(lambda client: self.cameras.forget(int(client.client_id)))

    # -- cameras -------------------------------------------------------------------------

    def _connected(self, client: Any) -> None:
        try:
            with self.folder:
                follow = client.gui.add_checkbox(
                    "Follow the head",
                    initial_value=False,
                    hint="This browser's camera moves with the head (playing, teleoperating)",
                )
            follow.on_update(self._guard(lambda e: self.follow(e.client, bool(e.target.value))))
            self._ask_geometry(client)
        except Exception:
            self.host.internal_error(traceback.format_exc())
        self.cameras.connect(client, self.frame_all)

    def _ask_geometry(self, client: Any) -> None:
        """Have ``client`` report its canvas and panel (see :mod:`scdm_app.view.camera`)."""
        field = client.gui.add_text("view geometry", "", visible=False)
        field.on_update(self._guard(lambda e: self.geometry_reported(client, e.target.value)))
        source = VIEW_GEOMETRY_JS % {"field": json.dumps(handle_uuid(field))}
        queue_javascript(client.gui, source)

    def geometry_reported(self, client: Any, text: object) -> None:
        """``client`` reported its canvas and panel: frame it again if that report asks for it.

        The reframe (its first report, or the panel settled) keeps the direction
        the app framed it from, not the browser's own first camera.
        """
        client_id = int(client.client_id)
        if self.cameras.report_geometry(client_id, text, camera=client.camera):
            self.frame_all(client, self.cameras.framed_back(client_id))

    def frame_all(self, client: Any, back: np.ndarray | None = None) -> None:
        """Fit the path, the base and the obstacles near them into ``client``'s free view.

        ``back`` is the direction to view from (default: the client's current one).
        """
        if client is None:
            return
        with self.host.lock:
            scene, path = self.host.scene, self.host.editor.path
        points = frame_points_mm(scene, path)
        ahead = self._ahead(path)
        if ahead is None or not bool(self.head_target_box.value):
            self.cameras.frame(client, points * MM, back=back)
            return
        world = np.vstack([points, ahead]) * MM  # the head target too
        # Its arrows are TARGET_GIZMO_PX long on screen whatever the zoom: pad the target by
        # that many pixels at the depth it would be framed at, so no arrow is cut.
        position, _ = self.cameras.framing(client, world, back=back)
        depth = float(np.linalg.norm(position - ahead * MM))
        reach = 1.25 * TARGET_GIZMO_PX * self.cameras.px_size(client, depth)
        if reach > 0.0 and math.isfinite(reach):
            world = np.vstack([world, ahead * MM + np.vstack([np.eye(3), -np.eye(3)]) * reach])
        self.cameras.frame(client, world, back=back)

    def frame_everyone(self) -> None:
        """Frame every browser (a new scene), from the default direction."""
        for client in list(self.server.get_clients().values()):
            self.frame_all(client, DEFAULT_BACK)

    def standard_view(self, client: Any, name: str) -> None:
        """Frame all from one of :data:`STANDARD_VIEWS` (a browser's value: others do nothing)."""
        back = STANDARD_VIEWS.get(str(name))
        if back is not None:
            self.frame_all(client, back)

    def frame_selection(self, client: Any) -> None:
        """Zoom ``client``'s view onto the selected point and its neighbours."""
        if client is None:
            return
        with self.host.lock:
            path, i = self.host.editor.path, self.host.editor.selected
            link = self.host.scene.robot.link_length
        near = path[max(i - 1, 0) : i + 2]
        points = with_radius(near, path[i], SELECTION_LINKS * link) * MM
        self.cameras.frame(client, points)

    def frame_problem(self, client: Any, *, point: int | None, obstacle: int | None) -> None:
        """Zoom ``client``'s view onto a problem: its control point's neighbours and obstacle.

        A large obstacle (a wall) is clipped to a few links around the point,
        so the point stays legible.
        """
        if client is None:
            return
        with self.host.lock:
            path, scene = self.host.editor.path, self.host.scene
        link = scene.robot.link_length
        i = int(np.clip(point if point is not None else 0, 0, len(path) - 1))
        near = path[max(i - 1, 0) : i + 2]
        points = [with_radius(near, path[i], SELECTION_LINKS * link)]
        if obstacle is not None and 0 <= obstacle < len(scene.obstacles):
            corners = obstacle_corners(scene.obstacles[obstacle])
            if corners is not None:
                reach = (SELECTION_LINKS + 2) * link
                points.append(np.clip(corners, path[i] - reach, path[i] + reach))
        self.cameras.frame(client, np.vstack(points) * MM)

    def follow(self, client: Any, on: bool) -> None:
        """Start (framing the head first) or stop following the head in ``client``'s view."""
        if client is None:
            return
        head = self._head
        self.cameras.set_following(int(client.client_id), on, head=head)
        if on and head is not None:
            link = self.host.scene.robot.link_length * MM
            self.cameras.frame(client, with_radius(head, head, FOLLOW_LINKS * link))

    def drawn(self, joints: np.ndarray | None, path: np.ndarray) -> None:
        """The worker drew a frame: move following cameras, place the head target (mm)."""
        if joints is not None and np.isfinite(joints).all():
            self._head = np.asarray(joints[-1], dtype=float) * MM
            self.cameras.head_moved(self._head)
        self._place_target(path)

    def path_appended(self) -> None:
        """Points were appended: reframe the browsers that no longer see the path's end."""
        with self.host.lock:
            end = self.host.editor.path[-1] * MM
        self.cameras.keep_in_view(end, self.frame_all)

    # -- snapping point drags ----------------------------------------------------------------

    @property
    def snap_mode(self) -> SnapMode:
        words = str(self.snap.value)
        for mode in SNAP_MODES:
            if SNAP_WORDS[mode] == words:
                return mode
        return "off"

    def begin_point_drag(self, drag: object, path: np.ndarray, index: int) -> None:
        """A point drag starts: keep where it began, the tangent there and the drag's gain.

        The gain comes from the dragging browser's camera: how far one of its
        pixels reaches at the point, against "Drag mm per pixel".
        """
        if not 1 <= index < len(path):
            return
        start = path[index].copy()
        gain = 1.0
        client = self.server.get_clients().get(drag) if isinstance(drag, int) else None
        if client is not None:
            with contextlib.suppress(Exception):  # a camera not reported yet: follow the mouse
                camera = client.camera
                forward = np.asarray(camera.look_at) - np.asarray(camera.position)
                forward = forward / np.linalg.norm(forward)
                depth = float((start * MM - np.asarray(camera.position)) @ forward)
                mm_per_px = self.cameras.px_size(client, depth) / MM
                gain = drag_gain(mm_per_px, float(self.drag_scale.value))
        self._point_drags[drag] = _PointDrag(start, tangent_at(path, index), gain)

    def end_point_drag(self, drag: object) -> None:
        self._point_drags.pop(drag, None)

    def snapped(self, drag: object, point: np.ndarray, path: np.ndarray, index: int) -> np.ndarray:
        """Where a point drag's update puts the point: scaled by the drag's gain, then snapped.

        ``point`` is where the gizmo is (mm); the point follows a share
        ``gain`` of the gizmo's move from where the drag began.
        """
        state = self._point_drags.get(drag)
        if state is None:
            if not 1 <= index < len(path):
                return point
            state = _PointDrag(path[index].copy(), tangent_at(path, index))
            self._point_drags[drag] = state
        moved = state.start + state.gain * (np.asarray(point, dtype=float) - state.start)
        mode = self.snap_mode
        if mode == "off":
            return moved
        step = float(self.snap_step.value)
        return snap_point(moved, mode=mode, step=step, start=state.start, tangent=state.tangent)

    # -- the head target ---------------------------------------------------------------------

    def _place_target(self, path: np.ndarray) -> None:
        visible = bool(self.head_target_box.value) and len(path) >= 2
        if self.target.visible != visible:
            self.target.visible = visible
        if not visible or self._target_drags:
            return  # during a drag the target stays where the user holds it
        ahead = self._ahead(path)
        if ahead is None:
            return
        x, y, z = (float(v) for v in ahead * MM)
        at = (x, y, z)
        if at != self._target_at:
            self._target_at = at
            self.target.position = at

    def _ahead(self, path: np.ndarray) -> np.ndarray | None:
        """Where the head target rests: a step length past the path's end (mm)."""
        last = path[-1] - path[-2]
        norm = float(np.linalg.norm(last))
        step = self.host.step_length()
        if norm < 1e-9 or not (math.isfinite(step) and step > 0):
            return None
        return path[-1] + last / norm * step

    def handle_target(self, event: Any) -> None:
        """The head target's callback: grow the path toward it, one step move per step length."""
        try:
            drag = getattr(event, "client_id", None)
            if event.phase == "start":
                self._start_target(drag)
            elif event.phase == "end":
                self._target_drags.pop(drag, None)
                self._target_at = None
                self.host.redraw()
                self.path_appended()
            else:
                self._grow(drag, np.asarray(event.target.position, dtype=float) / MM)
        except Exception:
            self.host.internal_error(traceback.format_exc())

    def _start_target(self, drag: object) -> None:
        with self.host.lock:
            path = self.host.editor.path
            generation = self.host.editor.generation
        self._target_drags[drag] = _TargetDrag(keep=len(path), base=path, generation=generation)

    def _grow(self, drag: object, target: np.ndarray) -> None:
        state = self._target_drags.get(drag)
        if state is None:
            self._start_target(drag)
            state = self._target_drags[drag]
        step = self.host.step_length()
        if not (math.isfinite(step) and step > 0):
            self.host.report("Head target", f"step length must be positive, got {step}")
            return
        up = self.host.up_hint()
        grown = extend_toward(state.base, target, step=step, up=up)
        # An edit like any other (refused in Live behind the head); never of a later scene.
        if self.host.grow_path(
            state.keep, grown, record=not state.recorded, generation=state.generation, drag=drag
        ):
            state.recorded = True

    # -- helpers -----------------------------------------------------------------------------

    def _guard(self, func: Callable[[Any], None]) -> Callable[[Any], None]:
        def callback(event: Any) -> None:
            try:
                func(event)
            except Exception:
                self.host.internal_error(traceback.format_exc())

        return callback


__all__ = ["ViewHost", "ViewTools", "frame_points_mm"]
