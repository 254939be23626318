"""The control panel: status, path editing, playback, plots, problems and files.

Panels hold GUI handles only. Their callbacks call the app's request methods
(which change the shared state and poke the worker); the worker calls
:meth:`Panels.show_frame` and :meth:`Panels.show_analysis` to write results
back. Values the worker writes into inputs would fire those inputs'
callbacks, so writes happen inside :meth:`Panels._quiet`, which the callbacks
recognise (per thread) and ignore.
"""

from __future__ import annotations

import collections
import contextlib
import math
import threading
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import viser

from scdm import ScdmError, Scene
from scdm.hardware import SteppedClock
from scdm.scene import bundled_scene_names
from scdm.scene.bounds import MAX_COORDINATE, MAX_SCENE_BYTES, decode_text

from .._markup import MAX_TEXT_CHARS, file_stem, md_text
from .._units import MM
from ..compute.frames import COLLIDING, FINE, NEAR, OVER, STATUS_NAMES, Frame
from ..compute.motion import Motion
from ..compute.player import Direction, LoopMode
from ..compute.problems import Analysis, PointProblem
from ..state.commit import Commits
from ..state.editing import Snapshot
from ..view.scene import STATUS_COLORS
from .interfaces import ExportFormat, PanelActions, StateView
from .log import MessageLog
from .plots import Plots
from .problems import ProblemList
from .props import assign

KIND_WORDS = {
    "control_angle": "control angle",
    "planning_angle": "planning angle",
    "joint_angle": "joint angle",
    "off_control_line": "no exact configuration",
}
MAX_PROBLEM_ROWS = 40
OPEN_MARK = "open: "
"""Prefix of the scene picker's entry for an open scene that is not bundled (an upload)."""
PICKER_NAME_CHARS = 60
"""Longest scene name the picker shows (an uploaded name is the uploader's text)."""


def picker_options(open_name: str) -> tuple[str, ...]:
    """The scene picker's entries: the open scene first when it is not a bundled one."""
    names = tuple(bundled_scene_names())
    if open_name in names:
        return names
    return (OPEN_MARK + open_name[:PICKER_NAME_CHARS], *names)


def _swatch(status: int) -> str:
    r, g, b = STATUS_COLORS[status]
    return f'<span style="color:rgb({r},{g},{b})">&#9632;</span>'


LEGEND = " ".join(f"{_swatch(s)} {STATUS_NAMES[s]}" for s in (FINE, NEAR, OVER, COLLIDING))


class Panels:
    """Every GUI element of the app except the controller panel.

    Args:
        server: the viser server.
        state: what the panels show (read only).
        actions: the requests their callbacks make.
        clock: time typed values' quiet on this virtual clock (:class:`Commits`).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        state: StateView,
        actions: PanelActions,
        clock: SteppedClock | None = None,
    ) -> None:
        self.server = server
        self.state = state
        self.actions = actions
        self.gui = server.gui
        self._local = threading.local()
        self.notices: collections.deque[tuple[str, str]] = collections.deque(maxlen=50)
        self.commits = Commits(
            on_error=lambda exc: self.notify(
                "Request failed", f"{type(exc).__name__}: {exc}", error=True
            ),
            clock=clock,
        )
        self.gui.configure_theme(control_width="large", show_share_button=False)
        self.status = self.gui.add_markdown("Loading the scene ...")
        tabs = self.gui.add_tab_group()
        self.path_tab = tabs.add_tab("Path")
        with self.path_tab:
            self._build_path_tab()
        with tabs.add_tab("Motion"):
            self._build_motion_tab()
        with tabs.add_tab("Plots"):
            self.plots = Plots(
                self.gui,
                server=self.server,
                guarded=self.guarded,
                quiet=self._quiet,
                seek=self._seek,
            )
        with tabs.add_tab("Problems"):
            self.problem_list = ProblemList(
                self.gui, go=actions.go_to_problem, guarded=self.guarded
            )
            self.problems = self.gui.add_markdown("Analysing the path ...")
        with tabs.add_tab("Files"):
            self._build_files_tab()
        self.device_tab = tabs.add_tab("Device")
        with tabs.add_tab("Log"):
            self.log = MessageLog(self.gui)
        self.scene_changed(state.scene)

    # -- building ----------------------------------------------------------------------------

    def _build_path_tab(self) -> None:
        gui = self.gui
        self.selected = gui.add_slider("Selected point", min=1, max=2, step=1, initial_value=1)
        # A scene's coordinate bound: no scene file may hold a point beyond it.
        self.position = gui.add_vector3(
            "Position (mm)",
            (0.0, 0.0, 0.0),
            step=1.0,
            min=(-MAX_COORDINATE, -MAX_COORDINATE, -MAX_COORDINATE),
            max=(MAX_COORDINATE, MAX_COORDINATE, MAX_COORDINATE),
        )
        self.position.precision = 3  # shown and typed to the micrometre, as scene files give it
        self.insert = gui.add_button("Insert after", icon=viser.Icon.PLUS)
        self.delete = gui.add_button("Delete point", icon=viser.Icon.TRASH)
        self.undo = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP, disabled=True)
        self.redo = gui.add_button("Redo", icon=viser.Icon.ARROW_FORWARD_UP, disabled=True)
        self.labels = gui.add_checkbox("Index labels", initial_value=False)
        self.region = gui.add_checkbox("Safety region", initial_value=True)
        with gui.add_folder("Step move (teleoperation)"):
            self.step = gui.add_number(
                "Step length (mm)", 200.0, min=1.0, max=MAX_COORDINATE, step=10.0
            )
            self.alpha = gui.add_slider("Alpha (deg)", min=-60, max=60, step=1, initial_value=0)
            self.beta = gui.add_slider("Beta (deg)", min=-60, max=60, step=1, initial_value=0)
            self.step_button = gui.add_button("Append step", icon=viser.Icon.ARROW_RIGHT)
        self.legend = gui.add_markdown(LEGEND)
        app = self.actions
        self.selected.on_update(
            self.guarded(lambda e: app.select(int(e.target.value), client=e.client))
        )
        self.position.on_update(self.guarded(self._position_edited))
        self.insert.on_click(self.guarded(lambda e: app.insert_after_selected(client=e.client)))
        self.delete.on_click(self.guarded(lambda e: app.delete_selected(client=e.client)))
        self.undo.on_click(self.guarded(lambda e: app.undo(client=e.client)))
        self.redo.on_click(self.guarded(lambda e: app.redo(client=e.client)))
        self.labels.on_update(self.guarded(self._toggle_labels))
        self.region.on_update(self.guarded(self._toggle_region))
        self.step_button.on_click(
            self.guarded(
                lambda e: app.step_move(
                    step=float(self.step.value),
                    alpha_deg=float(self.alpha.value),
                    beta_deg=float(self.beta.value),
                    client=e.client,
                )
            )
        )

    def _build_motion_tab(self) -> None:
        gui = self.gui
        self.head = gui.add_slider("Head slide (mm)", min=0.0, max=1.0, step=0.1, initial_value=0.0)
        self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
        self.focus = gui.add_button("Look at the head", icon=viser.Icon.FOCUS_2)
        self.speed = gui.add_slider("Speed (x)", min=0.1, max=5.0, step=0.1, initial_value=1.0)
        self.direction = gui.add_dropdown(
            "Direction", ("uncoil", "coil back"), initial_value="uncoil"
        )
        self.loop = gui.add_dropdown(
            "Loop", ("off", "repeat", "back and forth"), initial_value="off"
        )
        self.motion_info = gui.add_markdown("")
        self.head.on_update(self.guarded(self._head_moved))
        self.play.on_click(self.guarded(self._toggle_play))
        self.focus.on_click(self.guarded(self._look_at_head))
        self.speed.on_update(self.guarded(self._player_options))
        self.direction.on_update(self.guarded(self._player_options))
        self.loop.on_update(self.guarded(self._player_options))

    def _build_files_tab(self) -> None:
        gui = self.gui
        options = picker_options(self.state.scene.name)
        self.scene_picker = gui.add_dropdown(
            "Scene",
            options,
            initial_value=options[0] if options[0].startswith(OPEN_MARK) else self.state.scene.name,
            hint="The open scene; choose another to open one of the scenes that ship with scdm",
        )
        self.scene_picker.on_update(self.guarded(self._pick_scene))
        self.upload = gui.add_upload_button(
            "Open scene (JSON)", icon=viser.Icon.UPLOAD, mime_type="application/json"
        )
        self.save = gui.add_button("Save edited scene", icon=viser.Icon.DEVICE_FLOPPY)
        self.export_csv = gui.add_button("Export trajectory (CSV)", icon=viser.Icon.TABLE_EXPORT)
        self.export_json = gui.add_button("Export trajectory (JSON)", icon=viser.Icon.CODE)
        self.upload.on_upload(self.guarded(self._uploaded))
        self.save.on_click(self.guarded(self._save))
        self.export_csv.on_click(self.guarded(lambda e: self._export(e, "csv")))
        self.export_json.on_click(self.guarded(lambda e: self._export(e, "json")))

    # -- callbacks ---------------------------------------------------------------------------

    def guarded(self, func: Callable[[Any], None]) -> Callable[[Any], None]:
        """Wrap a callback: ignored while the worker writes values, never raises."""

        def callback(event: Any) -> None:
            if getattr(self._local, "quiet", False):
                return
            try:
                func(event)
            except Exception as exc:  # a callback must never raise into viser
                self.notify(
                    "Request failed",
                    f"{type(exc).__name__}: {exc}",
                    error=True,
                    client=getattr(event, "client", None),
                )

        return callback

    @contextlib.contextmanager
    def _quiet(self) -> Iterator[None]:
        self._local.quiet = True
        try:
            yield
        finally:
            self._local.quiet = False

    def _head_moved(self, event: Any) -> None:
        """The head slider or its box: committed by the rule of :mod:`scdm_app.state.commit`.

        A drag's values (a stream) are drawn at once in edit mode, where the
        head is no edit; a Live target is only ever a committed value.
        """
        client = getattr(event, "client_id", None)
        head = float(event.target.value)
        if client is None:
            self.actions.head_slider(head, client=-1)
            return
        cid = int(client)
        if self.commits.submit(
            "head", cid, head, lambda value: self.actions.head_slider(value, client=cid)
        ):
            self.actions.preview_head(head, client=cid)

    def _seek(self, head: float, client: int) -> None:
        self.actions.head_slider(head, client=client)

    def _position_edited(self, event: Any) -> None:
        """Position (mm): the point moves once, when the typed value commits (one undo step)."""
        index = int(self.selected.value)
        point = np.asarray(event.target.value, dtype=float)
        client = getattr(event, "client_id", None)
        browser = getattr(event, "client", None)
        if client is None:
            self.actions.move_point(index, point, client=browser)
            return
        self.commits.submit(
            "position",
            client,
            point,
            lambda value: self.actions.move_point(index, value, client=browser),
        )

    def commit_typed(self) -> None:
        """Commit the typed point position now (another request needs the path)."""
        self.commits.flush("position")

    def _toggle_labels(self, event: Any) -> None:
        self.actions.show_labels(bool(event.target.value))

    def _toggle_region(self, event: Any) -> None:
        self.actions.show_region(bool(event.target.value))

    def _look_at_head(self, event: Any) -> None:
        """Turn the clicking browser's camera (only its own) to the head (see :func:`head_view`)."""
        frame = self.state.frame
        client = event.client
        if frame is None or frame.joints is None or client is None:
            return
        look_at, position = head_view(
            frame.joints * MM,
            np.asarray(client.camera.position, dtype=float),
            np.asarray(client.camera.look_at, dtype=float),
            diameter=self.state.scene.robot.link_diameter * MM,
        )
        client.camera.look_at = tuple(look_at)
        client.camera.position = tuple(position)

    def _toggle_play(self, event: Any) -> None:
        if self.state.playing:
            self.actions.pause()
        else:
            self._player_options(None)
            self.actions.play(client=getattr(event, "client", None))
        self._show_play_button()

    def _player_options(self, _: Any) -> None:
        direction: Direction = "coil back" if self.direction.value == "coil back" else "uncoil"
        loop: LoopMode = "off"
        if self.loop.value == "repeat":
            loop = "repeat"
        elif self.loop.value == "back and forth":
            loop = "back and forth"
        self.actions.set_playback(speed=float(self.speed.value), direction=direction, loop=loop)

    def playback_stopped(self) -> None:
        """The player reached an end: show the Play button again."""
        self._show_play_button()

    def _show_play_button(self) -> None:
        playing = self.state.playing
        assign(
            self.play,
            label="Pause" if playing else "Play",
            icon=viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY,
        )

    def _uploaded(self, event: Any) -> None:
        """An uploaded scene: bounded and decoded here, parsed by the app (off the event loop).

        viser 1.1.1's client shows its own "File uploaded successfully."
        notification when the bytes have arrived, whatever the app then
        makes of them (``UploadButton.tsx``: its id is ``"upload-" +`` a
        transfer uuid made in the browser, which ``UploadedFile`` and the
        upload event do not carry), so the app can neither suppress nor
        replace it. An unusable file therefore shows that notice next to
        the app's "Cannot open ..." error; the Log tab keeps the error.
        """
        file = event.target.value
        filename = str(file.name)[:MAX_TEXT_CHARS]
        name = filename.rsplit(".", 1)[0] or "scene"
        content = file.content
        if len(content) > MAX_SCENE_BYTES:
            self.notify(
                f"Cannot open {filename}",
                f"The file has {len(content)} bytes; a scene may have at most {MAX_SCENE_BYTES}.",
                error=True,
                client=event.client,
            )
            return
        try:
            text = decode_text(content, where=filename)
        except ScdmError as exc:
            self.notify(
                f"Cannot open {filename}", str(exc.problems[0]), error=True, client=event.client
            )
            return
        if self.actions.load_scene_text(text, name=name, client=event.client):
            self.notify("Scene opened", filename, client=event.client)

    def _pick_scene(self, event: Any) -> None:
        name = str(event.target.value)[:MAX_TEXT_CHARS]
        if name.startswith(OPEN_MARK):
            return  # the open (uploaded) scene: nothing to open
        if self.actions.open_bundled(name, client=event.client):
            self.notify("Scene opened", name, client=event.client)

    def _save(self, event: Any) -> None:
        text = self.actions.scene_json()
        stem = file_stem(self.state.scene.name)
        self._download(event, f"{stem}_edited.json", text.encode("utf-8"))

    def _export(self, event: Any, fmt: ExportFormat) -> None:
        data = self.actions.export_motion(fmt)
        self._download(event, f"{file_stem(self.state.scene.name)}_trajectory.{fmt}", data)

    def _download(self, event: Any, filename: str, data: bytes) -> None:
        client = event.client
        if client is None:
            self.server.send_file_download(filename, data, save_immediately=True)
        else:
            client.send_file_download(filename, data, save_immediately=True)

    # -- output ------------------------------------------------------------------------------

    def notify(
        self, title: str, body: str, *, error: bool = False, client: Any | None = None
    ) -> None:
        """A notification for one client, or for every connected one (kept in :attr:`notices`).

        Every message is also appended to the Log tab, which stays.
        """
        self.notices.append((title, body))
        self.log.add(title, body, error=error)
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification(
                    title,
                    body,
                    color="red" if error else "blue",
                    auto_close_seconds=8.0 if error else 4.0,
                )
            except Exception:
                continue

    def scene_changed(self, scene: Scene) -> None:
        """A new scene was opened: reset the inputs that depend on it."""
        with self._quiet():
            self.step.value = float(scene.robot.link_length)
            self.alpha.value = 0
            self.beta.value = 0
            self.head.value = 0.0
            self._show_scene_name(scene)
        self.problems.content = "Analysing the path ..."
        self.problem_list.clear()
        self.motion_info.content = ""
        self.plots.clear()

    def scene_changed_back(self, scene: Scene) -> None:
        """A scene choice was refused: the picker shows the open scene again."""
        with self._quiet():
            self._show_scene_name(scene)

    def _show_scene_name(self, scene: Scene) -> None:
        """The picker names the open scene, an uploaded one included (under :meth:`_quiet`)."""
        options = picker_options(scene.name)
        value = options[0] if options[0].startswith(OPEN_MARK) else scene.name
        if tuple(self.scene_picker.options) != options:
            self.scene_picker.options = options
        if self.scene_picker.value != value:
            self.scene_picker.value = value

    def show_frame(self, frame: Frame, snap: Snapshot) -> None:
        """Write one frame's numbers into the panel."""
        k = len(frame.path)
        with self._quiet():
            assign(self.selected, max=max(k - 1, 2))
            if self.selected.value != snap.selected:
                self.selected.value = snap.selected
            x, y, z = (float(v) for v in frame.path[snap.selected])
            position = (x, y, z)
            # A value being typed is not overwritten (it is applied when it commits).
            if tuple(self.position.value) != position and not self.commits.pending("position"):
                self.position.value = position
            length = math.ceil(max(frame.path_length, 1.0) * 10.0) / 10.0  # a readable end mark
            if self.head.max != length:
                self.head.max = length
            head = round(min(snap.head, frame.path_length), 3)
            if abs(self.head.value - head) > 1e-6 and not self.commits.pending("head"):
                self.head.value = head
        assign(self.undo, disabled=not self.state.can_undo)
        assign(self.redo, disabled=not self.state.can_redo)
        assign(self.status, content=self._status_text(frame))
        self.plots.show_cursor(frame.head)
        self._show_play_button()
        motion = self.state.motion()
        if motion is not None:
            assign(self.motion_info, content=self._motion_text(motion, frame.head))

    def _status_text(self, frame: Frame) -> str:
        lines = [
            f"**{md_text(self.state.scene.name)}**: path {frame.path_length:.1f} mm, "
            f"{len(frame.path)} control points, {self.state.scene.robot.n_links} links  ",
            f"SCP {frame.scp_ms:.1f} ms per update; head at {frame.head:.1f} mm",
        ]
        if not frame.valid:
            lines.append(
                f'\n<span style="color:#d22">&#9888; {md_text(frame.problem or "")}</span>  \n'
                "showing the last valid configuration"
            )
        elif frame.limit_messages:
            worst = frame.limit_messages[0].split(": ", 1)[-1]
            more = len(frame.limit_messages) - 1
            suffix = f" (+{more} more)" if more else ""
            lines.append(f'\n<span style="color:#e07b10">{md_text(worst)}{suffix}</span>')
        if not frame.region_clear:
            hit = int(frame.obstacle_hit.sum())
            lines.append(
                f'\n<span style="color:#d22">the safety region meets {hit} obstacle(s)</span>'
            )
        return "\n".join(lines)

    def show_analysis(self, analysis: Analysis, motion: Motion | None) -> None:
        """Write the whole-path results: problems, and the plots of ``motion``."""
        self.problems.content = _problems_text(analysis)
        self.problem_list.show(analysis)
        if motion is not None:
            frame = self.state.frame
            head = frame.head if frame is not None else 0.0
            self.plots.show_motion(motion, self.state.scene, head)
            self.motion_info.content = self._motion_text(motion, head)
        elif analysis.error:
            self.motion_info.content = f"No motion: {md_text(analysis.error)}"

    def _motion_text(self, motion: Motion, head: float) -> str:
        return (
            f"{md_text(self.state.rscp_state())}  \n"
            f"Motion ({motion.source}): duration **{motion.duration:.2f} s**  \n"
            f"t = {motion.time_at(head):.2f} s at head {head:.1f} mm"
        )


def head_view(
    joints: np.ndarray, position: np.ndarray, look_at: np.ndarray, *, diameter: float
) -> tuple[np.ndarray, np.ndarray]:
    """The camera that looks at the head from where the camera is now: ``(look_at, position)``.

    The camera turns to the head along its current direction and keeps its
    distance, except that it comes closer when the head's last links would be
    small on screen (past :data:`HEAD_VIEW_SPAN` times their length) and
    backs off when it would sit inside the body (under four diameters). It
    never zooms out to frame more than the head.

    Args:
        joints: (N + 1, 3) joint points (display units), the head last.
        position: the camera's position.
        look_at: the point it looks at.
        diameter: the body's diameter (display units).
    """
    head = joints[-1]
    body = joints[max(len(joints) - 1 - HEAD_VIEW_LINKS, 0)]
    near = 4.0 * diameter
    far = max(HEAD_VIEW_SPAN * float(np.linalg.norm(head - body)), near)
    away = position - look_at
    distance = float(np.linalg.norm(away))
    if not math.isfinite(distance) or distance < 1e-9:
        away, distance = np.array([1.0, -1.0, 1.0]), far
    distance = min(max(distance, near), far)
    return head, head + away / np.linalg.norm(away) * distance


HEAD_VIEW_LINKS = 5
"""Links behind the head that "Look at the head" keeps in view."""
HEAD_VIEW_SPAN = 2.5
"""Camera distance, in lengths of those links, beyond which it comes closer."""


def _problems_text(analysis: Analysis) -> str:
    if analysis.error and analysis.motion is None and not analysis.problems:
        return f'<span style="color:#d22">&#9888; {md_text(analysis.error)}</span>'
    parts = [LEGEND, ""]
    if analysis.body_collisions:
        parts.append(
            f'<span style="color:#d22">the body meets {len(analysis.obstacle_problems)} '
            f"obstacle(s) at {analysis.body_collisions} sampled head lengths</span>\n"
        )
        parts += ["| obstacle | point | links | head (mm) |", "| --- | --- | --- | --- |"]
        for o in analysis.obstacle_problems[:MAX_PROBLEM_ROWS]:
            links = f"{o.links[0]}" if len(o.links) == 1 else f"{o.links[0]}-{o.links[-1]}"
            parts.append(
                f"| {md_text(_obstacle_name(o.name, o.obstacle))} | {o.point} | {links} | "
                f"{o.first_head:.0f}-{o.last_head:.0f} (deepest {o.depth:.0f} mm) |"
            )
        parts.append("")
    if not analysis.problems:
        parts.append("No limit is broken along the whole path.")
        return "\n".join(parts)
    parts += ["| point | problem | worst | head (mm) |", "| --- | --- | --- | --- |"]
    for p in analysis.problems[:MAX_PROBLEM_ROWS]:
        parts.append(_problem_row(p))
    if len(analysis.problems) > MAX_PROBLEM_ROWS:
        parts.append(f"\n... and {len(analysis.problems) - MAX_PROBLEM_ROWS} more")
    return "\n".join(parts)


def _obstacle_name(name: str, index: int) -> str:
    """An obstacle's name, with its index unless the name is the default ``obstacle[i]``."""
    return name if name == f"obstacle[{index}]" else f"{name} (#{index})"


def _problem_row(p: PointProblem) -> str:
    kind = md_text(KIND_WORDS.get(p.kind, p.kind))
    worst = p.worst_text or "-"
    span = (
        f"{p.first_head:.0f}"
        if math.isclose(p.first_head, p.last_head)
        else (f"{p.first_head:.0f}-{p.last_head:.0f}")
    )
    where = f" ({md_text(p.where)}{', leaving the base' if p.at_base else ''})" if p.where else ""
    return f"| {p.index} | {kind}{where} | {worst} | {span} |"


__all__ = ["Panels", "NEAR", "OVER"]
