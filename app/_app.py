"""The app: one shared editing state, one compute thread, the scene view and the panels.

Every browser connected to the server sees and edits the same state (the
scene nodes and GUI elements are server-wide); each keeps its own camera.
GUI and gizmo callbacks only change the state under :attr:`App.lock` and
poke the worker; the worker draws the newest state inside
``server.atomic()``, so a browser never sees half a frame, and a fast drag
never queues work. Nothing a callback does raises: problems are shown in the
status panel, as a label in the scene and as notifications.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import math
import pathlib
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import viser

from scdm import DrumBase, ScdmError, Scene
from scdm.hardware import SteppedClock, clock_reading
from scdm.scene.bounds import MAX_COORDINATE

from ._markup import md_text
from ._units import MM
from .compute.frames import Frame
from .compute.motion import Motion, MotionPlanner
from .compute.planner import Planner
from .compute.player import Direction, LoopMode, Player
from .compute.problems import Analysis
from .compute.routing import Candidate, RouteComputer, RouteKind, RouteRequest
from .compute.worker import LatestWorker
from .panels.control import Panels
from .panels.device import DevicePanel, client_of
from .panels.interfaces import ExportFormat
from .panels.recordings import RecordingsPanel
from .panels.route import RoutePanel
from .robot.live import LiveLoop
from .robot.session import RobotSession
from .server.guard import InputGuard
from .server.ordered import InOrder
from .server.viser_compat import (
    ViserCompatError,
    guard_installed,
    install_fast_prop_casts,
    install_message_guard,
)
from .state.editing import PathEditor, Snapshot, in_bounds
from .view.highlight import Highlight
from .view.scene import SceneView
from .view.selection import SelectionMarker
from .view.tools import ViewTools

LATENCY_WINDOW = 200
"""Frames kept for the latency statistics."""
REFUSAL_REPEAT_S = 1.0
"""A refusal of the same kind of edit is told the same browser at most once in this time."""


class App:
    """The scdm web app on a viser server.

    Args:
        server: the viser server to draw into (its scene and GUI are taken over);
            :func:`scdm_app.server.origin.make_server` makes one that refuses foreign origins.
        scene: the scene to open.
        mesh_dir: the folder uploaded scenes may take mesh files from; None:
            uploaded scenes must embed their meshes.
        record_dir: the folder runs are recorded to and replayed from; None: no recording.
        allowed_ports: serial port name patterns allowed besides device paths.
        clock: run the app's own timers on this virtual clock, which a test moves:
            a typed value's quiet before it commits, playback's ticks, the simulated
            controller's periods and how often a refusal is repeated. None: the wall
            clock, as ``scdm-app`` runs.

    Raises:
        ViserCompatError: viser's message dispatch cannot be guarded
            (:mod:`scdm_app.server.guard`); the app does not run unguarded.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        scene: Scene,
        *,
        mesh_dir: pathlib.Path | None = None,
        allowed_ports: tuple[str, ...] = (),
        record_dir: pathlib.Path | None = None,
        clock: SteppedClock | None = None,
    ) -> None:
        self.server = server
        self.clock = clock
        # First: every value a browser sends is checked before viser stores or rebroadcasts it.
        self.guard = InputGuard(self._guard_refused)
        install_message_guard(server, self.guard)
        install_fast_prop_casts()
        if not guard_installed(server):
            raise ViserCompatError("the input guard is not installed; the app does not start")
        self.mesh_dir = mesh_dir
        self.lock = threading.RLock()
        self.scene = scene
        self.editor = PathEditor(scene.path)
        self._saved_path = np.asarray(scene.path, dtype=float).copy()  # what a Save wrote last
        self.planner = Planner(scene)
        self.frame: Frame | None = None
        self.analysis: Analysis | None = None
        self.frame_ms: collections.deque[float] = collections.deque(maxlen=LATENCY_WINDOW)
        self.region_ms: collections.deque[float] = collections.deque(maxlen=LATENCY_WINDOW)
        self._pending_scene: Scene | None = None
        self._analysis_job: tuple[int, Iterator[Analysis | None]] | None = None
        self._poked_at: float | None = None
        self.rscp: tuple[int, Motion | None, str | None] | None = None
        self._rscp_shown = False
        self._rscp_asked = -1
        self._drag_scenes: dict[object, int] = {}  # drag -> generation of the scene it began on
        self._refusals_shown: dict[tuple[object, str], float] = {}
        self.motion_planner = MotionPlanner(self._rscp_done)
        self.view = SceneView(server, on_point_click=lambda i, c: self.select(i, client=c))
        self.view.build(scene)
        self.marker = SelectionMarker(server)
        # The handle's phases in the order they arrive (viser's thread pool would not keep it).
        self.gizmo_events = InOrder(self.handle_gizmo, name="scdm-app-gizmo")
        self.gizmo = self.view.add_gizmo(self.gizmo_events.submit)
        self.highlight = Highlight(server)
        self._highlight_version = -1
        self.panels = Panels(server, state=self, actions=self, clock=clock)
        self.robot = RobotSession()  # the robot's one owner: the panels and Live read it
        self.device = DevicePanel(
            server,
            host=self,
            tab=self.panels.device_tab,
            notify=self.panels.notify,
            guarded=self.panels.guarded,
            allowed_ports=allowed_ports,
            log=self.panels.log.add,
            robot=self.robot,
        )
        self.device.simulated_clock = clock
        for name, handle in self.device.shared_settings().items():
            self.guard.owned(
                handle, lambda cid, n=name: self.robot.control_refusal(cid, f"change the {n}")
            )
        with self.panels.device_tab:
            self.recordings = RecordingsPanel(
                server,
                record_dir=record_dir,
                controller_mode=lambda: str(self.device.mode.value),
                draw=self.show_replay,
                notify=self.panels.notify,
                guarded=self.panels.guarded,
                may_change=lambda event: self.robot.control_refusal(
                    client_of(event), "change the recording switch"
                ),
            )
        self.guard.owned(
            self.recordings.record,
            lambda cid: self.robot.control_refusal(cid, "change the recording switch"),
        )
        self.device.connection_listeners.append(self.recordings.connected)
        self.tools = ViewTools(
            server, host=self, container=self.panels.path_tab, on_point_radius=self._point_radius
        )
        # The route's goal and the candidate have one owner each: these fields (under the lock).
        self.route_goal = np.asarray(scene.path[-1], dtype=float).copy()
        self.candidate: Candidate | None = None
        self.routes = RouteComputer(self._route_done)
        self.route_panel = RoutePanel(
            server, container=self.panels.path_tab, actions=self, guarded=self.panels.guarded
        )
        self.route_panel.place_goal(self.route_goal)
        self.goal_events = InOrder(self.move_goal, name="scdm-app-goal")
        self.route_panel.goal.on_update(self.goal_events.submit)
        self.player = Player(
            get_motion=self.motion,
            get_head=lambda: self.editor.head,
            get_limits=self._limits,
            set_head=self._play_head,
            on_stop=self.panels.playback_stopped,
            clock=clock,
        )
        self.worker = LatestWorker(
            frame=self._draw, background=self._background, on_error=self._worker_error
        )
        self.worker.poke()

    # -- reading ------------------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        """The editing state as one immutable value."""
        with self.lock:
            return self.editor.snapshot()

    def motion(self) -> Motion | None:
        """The planned motion of the current path: R-SCP's once planned, else constant speed."""
        version = self.editor.version
        rscp = self.rscp
        if rscp is not None and rscp[0] == version and rscp[1] is not None:
            return rscp[1]
        analysis = self.analysis
        if analysis is None or analysis.version != version:
            return None
        return analysis.motion

    def rscp_state(self) -> str:
        """Where R-SCP planning of the current path stands, in words."""
        rscp = self.rscp
        if rscp is None or rscp[0] != self.editor.version:
            return "R-SCP planning ..."
        return "R-SCP planned" if rscp[1] is not None else f"R-SCP failed: {rscp[2]}"

    @property
    def head(self) -> float:
        """The head sliding length being edited (mm)."""
        return self.editor.head

    @property
    def can_undo(self) -> bool:
        return self.editor.can_undo

    @property
    def can_redo(self) -> bool:
        return self.editor.can_redo

    @property
    def playing(self) -> bool:
        return self.player.playing

    def edited_scene(self) -> Scene:
        """The scene with the edited path (raises SceneError for an unusable path)."""
        with self.lock:
            return self.scene.with_path(self.editor.path)

    def up_hint(self) -> np.ndarray:
        """The axis a step move keeps its frame's Y near: the drum axis or the feeder's up."""
        base = self.scene.robot.base
        return base.axis if isinstance(base, DrumBase) else base.up

    def path_key(self) -> object | None:
        """Changes with every edit of the path and every scene opened; None while dragging."""
        with self.lock:
            if self.editor.in_gesture:
                return None
            return (self.editor.generation, id(self._pending_scene), self.editor.version)

    def step_length(self) -> float:
        """The step-move length set in the Path tab (mm)."""
        return float(self.panels.step.value)

    def _limits(self) -> tuple[float, float]:
        """``(path length, v_max)`` for the player."""
        frame = self.frame
        length = frame.path_length if frame is not None else 0.0
        return length, self.scene.limits.v_max

    # -- requests (GUI callbacks; cheap, never raise) -------------------------------------------

    def redraw(self) -> None:
        """Ask the worker to draw the current state again (cheap; never blocks)."""
        if self._poked_at is None:
            self._poked_at = time.perf_counter()
        self.worker.poke()

    def set_head(self, head: float) -> None:
        """Move the head to sliding length ``head`` (mm)."""
        with self.lock:
            if head == self.editor.head:
                return
            self.editor.set_head(head)
        self.redraw()

    def head_slider(self, head: float, *, client: int) -> None:
        """The head slider's committed value: in Live mode a target for the robot, else the head.

        A value past the path's end (the slider's end mark is rounded up)
        is the end itself, so the end is reachable exactly.
        """
        if self.robot.live is None:
            # The slider is every browser's view: a watcher scrubs the holder's screen too.
            who = None if client < 0 else client
            watching = self.robot.control_refusal(who, "move the head slider")
            if watching is not None:
                self.panels.notify("Watching", watching, error=True, client=self._client(client))
                self.redraw()  # the slider goes back to the head
                return
            self.set_head(head)
            return
        length = self.path_length()
        if length > 0.0 and head >= length:
            head = length
        refusal = self.device.live_target(head, client)
        if refusal is not None:
            self.panels.notify("Live", refusal, error=True, client=self._client(client))
            self.redraw()  # the slider goes back to the head

    def preview_head(self, head: float, *, client: int) -> None:
        """A head slider drag's value before it commits: drawn in edit mode, never a Live target.

        A watcher's drag is not drawn; its commit says why (:meth:`head_slider`).
        """
        who = None if client < 0 else client
        if self.robot.live is None and self.robot.control_refusal(who, "scrub") is None:
            self.set_head(head)

    def _client(self, client_id: int) -> Any | None:
        """The connected browser with id ``client_id`` (None: gone, or not a browser)."""
        return self.server.get_clients().get(client_id)

    def _commit_typed(self) -> None:
        """Apply a typed point position still pending before another edit (as a blur would)."""
        self.panels.commit_typed()

    def path_length(self) -> float:
        """Length of the drawn path (mm; 0 before the first frame)."""
        frame = self.frame
        return frame.path_length if frame is not None else 0.0

    def _play_head(self, head: float) -> None:
        """The player's head moves go through the same request as the slider's."""
        self.set_head(head)

    def show_labels(self, visible: bool) -> None:
        """Show or hide the control-point labels."""
        self.view.labels_visible = visible
        self.redraw()

    def show_region(self, visible: bool) -> None:
        """Show or hide the safety region."""
        self.view.region_visible = visible
        self.redraw()

    def set_playback(self, *, speed: float, direction: Direction, loop: LoopMode) -> None:
        """Playback speed (times real time), direction and loop mode."""
        self.player.speed = speed
        self.player.direction = direction
        self.player.loop = loop

    def play(self, *, client: Any | None = None) -> bool:
        """Start playback; refused (False) for a browser watching a robot another controls."""
        watching = self.robot.control_refusal(_id_of(client), "play the motion")
        if watching is not None:
            self.panels.notify("Watching", watching, error=True, client=client)
            return False
        self.player.play()
        return True

    def pause(self) -> None:
        self.player.pause()

    def show_actual(self, joints: np.ndarray | None) -> None:
        """Draw the measured robot (None hides it), in one atomic update."""
        with self.server.atomic():
            self.view.show_actual(joints)

    def show_contacts(self, points: np.ndarray | None) -> None:
        """Mark the physical body's contacts (None hides them), in one atomic update."""
        with self.server.atomic():
            self.view.show_contacts(points)

    def show_replay(self, joints: np.ndarray | None) -> None:
        """Draw a recorded run's body (None hides it), in one atomic update."""
        with self.server.atomic():
            self.view.show_replay(joints)

    def select(self, index: int, *, client: Any | None = None) -> None:
        """Select control point ``index`` if it can move; else the selection stays as it was.

        path[0] is fixed (where the head leaves the base) and an index off
        the path names no point: either selects nothing, and the browser that
        asked (``client``; every browser when None) is told why.
        """
        self._commit_typed()
        with self.lock:
            count = len(self.editor.path)
            movable = 1 <= index < count
            if movable:
                self.editor.select(index)
        if index == 0:
            self.panels.notify(
                "path[0] is fixed",
                "It is where the head leaves the base, so it cannot be moved; "
                "nothing was selected.",
                client=client,
            )
        elif not movable:
            self.panels.notify(
                "No such point", f"The path has points 0 to {count - 1}.", client=client
            )
        if movable:
            self.redraw()

    def go_to_problem(
        self,
        *,
        head: float | None,
        point: int | None,
        obstacle: int | None = None,
        client: Any | None = None,
    ) -> None:
        """Show a problem: the head at ``head``, ``point`` selected, both caged in 3D.

        The browser that asked (``client``) has its view framed on the problem.
        """
        with self.lock:
            path = self.editor.path
            if point is not None and 0 < point < len(path):
                self.editor.select(point)
            if head is not None and math.isfinite(head):
                self.editor.set_head(float(head))
            self._highlight_version = self.editor.version
            scene = self.scene
        with self.server.atomic():
            self.highlight.show(scene, path, point=point, obstacle=obstacle)
        self.redraw()
        self.tools.frame_problem(client, point=point, obstacle=obstacle)

    # -- edits: every change of the path goes through :meth:`_edit` -----------------------------

    def _edit(
        self,
        change: Callable[[PathEditor], object],
        *,
        title: str,
        client: Any | None = None,
        client_id: int | None = None,
    ) -> bool:
        """Apply one edit of the path: the one place every edit, of any kind, goes through.

        ``change`` edits the editor under the lock; ``client`` (or, for a
        drag, ``client_id``) is the browser asking. In Live mode the edited
        path is handed to the follower (taken ahead of the head) or refused
        at once with the reason; a refused edit is taken back as if it never
        happened, so the screen shows the path the robot follows (the handle
        snaps back, as a pose the server rejects does).

        A browser watching a robot another browser controls edits nothing:
        it is told so, and the handle or field snaps back.

        Returns:
            True when the path changed and the change stands.
        """
        who = client_id if client_id is not None else _id_of(client)
        # The robot's lock, then ours (as Live starts): who holds control and whether Live
        # runs cannot change between the check and the edit.
        with self.robot.lock, self.lock:
            watching = self.robot.control_refusal(who, f"edit the path ({title.lower()})")
            live = self.robot.live
            refusal = None
            if watching is None:
                editor = self.editor
                before, version = editor.checkpoint(), editor.version
                change(editor)
                if editor.version == version:
                    return False
                refusal = None if live is None else self._hand_to_live(live)
                if refusal is not None:
                    editor.restore(before)
        if watching is not None:
            self.panels.notify("Watching", watching, error=True, client=client)
            self.redraw()
            return False
        if refusal is not None:
            self._edit_refused(title, refusal, client)
        self.redraw()
        return refusal is None

    def _hand_to_live(self, live: LiveLoop) -> str | None:
        """Hand the edited path to the Live follower (under the lock); the refusal, or None."""
        try:
            scene = self.scene.with_path(self.editor.path)
        except ScdmError as exc:
            return "the robot cannot follow this path: " + "; ".join(
                str(p) for p in exc.problems[:3]
            )
        return live.edit(scene)

    def _edit_refused(self, title: str, reason: str, client: Any | None) -> None:
        """Say why an edit was refused, once per browser and kind a second (drags repeat it)."""
        key = (getattr(client, "client_id", None), title)
        now = clock_reading(self.clock)
        if now - self._refusals_shown.get(key, -math.inf) < REFUSAL_REPEAT_S:
            return
        self._refusals_shown[key] = now
        self.panels.notify(
            f"{title} refused",
            f"Live: {reason}. The edit was taken back.",
            error=True,
            client=client,
        )

    def live_refused(self, reason: str, followed: np.ndarray) -> None:
        """The follower refused an edit it was handed: the path goes back to the one it follows."""
        with self.lock:
            self.editor.revert(followed)
        self.panels.notify(
            "Path edit refused",
            f"Live: {reason}. The path is back to the one the robot follows.",
            error=True,
        )
        self.redraw()

    def move_point(self, index: int, point_mm: np.ndarray, *, client: Any | None = None) -> None:
        """Move control point ``index`` to ``point_mm`` (a typed position, or the server's)."""
        point = np.asarray(point_mm, dtype=float)
        self._edit(lambda e: e.move(index, point), title="Point move", client=client)

    def begin_drag(self, drag: object = None) -> None:
        """A drag starts on the selected point: one undo step for all its moves.

        ``drag`` names the drag (the browser's client id): its updates move
        the point it started on, whatever anyone selects, inserts or deletes
        meanwhile. The analysis waits for its end.
        """
        self._commit_typed()
        with self.lock:
            if not self._drag_on_scene(drag):
                return
            self.editor.begin_gesture(drag)
            dragging = self.editor.in_gesture
            index = self.editor.dragged(drag)
            if index is not None:
                self.tools.begin_point_drag(drag, self.editor.path, index)
        self.view.set_dragging(dragging)

    def drag_to(self, drag: object, point_mm: np.ndarray) -> None:
        """A drag's update: its point follows the handle (scaled and snapped by the view tools)."""

        def change(editor: PathEditor) -> None:
            if not self._drag_on_scene(drag):
                return
            point = np.asarray(point_mm, dtype=float)
            index = editor.dragged(drag)
            if index is not None:
                point = self.tools.snapped(drag, point, editor.path, index)
            editor.move_dragged(drag, point)

        self._edit(change, title="Drag", client=self._client_of(drag), client_id=_drag_id(drag))

    def end_drag(self, drag: object = None) -> None:
        """A drag ends: analyse the new path."""
        with self.lock:
            self._drag_scenes.pop(drag, None)
            self.editor.end_gesture(drag)
            dragging = self.editor.in_gesture
            self.tools.end_point_drag(drag)
        self.view.set_dragging(dragging)
        self.redraw()

    def insert_after_selected(self, *, client: Any | None = None) -> None:
        """Insert a control point after the selected one (it becomes the selection)."""
        self._commit_typed()
        self._edit(lambda e: e.insert_after(e.selected), title="Insert", client=client)

    def delete_selected(self, *, client: Any | None = None) -> None:
        """Delete the selected control point (path[0] and the last two stay)."""
        self._commit_typed()
        deleted: list[bool] = []
        self._edit(lambda e: deleted.append(e.delete(e.selected)), title="Delete", client=client)
        if deleted == [False]:
            self.panels.notify(
                "Cannot delete", "A path needs its start and one more point.", client=client
            )
            self.redraw()

    def undo(self, *, client: Any | None = None) -> None:
        """Take the last edit back."""
        self._commit_typed()
        self._edit(lambda e: e.undo(), title="Undo", client=client)

    def redo(self, *, client: Any | None = None) -> None:
        """Redo the last edit taken back."""
        self._commit_typed()
        self._edit(lambda e: e.redo(), title="Redo", client=client)

    def step_move(
        self, *, step: float, alpha_deg: float, beta_deg: float, client: Any | None = None
    ) -> None:
        """Append a control point by turning the head direction (teleoperation step)."""
        self._commit_typed()
        up = self.up_hint()
        try:
            done = self._edit(
                lambda e: e.step_move(step=step, alpha_deg=alpha_deg, beta_deg=beta_deg, up=up),
                title="Step move",
                client=client,
            )
        except ValueError as exc:
            self.panels.notify("Step move", str(exc), error=True, client=client)
            return
        if done:
            self.tools.path_appended()

    def grow_path(
        self, keep: int, points: np.ndarray, *, record: bool, generation: int, drag: object
    ) -> bool:
        """A head-target drag grows the path (see :meth:`PathEditor.grow`); True when it did.

        Out of Live the head slides to the new end, as step moves do live.
        Nothing grows on a scene other than the one the drag began on
        (``generation``).
        """

        def change(editor: PathEditor) -> None:
            if editor.generation == generation:
                editor.grow(keep, points, record=record)

        grown = self._edit(
            change, title="Head target", client=self._client_of(drag), client_id=_drag_id(drag)
        )
        if grown and self.robot.live is None:
            with self.lock:
                path = self.editor.path
                self.editor.set_head(float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()))
            self.redraw()
        return grown

    def _client_of(self, drag: object) -> Any | None:
        """The browser a drag comes from (None: not a browser's)."""
        return self._client(drag) if isinstance(drag, int) else None

    def report(self, title: str, body: str, *, client: Any | None = None) -> None:
        """A notification (to ``client`` only when given)."""
        self.panels.notify(title, body, error=True, client=client)

    def _guard_refused(self, client_id: int, title: str, body: str) -> None:
        """The guard refused what browser ``client_id`` sent: tell it (only it), and log it."""
        panels = getattr(self, "panels", None)
        if panels is None:
            print(f"{title}: {body}", flush=True)  # before the panels exist: nothing to show
            return
        client = self._client(client_id)
        if client is None:  # not yet a browser viser knows: the log keeps it
            panels.notices.append((title, body))
            panels.log.add(title, body, error=True)
            return
        panels.notify(title, body, error=True, client=client)

    def internal_error(self, text: str) -> None:
        """A callback raised: shown like a worker error."""
        self._worker_error(text)

    def _point_radius(self, radius: float) -> None:
        """The camera that moved last asks for another minimum control point size (m)."""
        self.view.min_point_radius = radius
        self.redraw()

    def _scene_refusal(self, name: str, client: Any | None) -> bool:
        """True (and the browser told why) when ``client`` may not open a scene now.

        Only the browser in control of the robot may, and nobody while Live
        runs: the robot follows the open scene's path among its obstacles.
        """
        refusal = self.robot.control_refusal(_id_of(client), f"open {name[:80]}")
        if refusal is None and self.robot.live is not None:
            refusal = _live_scene_refusal(name)
        if refusal is None:
            return False
        self._scene_refused(refusal, client)
        return True

    def _scene_refused(self, refusal: str, client: Any | None) -> None:
        """Tell ``client`` why no scene was opened; its picker goes back to the open scene."""
        self.panels.notify("Scene not opened", refusal, error=True, client=client)
        self.panels.scene_changed_back(self.scene)

    def load_scene_text(self, text: str, *, name: str = "scene", client: Any | None = None) -> bool:
        """Open an uploaded scene from JSON text; False (with the problems shown) when unusable.

        Called on viser's callback thread pool, not on the thread that serves
        the browsers; the text is at most MAX_SCENE_BYTES and every count in
        it is bounded, so parsing it is bounded too. Mesh files come only
        from :attr:`mesh_dir` (or are embedded).
        """
        if self._scene_refusal(name, client):
            return False
        try:
            scene = Scene.from_json(text, name=name, mesh_dir=self.mesh_dir)
        except ScdmError as exc:
            body = "\n".join(str(p) for p in exc.problems[:8])
            self.panels.notify(f"Cannot open {name}", body, error=True, client=client)
            return False

        def replace() -> None:
            if not self._scene_refusal(name, client):  # control may have changed meanwhile
                self.open_scene(scene, client=client)

        if not self._may_replace(client, name, replace):
            return False
        return self.open_scene(scene, client=client)

    def open_bundled(
        self, name: str, *, client: Any | None = None, confirmed: bool = False
    ) -> bool:
        """Open the bundled scene ``name`` (a browser's choice: only a listed name is opened).

        With unsaved edits a browser is asked first (``confirmed``: it said Replace).
        """
        from scdm.scene import bundled_scene_names, bundled_scene_path

        if self._scene_refusal(name, client):
            return False
        if name not in bundled_scene_names():
            self.panels.notify(
                "Cannot open", f"no bundled scene {name[:80]!r}", error=True, client=client
            )
            return False

        def again() -> None:
            self.open_bundled(name, client=client, confirmed=True)

        if not confirmed and not self._may_replace(client, name, again):
            return False
        try:
            scene = Scene.load(bundled_scene_path(name))
        except ScdmError as exc:
            body = "\n".join(str(p) for p in exc.problems[:8])
            self.panels.notify(f"Cannot open {name}", body, error=True, client=client)
            return False
        return self.open_scene(scene, client=client)

    def unsaved(self) -> bool:
        """Whether the path differs from the scene's as opened or last saved."""
        with self.lock:
            return not np.array_equal(self.editor.path, self._saved_path)

    def _may_replace(self, client: Any | None, name: str, replace: Callable[[], None]) -> bool:
        """True to open ``name`` now; False when ``client`` is asked first about unsaved edits.

        The browser gets a prompt: *Replace* calls ``replace``, *Keep editing*
        leaves everything as it is. The server's own requests are not asked.
        """
        gui = getattr(client, "gui", None)
        if gui is None or not self.unsaved():
            return True
        with gui.add_modal("Unsaved edits") as modal:
            gui.add_markdown(
                f"The path of **{md_text(self.scene.name)}** has edits that were not saved "
                f"(*Files > Save scene*). Opening **{md_text(name[:80])}** replaces them."
            )
            go = gui.add_button("Replace the edited scene", color="red")
            keep = gui.add_button("Keep editing")

        def chosen(proceed: bool) -> None:
            modal.close()
            if proceed:
                replace()
            else:
                self.panels.scene_changed_back(self.scene)

        go.on_click(self.panels.guarded(lambda _: chosen(True)))
        keep.on_click(self.panels.guarded(lambda _: chosen(False)))
        return False

    def open_scene(self, scene: Scene, *, client: Any | None = None) -> bool:
        """Replace the scene (the compute thread rebuilds the view); False while Live runs.

        Live follows the open scene: a scene is never opened under it, also
        when Live started after the caller's own check (the robot's lock, then ours,
        as Live starts: :meth:`scene_pending`).
        """
        self._commit_typed()  # into the path it was typed for, not the next scene's
        self.player.pause()
        with self.robot.lock, self.lock:
            live = self.robot.live
            if live is None:
                self._pending_scene = scene
        if live is not None:
            self._scene_refused(_live_scene_refusal(scene.name), client)
            return False
        self.redraw()
        return True

    def scene_pending(self) -> bool:
        """Whether a scene was opened and is not drawn yet: Live waits for it."""
        with self.lock:
            return self._pending_scene is not None

    # -- routes ------------------------------------------------------------------------------

    def request_route(self, kind: RouteKind, *, client: Any | None = None) -> None:
        """Compute a route to the goal, or a repair of the path, off the GUI thread.

        The candidate is shown to every browser, so only the browser in
        control may ask (as for an edit).
        """
        self._commit_typed()
        watching = self.robot.control_refusal(_id_of(client), f"{kind} the path")
        if watching is not None:
            self.panels.notify("Watching", watching, error=True, client=client)
            return
        with self.lock:  # the scene, its path and their versions read together
            try:
                scene = self.scene.with_path(self.editor.path)
            except ScdmError as exc:
                problems = "; ".join(str(p) for p in exc.problems[:3])
                self.panels.notify("Cannot " + kind, problems, error=True, client=client)
                return
            request = RouteRequest(
                kind,
                scene,
                self.route_goal.copy() if kind == "route" else None,
                self.editor.generation,
                self.editor.version,
            )
            self.candidate = None
        self.routes.request(request)
        self.redraw()

    def _route_done(self, candidate: Candidate) -> None:
        """A route or repair finished (on its thread): keep it for the preview."""
        with self.lock:
            if candidate.request.generation != self.editor.generation:
                return  # computed for a scene no longer open
            self.candidate = candidate
        self.worker.poke()

    def _current_candidate(self) -> Candidate | None:
        """The candidate to show: a repair of a path edited since is shown as outdated."""
        with self.lock:
            candidate = self.candidate
            if (
                candidate is not None
                and candidate.path is not None
                and candidate.request.kind == "repair"
                and candidate.request.version != self.editor.version
            ):
                candidate = dataclasses.replace(
                    candidate,
                    path=None,
                    region=None,
                    text="the path was edited after this repair; repair again",
                )
                self.candidate = candidate
            return candidate

    def accept_candidate(self, *, client: Any | None = None) -> None:
        """The candidate becomes the path: one undo step (refused like any edit)."""
        self._commit_typed()
        with self.lock:
            candidate = self.candidate
        if candidate is None or candidate.path is None:
            self.panels.notify("Nothing to accept", "Route or repair first.", client=client)
            return
        path, asked = candidate.path, candidate.request
        stale: list[str] = []

        def change(editor: PathEditor) -> None:
            # Checked with the edit, under the lock: no scene swap or edit can come between.
            if asked.generation != editor.generation:
                stale.append("it was computed for another scene")
            elif asked.kind == "repair" and asked.version != editor.version:
                stale.append("the path was edited after this repair; repair again")
            else:
                editor.replace(path)

        accepted = self._edit(change, title="Accept route", client=client)
        if stale:
            self.panels.notify("Not accepted", stale[0], error=True, client=client)
        if accepted or stale:
            with self.lock:
                if self.candidate is candidate:
                    self.candidate = None
            self.redraw()

    def discard_candidate(self, *, client: Any | None = None) -> None:
        """Drop the candidate (and any route still computing)."""
        watching = self.robot.control_refusal(_id_of(client), "discard the route")
        if watching is not None:
            self.panels.notify("Watching", watching, error=True, client=client)
            return
        self.routes.cancel()
        with self.lock:
            self.candidate = None
        self.redraw()

    def goal_at_end(self, *, client: Any | None = None) -> None:
        """Put the goal marker on the path's end."""
        with self.lock:
            end = self.editor.path[-1].copy()
        self.set_goal(end, client=client)

    def move_goal(self, event: Any) -> None:
        """The goal gizmo moved (in the order the browser sent its poses)."""
        point = np.asarray(event.target.position, dtype=float) / MM
        self.set_goal(point, client=getattr(event, "client", None), client_id=event.client_id)

    def set_goal(
        self, point: np.ndarray, *, client: Any | None = None, client_id: int | None = None
    ) -> None:
        """Move the goal (mm); a watcher's or an out-of-bounds move snaps back, with the reason."""
        who = client_id if client_id is not None else _id_of(client)
        refusal = self.robot.control_refusal(who, "move the route goal")
        if refusal is None and not in_bounds(np.atleast_2d(point)):
            refusal = f"the goal must lie within +-{MAX_COORDINATE:g} mm"
        with self.lock:
            if refusal is None:
                self.route_goal = np.asarray(point, dtype=float).copy()
            goal = self.route_goal
        if refusal is not None:
            self.panels.notify("Goal not moved", refusal, error=True, client=client)
        with self.server.atomic():
            self.route_panel.place_goal(goal)

    # -- gizmo -------------------------------------------------------------------------------

    def handle_gizmo(self, event: Any) -> None:
        """The handle's callback: a drag's start, its pose updates and its end."""
        try:
            drag = getattr(event, "client_id", None)
            if event.phase == "start":
                self.begin_drag(drag)
            elif event.phase == "end":
                self.end_drag(drag)
            else:
                point = np.asarray(event.target.position, dtype=float) / MM
                if not in_bounds(point):
                    self._drag_refused(drag, point, getattr(event, "client", None))
                    return
                self.drag_to(drag, point)
        except Exception:
            self._worker_error(traceback.format_exc())

    def _drag_refused(self, drag: object, point: np.ndarray, client: Any | None) -> None:
        """A drag update outside the scene bound: refused, the point stays where it was."""
        with self.lock:
            index = self.editor.dragged(drag)
        which = f"path[{index}]" if index is not None else "the dragged point"
        with np.errstate(invalid="ignore"):
            shown = ", ".join(f"{v:.4g}" for v in point)
        self.panels.notify(
            "Drag refused",
            f"{which}: ({shown}) mm is outside the scene's bounds of +-{MAX_COORDINATE:g} mm; "
            "it stays where it was.",
            error=True,
            client=client,
        )

    def _drag_on_scene(self, drag: object) -> bool:
        """True when drag ``drag`` began on the scene open now (under the lock).

        A drag is bound to the scene it began on (an update handled before
        its own start binds it too): once another scene is opened, its
        updates are discarded, so a browser still dragging a point of the
        old scene never moves a point of the new one.
        """
        generation = self._drag_scenes.setdefault(drag, self.editor.generation)
        return generation == self.editor.generation

    # -- exports -----------------------------------------------------------------------------

    def scene_json(self) -> str:
        """The edited scene as JSON text (for a Save: the edits count as saved from now)."""
        with self.lock:
            scene, path = self.scene, self.editor.path.copy()
        text = scene.with_path(path).to_json()
        with self.lock:
            self._saved_path = path
        return text

    def export_motion(self, fmt: ExportFormat) -> bytes:
        """The planned motion at the control period as CSV or JSON (raises ScdmError).

        The R-SCP trajectory when it is planned for the current path;
        otherwise it is planned now (or, without R-SCP, the constant-speed
        motion at the control period).
        """
        from .compute.motion import export_motion, plan_motion

        motion = self.motion()
        if motion is None or motion.source != "R-SCP":
            motion = plan_motion(self.edited_scene())
        return export_motion(motion, fmt)

    # -- the compute thread ------------------------------------------------------------------

    def _draw(self) -> None:
        """Draw the newest state: the snake and path first, then the region if still current."""
        with self.lock:
            scene, self._pending_scene = self._pending_scene, None
            if scene is not None:
                self._swap_scene(scene)
            snap = self.editor.snapshot()
            dragging = self.editor.in_gesture
            poked, self._poked_at = self._poked_at, None
        frame = self._merge_analysis(
            self.planner.frame(snap.path, snap.head, version=snap.version, dragging=dragging)
        )
        with self.server.atomic():
            if scene is not None:
                self.device.scene_changed()
                self.view.build(scene)
                self.gizmo = self.view.add_gizmo(self.gizmo_events.submit)
                self.highlight.clear()
                self.panels.scene_changed(scene)
            self.view.show(
                frame, selected=snap.selected, handle=snap.handle, handle_id=snap.handle_id
            )
            self.marker.show(self.scene, frame.path, snap.selected)
            self.panels.show_frame(frame, snap)
            self._show_rscp(snap.version)
            self.tools.drawn(frame.joints, frame.path)
            self.route_panel.show(self._current_candidate(), busy=self.routes.busy())
            if scene is not None:
                self.route_panel.place_goal(self.route_goal)
        if scene is not None:
            self.tools.frame_everyone()
        self.frame = frame
        if poked is not None:
            self.frame_ms.append((time.perf_counter() - poked) * 1e3)
        if frame.region_current or self.worker.pending():
            return  # the next frame draws the region of the newer path
        with self.lock:
            dragging = self.editor.in_gesture
        frame = self._merge_analysis(self.planner.with_region(frame, dragging=dragging))
        with self.server.atomic():
            self.view.show_region(frame, selected=snap.selected)
            self.panels.show_frame(frame, snap)
        self.frame = frame
        if poked is not None:
            self.region_ms.append((time.perf_counter() - poked) * 1e3)

    def _merge_analysis(self, frame: Frame) -> Frame:
        """The frame with the whole-path control point statuses merged in."""
        analysis = self.analysis
        if analysis is None or analysis.version != frame.version:
            return frame
        if analysis.point_status.shape != frame.base_point_status.shape:
            return frame
        status = np.maximum(frame.base_point_status, analysis.point_status)
        return dataclasses.replace(frame, base_point_status=status)

    def _swap_scene(self, scene: Scene) -> None:
        """Start over on ``scene`` (under the lock; the view is rebuilt by the caller)."""
        self.scene = scene
        self._saved_path = np.asarray(scene.path, dtype=float).copy()
        old = self.editor
        # Versions go on growing: an answer for the old scene's path is never taken for the new's.
        self.editor = PathEditor(scene.path, version=old.version + 1, generation=old.generation + 1)
        self.planner = Planner(scene)
        self.analysis = None
        self._analysis_job = None
        self.rscp = None
        self.routes.cancel()
        self.candidate = None
        self.route_goal = np.asarray(scene.path[-1], dtype=float).copy()

    def _background(self, should_stop: Any) -> bool:
        """One slice of the whole-path analysis; True while there is more to do."""
        with self.lock:
            snap = self.editor.snapshot()
            dragging = self.editor.in_gesture
        if dragging or (self.analysis is not None and self.analysis.version == snap.version):
            return False  # analysed already, or wait for the end of the drag
        job = self._analysis_job
        if job is None or job[0] != snap.version:
            job = (snap.version, self.planner.analyse(snap.path, version=snap.version))
            self._analysis_job = job
        while not should_stop():
            try:
                item = next(job[1])
            except StopIteration:
                self._analysis_job = None
                return False
            if item is not None:
                self._finish_analysis(item)
                return False
        return True

    def _finish_analysis(self, analysis: Analysis) -> None:
        """Show the analysis and ask for the R-SCP plan of the same path."""
        self.analysis = analysis
        self._analysis_job = None
        with self.server.atomic():
            if analysis.version != self._highlight_version:
                self.highlight.clear()  # it showed a problem of an earlier path
            self.panels.show_analysis(analysis, self.motion())
        if analysis.motion is not None and self._rscp_asked != analysis.version:
            self._rscp_asked = analysis.version
            with contextlib.suppress(ScdmError):  # the analysis shows why the path is unusable
                self.motion_planner.request(analysis.version, self.edited_scene())
        self.worker.poke()  # redraw the control points with the whole-path statuses

    def _rscp_done(self, version: int, motion: Motion | None, error: str | None) -> None:
        """R-SCP finished (on its own thread): keep it and let the worker show it.

        An answer for another path version (an earlier edit, or another
        scene: versions are unique across scenes) is discarded.
        """
        with self.lock:
            if version != self.editor.version or self._pending_scene is not None:
                return
            self.rscp = (version, motion, error)
        self._rscp_shown = False
        self.worker.poke()

    def _show_rscp(self, version: int) -> None:
        """Show a finished R-SCP plan of the drawn path once (plots, duration)."""
        rscp = self.rscp
        if self._rscp_shown or rscp is None or rscp[0] != version:
            return
        self._rscp_shown = True
        if self.analysis is not None and self.analysis.version == version:
            self.panels.show_analysis(self.analysis, self.motion())

    def _worker_error(self, text: str) -> None:
        """A job raised: print the traceback and tell the browsers (the app keeps going)."""
        print(text, flush=True)
        last = text.strip().splitlines()[-1] if text.strip() else "error"
        self.panels.notify("Internal error", last, error=True)

    # -- tests and shutdown ------------------------------------------------------------------

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until every request is drawn, the analysis and the R-SCP plan done (tests)."""
        deadline = time.monotonic() + timeout
        if not self._wait_gizmos(timeout):
            return False
        while time.monotonic() < deadline:
            if not self.worker.wait_idle(max(deadline - time.monotonic(), 0.0)):
                return False
            if (
                not self.motion_planner.busy()
                and self.routes.busy() is None
                and not self.worker.pending()
            ):
                return True  # the plan's own poke, if any, was drawn too
            time.sleep(0.01)
        return False

    def wait_frame(self, timeout: float = 10.0) -> bool:
        """Block until every request so far (gizmo events included) is drawn."""
        deadline = time.monotonic() + timeout
        if not self._wait_gizmos(timeout):
            return False
        return self.worker.wait_frame(max(deadline - time.monotonic(), 0.0))

    def _wait_gizmos(self, timeout: float) -> bool:
        """Block until the handle's and the head target's queued events are handled."""
        deadline = time.monotonic() + timeout
        return (
            self.gizmo_events.wait(timeout)
            and self.tools.target_events.wait(max(deadline - time.monotonic(), 0.0))
            and self.goal_events.wait(max(deadline - time.monotonic(), 0.0))
        )

    def close(self) -> None:
        """Stop the threads and the device link (the server is the caller's)."""
        self.player.close()
        self.panels.commits.close()
        self.device.close()
        self.recordings.close()
        self.motion_planner.close()
        self.routes.close()
        self.goal_events.close()
        self.gizmo_events.close()
        self.tools.target_events.close()
        self.worker.stop()


def _live_scene_refusal(name: str) -> str:
    """Why no scene opens while Live runs: the robot follows the open scene."""
    return f"Cannot open {name[:80]}: the robot follows this scene in Live; turn Live off first."


def _id_of(client: Any | None) -> int | None:
    """A browser's client id (None: no browser, e.g. the server's own request)."""
    client_id = getattr(client, "client_id", None)
    return None if client_id is None else int(client_id)


def _drag_id(drag: object) -> int | None:
    """The browser a drag comes from, by its id (None: not a browser's)."""
    return drag if isinstance(drag, int) else None


def load_scene(path: str | pathlib.Path | None) -> Scene:
    """The scene at ``path``, or the app's default bundled scene (raises SceneError)."""
    from scdm.scene import app_scene_path

    return Scene.load(path if path is not None else app_scene_path())
