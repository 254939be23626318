"""The controller panel: off, simulated or serial; connect, send the motion, e-stop, telemetry.

The controllers are scdm's (:mod:`scdm.hardware.sim`,
:mod:`scdm.hardware.serial`); the motion they are sent starts where the
robot is (send from anywhere: ``scdm.hardware.plan_from_current`` through
:func:`scdm_app.compute.verdict.plan_send`, checked against every cable and drum
limit when it is loaded). Beside Send a verdict says, before it is pressed,
whether that motion can be executed, or the first problem and where it is. A
poll thread reads the status and the latest telemetry ten times a second and
draws the actual robot (forward kinematics of the measured cable lengths)
beside the planned one.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import viser

from scdm import InputError, ScdmError
from scdm.errors import Problem
from scdm.hardware import Controller, SerialController, SimController, SteppedClock
from scdm.hardware.locate import locate_head
from scdm.hardware.streaming import StreamingController
from scdm.hardware.wire import (
    DEFAULT_BAUD,
    DEFAULT_TELEMETRY_EVERY,
    STANDARD_BAUDS,
    wire_status,
)
from scdm.motion import Command, Speed, Stop, Target
from scdm.safety import contact_check
from scdm.scene.bounds import MAX_COORDINATE, excerpt

from .._markup import md_text
from ..compute.verdict import (
    SAME_HEAD_MM,
    STARTABLE,
    SendRequest,
    Verdict,
    VerdictRunner,
    plan_send,
    send_refusal,
)
from ..robot.live import ClientId, LiveEnd, LiveLoop
from ..robot.session import RobotSession
from ..server.viser_compat import handle_uuid, queue_javascript
from .interfaces import Callback, DeviceHost, Notify
from .jog import Jog
from .physics import PhysicsPlots

ControllerMode = Literal["off", "simulated", "physics", "serial"]
PHYSICS = importlib.util.find_spec("mujoco") is not None
"""Whether MuJoCo is installed (``pip install 'scdm[physics]'``): the physics controller."""
CONTROLLER_MODES: tuple[ControllerMode, ...] = (
    ("off", "simulated", "physics", "serial") if PHYSICS else ("off", "simulated", "serial")
)
_UNREAD = object()
"""A ground truth not read yet this poll (None is read: not a physics controller)."""
POLL_PERIOD = 0.1
"""Seconds between status and telemetry reads."""
STOPPED_OR_RUNNING = ("running", "paused", "finished", "stopped")
"""Controller states in which the run's timing says where the robot is."""
LIVE_OFF_TEXT = (
    "Live is off. *Jog forward* / *Jog back* drive while on; Forward/Back drive for "
    "0.5 s per click (the dead man); or set a target with the head slider."
)
"""The Live folder's words when no Live session has anything to say (a new connection)."""
FIXED_ESTOP_JS = """
(() => {
  if (document.getElementById("scdm-estop")) return;
  const button = %(button)s;
  const make = () => {
    const viewer = window.__viserMutable;
    if (!document.body || !viewer || typeof viewer.sendMessage !== "function") {
      setTimeout(make, 200);
      return;
    }
    if (document.getElementById("scdm-estop")) return;
    const b = document.createElement("button");
    b.id = "scdm-estop";
    b.type = "button";
    b.textContent = "EMERGENCY STOP";
    b.setAttribute("aria-label", "EMERGENCY STOP (fixed)");
    b.title = "Stops the robot at once, from any tab (the Device tab's button does the same)";
    Object.assign(b.style, {
      position: "fixed", left: "12px", bottom: "76px", zIndex: "2147483647",
      background: "#d11", color: "#fff", font: "bold 16px sans-serif",
      padding: "12px 18px", border: "3px solid #600", borderRadius: "8px",
      cursor: "pointer", boxShadow: "0 2px 8px rgba(0,0,0,.45)",
    });
    // The same message the Device tab's button sends: one e-stop, one code path.
    b.addEventListener("click", () => viewer.sendMessage(
      { type: "GuiUpdateMessage", uuid: button, updates: { value: true } }));
    document.body.appendChild(b);
  };
  make();
})();
"""
"""A fixed EMERGENCY STOP over the 3D view, in every tab and at every scroll position.

Bottom left, above viser's axes: viser stacks its notifications from the top left, and
an e-stop there hid their titles (a refusal's reason among them).

viser's panel scrolls and its tabs hide their contents, so the Device tab's
button is not always at hand; this one presses it (viser has no fixed control).
"""
SEND_RANGES = ("whole path", "to the Send target")
"""Where a Send ends: the path's end, or the Send target (its own control, not the slider)."""


class DevicePanel:
    """GUI and poll thread of the controller connection.

    Args:
        server: the viser server.
        host: the app, as far as the panel needs it (edited scene, head, view).
        tab: the GUI container the panel is built in.
        notify: shows a notification.
        guarded: wraps a GUI callback so that it never raises.
        allowed_ports: port name patterns the operator allowed besides device
            paths (:mod:`scdm.hardware.ports`); the port box is client input.
        log: appends an entry (title, body) to the Log without a notification.
        robot: the robot session the panel draws and commands (default: a new one).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        host: DeviceHost,
        tab: contextlib.AbstractContextManager[Any],
        notify: Notify,
        guarded: Callable[[Callback], Callback],
        allowed_ports: tuple[str, ...] = (),
        log: Callable[[str, str], None] | None = None,
        robot: RobotSession | None = None,
    ) -> None:
        self.host = host
        self._log = log
        self.allowed_ports = allowed_ports
        self.notify = notify
        self.guarded = guarded
        self.gui = server.gui
        self._server = server
        self._joining = threading.Lock()
        self.robot = RobotSession() if robot is None else robot
        # The simulated controller's pace: the wall clock (None), or a stepped clock that a
        # driver (a test, a script) moves period by period.
        self.simulated_clock: SteppedClock | None = None
        self._stop = threading.Event()
        self._last_text = ""
        # The server puts a watcher's input back (its callback runs on the writing thread,
        # synchronously): not a request. Per thread, so another browser's update is never lost.
        self._snap_local = threading.local()
        self._verdict: Verdict | None = None
        self._verdict_inputs: tuple[object, ...] | None = None  # what was judged last
        self._verdict_seen: tuple[object, ...] | None = None  # what the last poll saw
        self._polls = 0
        # Told of every connection (the controller) and disconnection (None), in that order.
        self.connection_listeners: list[Callable[[Controller | None], None]] = []
        self._wire_inputs: tuple[object, ...] | None = None  # what the line text describes
        self._verdicts = VerdictRunner(self._show_verdict, on_error=self._verdict_error)
        self.jog = Jog(
            lambda command, client: self.live_command(command, client),
            lambda: float(self.robot.settings["speed"]),  # the holder's, never a watcher's
            self._jog_refused,
        )
        server.on_client_disconnect(self._client_gone)
        with tab:
            self._build()
        server.on_client_connect(self._client_joined)
        self._thread = threading.Thread(target=self._poll, name="scdm-app-device", daemon=True)
        self._thread.start()

    def _build(self) -> None:
        gui = self.gui
        self.mode = gui.add_dropdown("Controller", CONTROLLER_MODES, initial_value="off")
        self.port = gui.add_text("Serial port", "/dev/ttyUSB0", visible=False)
        # A list of the standard rates, not a number box: nothing else can be chosen (a typed
        # 300-digit number was kept and rebroadcast by viser, see scdm_app.server.guard).
        self.baud = gui.add_dropdown(
            "Baud",
            tuple(str(b) for b in STANDARD_BAUDS),
            initial_value=str(DEFAULT_BAUD),
            visible=False,
        )
        self.wire = gui.add_markdown("", visible=False)  # the line's use at that baud
        self.connect = gui.add_button("Connect", icon=viser.Icon.PLUG_CONNECTED, disabled=True)
        self.range = gui.add_dropdown(
            "Send", SEND_RANGES, initial_value=SEND_RANGES[0], hint="Where a Send ends"
        )
        # The Send target is its own control: the head slider is the playback cursor, which
        # a run and Play move, so it cannot also say where the robot is to go.
        self.send_target = gui.add_number(
            "Send target (mm)",
            initial_value=0.0,
            min=0.0,
            max=MAX_COORDINATE,
            step=0.1,
            visible=False,
            hint="The head sliding length a Send to the Send target ends at",
        )
        self.target_from_head = gui.add_button(
            "Send target = head slider", icon=viser.Icon.ARROW_DOWN, visible=False
        )
        self.send = gui.add_button("Send trajectory", icon=viser.Icon.SEND, disabled=True)
        self.verdict = gui.add_markdown("Checking what Send would send ...")
        self.goto = gui.add_button(
            "Go to the problem",
            icon=viser.Icon.FOCUS_2,
            visible=False,
            hint="Set the head slider where the problem starts and select its control point",
        )
        self.stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, disabled=True)
        self.estop = gui.add_button("EMERGENCY STOP", color="red", icon=viser.Icon.ALERT_OCTAGON)
        queue_javascript(gui, FIXED_ESTOP_JS % {"button": json.dumps(handle_uuid(self.estop))})
        self.reset = gui.add_button("Reset", icon=viser.Icon.REFRESH, disabled=True)
        self.show_actual = gui.add_checkbox("Show actual robot", initial_value=True)
        self.follow = gui.add_checkbox(
            "Planned robot follows the run",
            initial_value=True,
            hint="During a run, move the head slider to the sample the device is at",
        )
        self.live_folder = gui.add_folder("Live (the robot follows you)")
        with self.live_folder:
            self.live = gui.add_checkbox(
                "Live",
                initial_value=False,
                disabled=True,
                hint="Stream the online follower to the controller: the head slider is the "
                "target; forward/back drive at the chosen speed",
            )
            self.take = gui.add_button("Take control", icon=viser.Icon.HAND_GRAB, disabled=True)
            self.take_over_button = gui.add_button(
                "Take over (emergency)",
                icon=viser.Icon.ALERT_TRIANGLE,
                color="orange",
                disabled=True,
                hint="Take control from the browser that holds it, without its release: the "
                "robot stops first, and the Log and every browser are told who took it",
            )
            self.release = gui.add_button(
                "Release control", icon=viser.Icon.HAND_STOP, disabled=True
            )
            self.live_speed = gui.add_slider(
                "Speed (of max)", min=0.05, max=1.0, step=0.05, initial_value=0.5
            )
            self.forward = gui.add_button(
                "Forward", icon=viser.Icon.PLAYER_TRACK_NEXT, disabled=True
            )
            self.back = gui.add_button("Back", icon=viser.Icon.PLAYER_TRACK_PREV, disabled=True)
            self.live_stop = gui.add_button(
                "Stop motion", icon=viser.Icon.PLAYER_PAUSE, disabled=True
            )
            self.live_info = gui.add_markdown(LIVE_OFF_TEXT)
        self.info = gui.add_markdown("Controller off.")
        self.physics_plots = PhysicsPlots(gui)
        guarded = self.guarded
        self.live.on_update(guarded(self._toggle_live))
        self.take.on_click(guarded(self._take))
        self.take_over_button.on_click(guarded(self._take_over))
        self.release.on_click(guarded(self._release))
        self.forward.on_click(guarded(lambda e: self._speed(e, 1.0)))
        self.back.on_click(guarded(lambda e: self._speed(e, -1.0)))
        self.live_stop.on_click(guarded(lambda e: self._live_command(e, Stop())))
        self.robot.settings = {
            "mode": self.mode.value,
            "port": self.port.value,
            "baud": self.baud.value,
            "speed": self.live_speed.value,
            "Send range": self.range.value,
            "Send target": self.send_target.value,
        }
        self.mode.on_update(guarded(self._mode_changed))
        self.port.on_update(guarded(lambda e: self._setting(e, "port", self.port)))
        self.baud.on_update(guarded(lambda e: self._setting(e, "baud", self.baud)))
        self.live_speed.on_update(guarded(lambda e: self._setting(e, "speed", self.live_speed)))
        self.range.on_update(guarded(self._range_changed))
        self.send_target.on_update(
            guarded(lambda e: self._setting(e, "Send target", self.send_target))
        )
        self.target_from_head.on_click(guarded(self._target_from_head))
        self.connect.on_click(guarded(self._toggle_connect))
        self.send.on_click(guarded(self._send))
        self.goto.on_click(guarded(self._go_to_problem))
        self.stop.on_click(guarded(lambda _: self._call("stop")))
        self.estop.on_click(guarded(self._estop))
        self.reset.on_click(guarded(self._reset))
        self.show_actual.on_update(guarded(lambda _: self._draw_actual(None)))

    # -- control -----------------------------------------------------------------------------

    def _refused(self, refusal: str | None, event: Any) -> bool:
        """Tell the browser of ``event`` why it was refused; True when it was."""
        if refusal is None:
            return False
        self.notify("Watching", refusal, error=True, client=getattr(event, "client", None))
        return True

    def shared_settings(self) -> dict[str, Any]:
        """The inputs every browser shares and the holder alone sets, by name (see the guard)."""
        return {
            "controller": self.mode,
            "port": self.port,
            "baud": self.baud,
            "speed": self.live_speed,
            "Send range": self.range,
            "Send target": self.send_target,
        }

    def _snapping(self) -> bool:
        return bool(getattr(self._snap_local, "on", False))

    def _snap(self, handle: Any, value: Any) -> None:
        """Put a shared input back to the holder's value (its callback ignores this write)."""
        self._snap_local.on = True
        try:
            handle.value = value
        finally:
            self._snap_local.on = False

    def _setting(self, event: Any, name: str, handle: Any) -> None:
        """A shared setting (port, baud, Live speed): the holder's to change, else it snaps back."""
        if self._snapping():
            return
        refusal = self.robot.control_refusal(_client_id(event), f"change the {name}")
        if self._refused(refusal, event):
            self._snap(handle, self.robot.settings[name])
            return
        self.robot.settings[name] = handle.value

    # -- callbacks ---------------------------------------------------------------------------

    def _mode_changed(self, event: Any) -> None:
        if self._snapping():
            return
        with self.robot.lock:
            connected = self.robot.controller is not None
            if not connected:
                self.robot.forget_pose()  # another controller is another robot
        if connected:  # the connected controller stays what it is until it is disconnected
            refusal = self.robot.control_refusal(_client_id(event), "choose another controller")
            self._refused(refusal or "Disconnect the controller first.", event)
            self._snap(self.mode, self.robot.settings["mode"])
            return
        self.robot.settings["mode"] = self.mode.value
        serial = self.mode.value == "serial"
        self.port.visible = serial
        self.baud.visible = serial
        self.wire.visible = serial and bool(self.wire.content)
        with self.robot.lock:
            connected = self.robot.controller is not None
        self.connect.disabled = self.mode.value == "off" and not connected

    def _make_controller(self) -> Controller:
        """The chosen controller; it refuses (before anything moves) a robot beyond its start
        tolerance of a plan's first sample, or an approach there through an obstacle."""
        if self.mode.value == "serial":
            return SerialController(
                port=str(self.port.value),
                baudrate=self.baudrate(),
                allowed_ports=self.allowed_ports,
                approach_check=self._approach_check,
            )
        clock = self.simulated_clock
        options = {
            "realtime": clock is None,
            "clock": clock,
            "approach_check": self._approach_check,
        }
        if self.mode.value == "physics":
            # The body of the scene open now, with its obstacles, in MuJoCo: the drawn robot is
            # then the physical one (sag, slack, contact), not the one the encoders imply.
            from scdm.physics import PhysicsController

            return PhysicsController(scene=self.host.edited_scene(), **options)
        return SimController(**options)

    def baudrate(self) -> int:
        """The chosen baud rate, one of :data:`scdm.hardware.wire.STANDARD_BAUDS`.

        Raises:
            InputError: the box holds anything else (the field is ``Baud``).
        """
        value = self.baud.value
        text = str(value).strip()
        baud = int(text) if text.isdigit() and len(text) <= 8 else 0
        if baud not in STANDARD_BAUDS:
            rates = ", ".join(str(b) for b in STANDARD_BAUDS)
            raise InputError(Problem("Baud", f"{excerpt(text)} is not a standard rate ({rates})"))
        return baud

    def _approach_check(self, joints: np.ndarray) -> str | None:
        """The controller's check of its approach move: the obstacles of the scene sent."""
        with self.robot.lock:
            scene = self.robot.moving_in
        if scene is None:
            return None
        return contact_check(scene.obstacles, diameter=scene.robot.link_diameter)(joints)

    def _toggle_connect(self, event: Any) -> None:
        with self.robot.lock:
            controller = self.robot.controller
        if controller is not None:
            if not self._refused(
                self.robot.control_refusal(_client_id(event), "disconnect"), event
            ):
                self.disconnect()
            return
        if self.mode.value == "off":
            return
        try:
            controller = self._make_controller()
            controller.connect()
        except ScdmError as exc:
            self.notify("Cannot connect", _problems(exc), error=True)
            return
        with self.robot.lock:
            self.robot.forget_pose()  # this robot is found where it is, never where another was
            self.robot.relocate = False
        where = self._locate(controller)
        with self.robot.lock:
            self.robot.controller = controller
            self.robot.holder_id = _client_id(event)  # who connected it controls it
            self.robot.where, self.robot.commanded = where, False
            self._last_text = ""  # the poll thread writes this connection's state next
            mode = md_text(str(self.mode.value))
            self.info.content = f"Connected ({mode}); reading its state ..."
        self._buttons(connected=True)
        for listener in self.connection_listeners:
            listener(controller)

    def _locate(self, controller: Controller) -> str:
        """Where the newly connected robot is: its measured pose located on the path.

        Sends and Live start from there (never by a silent return to L_H = 0).
        A pose that fits no head length, or several, keeps the last known one
        and says so: the first move then approaches the plan's first sample
        from the measured pose within the controller's limits.
        """
        if not isinstance(controller, StreamingController):
            return ""
        try:
            positions = controller.measured_positions()
            if positions is None:
                return "Robot: no measured pose yet; its first target sets it."
            estimate = locate_head(self.host.edited_scene(), positions)
        except ScdmError as exc:
            with self.robot.lock:
                head = self.robot.head
            return (
                f"Robot not located: {_problems(exc)}. Sends start from {head:.1f} mm, "
                "approached from the measured pose."
            )
        with self.robot.lock:
            self.robot.head = estimate.head_length
        return (
            f"Robot located at head {estimate.head_length:.1f} mm "
            f"(measured pose within {estimate.error:.2f} mm)."
        )

    def disconnect(self) -> None:
        """Close the controller (braking and holding any run) and forget it."""
        with self.robot.lock:
            live, self.robot.live = self.robot.live, None
        if live is not None:
            live.finish()
            live.join(5.0)
        with self.robot.lock:
            controller, self.robot.controller = self.robot.controller, None
            self.robot.holder_id = None
            self.robot.forget_pose()
            self.robot.relocate = False
        if controller is not None:
            controller.close()
            for listener in self.connection_listeners:
                listener(None)
        self._buttons(connected=False)
        self.host.show_actual(None)
        self.host.show_contacts(None)
        self.physics_plots.clear()
        with self.robot.lock:
            if self.robot.controller is None:  # not reconnected meanwhile
                self._last_text = ""
                self.info.content = "Disconnected."

    def _buttons(self, *, connected: bool) -> None:
        self.live_info.content = LIVE_OFF_TEXT  # a new connection, or none: no old session's words
        self.connect.label = "Disconnect" if connected else "Connect"
        self.connect.disabled = not connected and self.mode.value == "off"
        self.mode.disabled = connected
        self.send.disabled = not connected
        self.stop.disabled = not connected
        self.reset.disabled = not connected
        self.live.disabled = not connected
        if not connected:
            with self._quiet_live():
                self.live.value = False
        self.take.disabled = self.release.disabled = not connected
        self.take_over_button.disabled = not connected
        if not connected:
            self._drive_buttons(live=False)

    def _send(self, event: Any) -> None:
        """Send the plan from where the robot is to the chosen end (send from anywhere).

        The robot's head length is where the last run or Live session left it;
        the controller approaches the first sample within its limits.
        """
        with self.robot.lock:
            controller = self.robot.controller
            live = self.robot.live
            start = self.robot.head
        if controller is None:
            return
        if self._refused(self.robot.control_refusal(_client_id(event), "send"), event):
            return
        if live is not None:
            self.notify("Send", "Turn Live off first.", error=True, client=event.client)
            return
        scene = self.host.edited_scene()
        try:
            sent = plan_send(scene, start=start, stop=self._send_stop())
            if abs(sent.stop - sent.start) <= SAME_HEAD_MM:
                self.notify("Send", f"The robot is at {sent.stop:.1f} mm already.", error=True)
                return
            refusal = send_refusal(sent, scene)
            if refusal is not None:
                raise refusal
            controller.load(sent.controller)
            self.robot.timing = self._run_timing(sent.trajectory.t, sent.trajectory.head_lengths)
            with self.robot.lock:
                self.robot.moving_in = scene  # its approach is checked against these obstacles
                self.robot.commanded = True
            controller.start()
            self.robot.follow_end = True
        except ScdmError as exc:
            text = _problems(exc)
            self.notify("Trajectory refused", text, error=True)
            self.verdict.content = _verdict_markup(False, "Refused: " + text.replace("\n", "; "))
            self._verdicts.forget()  # judged again when anything changes

    def _send_stop(self) -> float | None:
        """The chosen end: None for the path's end, else the Send target within the path (mm)."""
        settings = self.robot.settings  # the holder's, never a watcher's
        if settings["Send range"] == SEND_RANGES[0]:
            return None
        return min(float(settings["Send target"]), float(self.host.path_length()))

    def _range_changed(self, event: Any) -> None:
        self._setting(event, "Send range", self.range)
        to_target = self.robot.settings["Send range"] != SEND_RANGES[0]
        self.send_target.visible = self.target_from_head.visible = to_target

    def _target_from_head(self, event: Any) -> None:
        """Copy the head slider into the Send target (the holder's choice, at its click)."""
        if self._refused(
            self.robot.control_refusal(_client_id(event), "set the Send target"), event
        ):
            return
        head = round(float(self.host.head), 1)
        self._snap(self.send_target, head)  # the server's own write: stored here, not refused
        self.robot.settings["Send target"] = head

    @staticmethod
    def _run_timing(t: np.ndarray, heads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sample times and head lengths of the plan sent (to follow the run on screen)."""
        return np.asarray(t, dtype=float), np.asarray(heads, dtype=float)

    # -- the verdict beside Send -------------------------------------------------------------

    def _ask_verdict(self, controller: Controller | None) -> None:
        """Ask for a verdict when what Send would send changed (poll thread; cheap)."""
        key = self.host.path_key()
        if key is None:
            return  # a drag is in progress: judged when it ends
        with self.robot.lock:
            start, live = self.robot.head, self.robot.live is not None
        status = None if controller is None else controller.status()
        state = None if status is None else status.state
        reason = "" if status is None else status.reason or ""
        stop = self._send_stop()
        inputs: tuple[object, ...] = (key, round(start, 6), stop, state, live)
        if state is not None and state not in STARTABLE:
            inputs = (state, reason, live)  # nothing can be sent: the path and ends do not count
        seen, self._verdict_seen = self._verdict_seen, inputs
        if inputs == self._verdict_inputs or inputs != seen:
            return  # judged already, or still changing (a scrubbed slider): judge it at rest
        self._verdict_inputs = inputs
        try:
            scene = self.host.edited_scene()
        except ScdmError as exc:
            self._show_verdict(Verdict(False, False, f"Cannot plan: {_problems(exc)}"), None)
            return
        self._verdicts.request(SendRequest(scene, start, stop, state, live, reason))

    def _show_wire(self) -> None:
        """The serial line's use for the scene's robot at the chosen baud (poll thread; cheap).

        The serial controller refuses a plan whose worst period would take more
        than 70 % of the line (scdm.hardware.wire); this says so before Send.
        """
        key = self.host.path_key()
        serial = self.mode.value == "serial"
        try:
            baud = self.baudrate()
        except InputError as exc:
            self.wire.content = f"Line: {md_text(exc.problems[0])}"
            return
        inputs = (serial, baud, key)
        if key is None or inputs == self._wire_inputs:
            return  # a drag is in progress, or nothing changed
        self._wire_inputs = inputs
        try:
            scene = self.host.edited_scene()
        except ScdmError:
            return  # an unusable path: the verdict says why
        status = wire_status(
            n_links=scene.robot.n_links,
            baud=baud,
            period=scene.limits.period,
            telemetry_every=DEFAULT_TELEMETRY_EVERY,
        )
        self.wire.content = f"Line: {md_text(status, limit=600)}"
        self.wire.visible = serial

    def scene_changed(self) -> None:
        """Another scene was opened (the worker, inside its atomic update).

        The verdict shown, and one being judged, answer the old scene: both
        are dropped at once, so the new scene never shows the old one's.
        """
        self._verdicts.forget()
        self._verdict = None
        self.verdict.content = "Checking what Send would send ..."
        self.goto.visible = False
        self.robot.scene_changed()

    def _locate_again(self, controller: Controller | None) -> None:
        """After a scene change, find the connected robot on the new path (poll thread)."""
        with self.robot.lock:
            if (
                not self.robot.relocate
                or controller is None
                or self.robot.controller is not controller
            ):
                return
            self.robot.relocate = False
        use_scene = getattr(controller, "use_scene", None)
        if use_scene is not None:  # the physics simulates the new scene's body and obstacles
            try:
                use_scene(self.host.edited_scene())
            except ScdmError as exc:
                self.notify("Physics keeps the last scene", _problems(exc), error=True)
        where = self._locate(controller)
        with self.robot.lock:
            if self.robot.controller is controller:
                self.robot.where, self.robot.commanded = where, False
                self._last_text = ""

    def _show_verdict(self, verdict: Verdict, _: SendRequest | None) -> None:
        self._verdict = verdict
        self.verdict.content = _verdict_markup(verdict.executable, verdict.text)
        located = verdict.head is not None or verdict.point is not None
        if self.goto.visible != located:
            self.goto.visible = located

    def _verdict_error(self, text: str) -> None:
        last = text.strip().splitlines()[-1] if text.strip() else "error"
        self.verdict.content = _verdict_markup(False, f"Cannot judge the send: {last}")

    def _go_to_problem(self, event: Any) -> None:
        verdict = self._verdict
        if verdict is not None:
            self.host.go_to_problem(
                head=verdict.head,
                point=verdict.point,
                obstacle=verdict.obstacle,
                client=getattr(event, "client", None),
            )

    @property
    def verdict_now(self) -> Verdict | None:
        """The verdict shown beside Send (None before the first)."""
        return self._verdict

    def wait_verdict(self, timeout: float = 30.0) -> bool:
        """Block until the verdict answers the state now (tests): polls at rest, then judged."""
        deadline = time.monotonic() + timeout
        first = self._polls
        while time.monotonic() < deadline:
            time.sleep(POLL_PERIOD / 2)
            if self._polls < first + 3 or self._verdict_seen != self._verdict_inputs:
                continue
            if self._verdicts.wait_idle(max(deadline - time.monotonic(), 0.0)):
                return self._verdict is not None
        return False

    def _braked(self, why: str) -> None:
        """The dead man braked Live: into the Log only (a click jog ends this way each time)."""
        if self._log is not None:
            self._log("Dead man", f"Live braked to rest: {why}.")

    def _estop(self, event: Any) -> None:
        # Anyone may stop the robot, control or not; the live loop ends when its stream is refused.
        with self.robot.lock:
            controller = self.robot.controller
        self.host.pause()
        who = _who(event)
        if controller is None:
            self.notify("E-stop", f"Pressed by {who}; no controller is connected.")
            return
        controller.emergency_stop(f"emergency stop pressed in the app by {who}")
        # Every browser is told, and the Log keeps it (notify appends there).
        self.notify("EMERGENCY STOP", f"Pressed by {who}: the robot is stopped.", error=True)

    def _reset(self, event: Any) -> None:
        if not self._refused(self.robot.control_refusal(_client_id(event), "reset"), event):
            self._call("reset")
            if self.live_loop is None:
                self.live_info.content = LIVE_OFF_TEXT  # the end it told of is cleared

    def _call(self, action: str) -> None:
        with self.robot.lock:
            controller = self.robot.controller
        if controller is None:
            return
        try:
            getattr(controller, action)()
        except ScdmError as exc:
            self.notify(f"Cannot {action}", _problems(exc), error=True)

    # -- live mode -----------------------------------------------------------------------------

    @contextlib.contextmanager
    def _quiet_live(self) -> Any:
        self._live_quiet = True
        try:
            yield
        finally:
            self._live_quiet = False

    def _toggle_live(self, event: Any) -> None:
        if getattr(self, "_live_quiet", False):
            return
        client = client_of(event)
        message = self.start_live(client) if self.live.value else self.stop_live(client)
        if message is not None:
            with self._quiet_live():
                self.live.value = not self.live.value
            self.notify("Live", message, error=True, client=event.client)

    def start_live(self, client: ClientId) -> str | None:
        """Turn Live on for ``client`` (it takes control); the refusal message, or None.

        The robot starts from where it is: where connecting located it (its
        measured pose on the path), or the end of the last run or Live session.
        """
        # The app's lock too, from reading the scene until the loop is published: an edit is
        # then either in the scene the loop starts on, or made after and handed to the loop.
        with self.robot.lock, self.host.lock:
            controller, live = self.robot.controller, self.robot.live
            if controller is None:
                return "Connect a controller first."
            if live is not None:
                return None
            if self.robot.holder_id not in (None, client) and client is not None:
                return f"browser {self.robot.holder_id} controls the robot; you are watching"
            if not isinstance(controller, StreamingController):
                return "This controller cannot stream."
            if self.host.scene_pending():
                return "Another scene is opening; turn Live on once it is shown."
            state = controller.status().state
            if state not in ("idle", "finished", "stopped"):
                return f"The controller is {state}; stop or reset it first."
            scene = self.host.edited_scene()
            self.robot.moving_in = scene  # the first target's approach is checked against it
            self.robot.commanded = True
            self.robot.live_ended = None
            self.robot.timing = None  # the streamed run has no plan to follow on screen
            self.robot.live = LiveLoop(
                controller,
                scene,
                head_length=min(self.robot.head, float(self.host.path_length())),
                owner=client,
                on_end=self._live_end,
                on_brake=self._braked,
            )
        self.host.pause()
        self.send.disabled = True
        self._drive_buttons(live=True)
        return None

    def _drive_buttons(self, *, live: bool) -> None:
        """Forward, Back and Stop motion act only on a Live follower: disabled without one."""
        self.forward.disabled = self.back.disabled = self.live_stop.disabled = not live

    def stop_live(self, client: ClientId) -> str | None:
        """Turn Live off (the robot brakes to rest first); only the holder may (None if done)."""
        with self.robot.lock:
            live = self.robot.live
        if live is None:
            return None
        if live.owner not in (None, client):
            return f"browser {live.owner} holds control; you are watching"
        live.finish()
        return None

    def _live_end(self, end: LiveEnd, error: str | None) -> None:
        """The loop ended (on its thread): remember where the robot is and tell the poll thread."""
        with self.robot.lock:
            live, self.robot.live = self.robot.live, None
            if live is not None:
                self.robot.head = live.head_length()
                self.robot.holder_id = live.owner  # control goes on with the connection
            self.robot.live_ended = (end, error)

    def _take(self, event: Any) -> None:
        self._report(self.take_control(client_of(event)), event)

    def _release(self, event: Any) -> None:
        client = client_of(event)
        refusal: str | None = None
        with self.robot.lock:
            live = self.robot.live
            if live is None:
                if self.robot.holder_id not in (None, client):
                    refusal = f"browser {self.robot.holder_id} holds control; you are watching"
                else:
                    self.robot.holder_id = None
        self._report(refusal if live is None else live.release(client), event)

    def _take_over(self, event: Any) -> None:
        self._report(self.take_over(client_of(event)), event)

    def take_over(self, client: ClientId) -> str | None:
        """Emergency hand-over to ``client``: the robot stops, then ``client`` holds control.

        Unlike :meth:`take_control` it needs no release: it is for the holder
        who walked away or whose browser froze. A run (Send) is stopped and a
        Live motion brakes to rest; every browser and the Log are told who
        took control from whom. The refusal message, or None.
        """
        with self.robot.lock:
            controller, live = self.robot.controller, self.robot.live
            if controller is None:
                return "Connect a controller first."
            before = None if live is not None else self.robot.holder_id
            if live is None:
                self.robot.holder_id = client
        if live is not None:
            before = live.take_over(client)
        elif before not in (None, client):
            try:
                controller.stop()
            except ScdmError as exc:
                self.notify("Cannot stop", _problems(exc), error=True)
        if before in (None, client):
            return None
        # Every browser is told, and the Log keeps it (notify appends there).
        self.notify(
            "Control taken over",
            f"Browser {client} took control of the robot from browser {before}; "
            "the robot was stopped.",
            error=True,
        )
        return None

    def take_control(self, client: ClientId) -> str | None:
        """``client`` takes control of Live mode; the refusal message, or None."""
        with self.robot.lock:
            live = self.robot.live
        if live is None:
            with self.robot.lock:
                if self.robot.controller is None:
                    return "Connect a controller first."
                if self.robot.holder_id not in (None, client):
                    return f"browser {self.robot.holder_id} holds control; it must release it first"
                self.robot.holder_id = client
            return None
        return live.take_control(client)

    def live_command(self, command: Command, client: ClientId) -> str | None:
        """The operator's latest Live command; the refusal message, or None."""
        with self.robot.lock:
            live, controller = self.robot.live, self.robot.controller
        if live is None:
            return "Live is off."
        refusal = live.command(command, client=client)
        if refusal is None and isinstance(controller, StreamingController):
            controller.note_command(repr(command), source=f"browser {client}")
        return refusal

    @property
    def live_loop(self) -> LiveLoop | None:
        """The running Live loop, if any."""
        with self.robot.lock:
            return self.robot.live

    def live_target(self, head: float, client: ClientId) -> str | None:
        """The head slider in Live mode: a target for the follower."""
        return self.live_command(Target(head), client)

    def _speed(self, event: Any, sign: float) -> None:
        # The holder's own speed, never a watcher's slider value; a browser's: checked by the loop
        fraction = float(self.robot.settings["speed"])
        self._live_command(event, Speed(sign * fraction))

    def _live_command(self, event: Any, command: Command) -> None:
        self._report(self.live_command(command, client_of(event)), event)

    def _report(self, refusal: str | None, event: Any) -> None:
        if refusal is not None:
            self.notify("Live", refusal, error=True, client=event.client)

    def _client_joined(self, client: Any) -> None:
        """A browser connected: its own jog switches, in the Live folder."""
        with self._joining, self.live_folder:  # one `with` of a folder at a time
            self.jog.add_browser(client, self.guarded)

    def _jog_refused(self, client_id: int, reason: str) -> None:
        client = self._server.get_clients().get(client_id)
        self.notify("Jog", reason, error=True, client=client)

    def _client_gone(self, client: Any) -> None:
        self.jog.remove_browser(int(client.client_id))
        with self.robot.lock:
            live = self.robot.live
            if self.robot.holder_id == int(client.client_id):
                self.robot.holder_id = None
        if live is not None:
            live.client_gone(int(client.client_id))

    def _show_live(self, live: LiveLoop, *, found: object = _UNREAD) -> None:
        view = live.view()
        while live.refusals:
            reason, followed = live.refusals.popleft()
            self.host.live_refused(reason, followed)
        sample, telemetry = view.sample, view.telemetry
        holder = "nobody (braked)" if view.owner is None else f"browser {view.owner}"
        lines = [f"**Live** - control: {md_text(holder)}; command: {md_text(view.command)}"]
        if sample is not None:
            lines.append(
                f"head {sample.head_length:.1f} mm at {sample.head_speed:+.1f} mm/s "
                f"({md_text(sample.state)})"
            )
        if telemetry is not None:
            lines.append(
                f"tracking error {telemetry.tracking_error:.2f} mm, "
                f"head error {telemetry.tip_error:.2f} mm"
            )
        if view.span is not None:
            low, high = view.span
            lines.append(f"keeps to {low:.1f} - {high:.1f} mm (the body clear of the obstacles)")
        if view.periods is not None:
            lines.append(md_text(f"periods: {view.periods}"))
        text = "  \n".join(lines)
        if text != self.live_info.content:
            self.live_info.content = text
        if telemetry is not None:
            self._draw_actual(telemetry.joints, found=found)
        if sample is not None and self.follow.value:
            self.host.set_head(sample.head_length)

    def _show_live_end(self) -> None:
        with self.robot.lock:
            ended, self.robot.live_ended = self.robot.live_ended, None
        if ended is None:
            return
        end, error = ended
        with self._quiet_live():
            self.live.value = False
        with self.robot.lock:
            connected = self.robot.controller is not None
        self.send.disabled = not connected
        self._drive_buttons(live=False)
        self.jog.stop_all()
        word = {"released": "Live off", "estop": "Live ended: e-stop", "fault": "Live ended"}
        body = f"{word.get(end, 'Live ended')}; the robot is at {self.robot.head:.1f} mm."
        self.live_info.content = md_text(body + (f" {error}" if error else ""))
        if error:
            self.notify("Live ended", error, error=True)

    # -- polling -----------------------------------------------------------------------------

    def _poll(self) -> None:
        while not self._stop.wait(POLL_PERIOD):
            with self.robot.lock:
                controller = self.robot.controller
            try:
                self._show_live_end()
                self._locate_again(controller)
                self._ask_verdict(controller)
                self._show_wire()
                self._polls += 1
                if controller is None:
                    continue
                self._show(controller)
            except Exception as exc:
                with self.robot.lock:
                    if controller is not None and self.robot.controller is controller:
                        self._last_text = ""
                        self.info.content = (
                            f"Telemetry error: {md_text(f'{type(exc).__name__}: {exc}')}"
                        )

    def _show(self, controller: Controller) -> None:
        status = controller.status()
        telemetry = controller.telemetry()
        reason = f" ({md_text(status.reason)})" if status.reason else ""
        lines = [f"**State:** {md_text(status.state)}{reason}"]
        where = self._where_now()
        if where:
            lines.append(md_text(where))
        if status.n_targets:
            lines.append(
                f"targets {status.targets_acked}/{status.n_targets} acknowledged, "
                f"{len(status.not_delivered)} not delivered, {status.not_sent} not sent  \n"
                f"frames {status.frames_sent} sent, {status.frames_acked} acked, "
                f"{status.retries} retried"
            )
            periods = controller.period_stats()
            if periods is not None:
                lines.append(md_text(f"periods: {periods}"))
        if telemetry is not None:
            lines.append(
                f"t = {telemetry.time:.2f} s: tracking error {telemetry.tracking_error:.2f} mm, "
                f"head error {telemetry.tip_error:.2f} mm, drum {telemetry.drum_angle:.3f} rad"
            )
        found = ground_truth_of(controller)
        if found is not None:
            lines.append(md_text(physical_summary(*found)))
            self.physics_plots.add(*found)
        text = "\n\n".join(lines)
        with self.robot.lock:  # only the current connection's state, never a closed one's
            if text != self._last_text and self.robot.controller is controller:
                self.info.content = text
                self._last_text = text
        with self.robot.lock:
            live = self.robot.live
        if live is not None:
            self._show_live(live, found=found)
            return
        self._draw_actual(None if telemetry is None else telemetry.joints, found=found)
        with self.robot.lock:
            timing = self.robot.timing if self.robot.controller is controller else None
        if timing is not None and telemetry is not None:
            head = float(np.interp(telemetry.time, timing[0], timing[1]))
            with self.robot.lock:  # never into the next connection's (or scene's) pose
                if status.state in STOPPED_OR_RUNNING and self.robot.timing is timing:
                    self.robot.head = head
            if self.follow.value and status.state in ("running", "paused"):
                self.host.set_head(head)
            elif (
                self.follow.value
                and self.robot.follow_end
                and status.state in ("finished", "stopped")
            ):
                self.robot.follow_end = False  # once: the slider shows where the run ended
                self.host.set_head(head)

    def _where_now(self) -> str:
        """Where the robot is, in words: as located, or as the last run or Live left it."""
        live = self.live_loop
        if live is not None:
            return f"Robot at head {live.head_length():.1f} mm (Live)."
        with self.robot.lock:
            if not self.robot.commanded:
                return self.robot.where
            return f"Robot at head {self.robot.head:.1f} mm, as the last run or Live left it."

    def _draw_actual(self, joints: np.ndarray | None, *, found: object = _UNREAD) -> None:
        """Draw the robot: a physics controller's body itself (``found``, its ground truth as
        this poll read it, or read now), else the body the encoders imply (``joints``)."""
        with self.robot.lock:
            controller = self.robot.controller
        truth = ground_truth_of(controller) if found is _UNREAD else found
        contacts = None if not isinstance(truth, tuple) else contact_points(truth[0])
        self.host.show_contacts(contacts if self.show_actual.value else None)
        if isinstance(truth, tuple):
            joints = truth[0].joints  # the body itself, not what its encoders imply
        elif joints is None:
            telemetry = controller.telemetry() if controller is not None else None
            joints = None if telemetry is None else telemetry.joints
        shown = joints if self.show_actual.value else None
        self.host.show_actual(shown)

    def close(self) -> None:
        """Stop polling and close the controller."""
        self._stop.set()
        self.disconnect()
        self._thread.join(1.0)
        self._verdicts.close()


def contact_points(truth: Any) -> np.ndarray:
    """Where a physical body (a ground truth) touches obstacles, (K, 3) mm."""
    return np.array([c.position for c in truth.contacts]).reshape(-1, 3)


def ground_truth_of(controller: Controller | None) -> tuple[Any, np.ndarray] | None:
    """A physics controller's ground truth and planned joints now (None for any other)."""
    read = getattr(controller, "ground_truth", None)
    return None if read is None else read()


def physical_summary(truth: Any, planned: np.ndarray) -> str:
    """One line of a physics controller's ground truth: what the encoders do not show."""
    errors = np.linalg.norm(truth.joints - planned, axis=1)
    contacts = ", ".join(sorted({f"link {c.link} on {c.obstacle}" for c in truth.contacts}))
    return (
        f"physics: body error {errors.max():.2f} mm (head {errors[-1]:.2f} mm), "
        f"{int(truth.slack.sum())} slack cables, tension up to {truth.tensions.max():.0f} N, "
        f"clearance {truth.clearance:.1f} mm" + (f"; contact: {contacts}" if contacts else "")
    )


def client_of(event: Any) -> ClientId:
    """The id of the browser an event came from (-1: not from a browser, e.g. a test)."""
    client = getattr(event, "client_id", None)
    return -1 if client is None else int(client)


def _client_id(event: Any) -> ClientId | None:
    """The id of the browser an event came from; None: the server's own (or a test's) request."""
    client = getattr(event, "client_id", None)
    return None if client is None else int(client)


def _verdict_markup(ok: bool, text: str) -> str:
    """The verdict as markdown: a green tick or a red warning, then the (escaped) words."""
    if ok:
        return f'<span style="color:#1a8f3c">&#10004; {md_text(text, limit=400)}</span>'
    return f'<span style="color:#d22">&#9888; {md_text(text, limit=400)}</span>'


def _problems(exc: ScdmError) -> str:
    lines = [str(p) for p in exc.problems[:6]]
    if len(exc.problems) > 6:
        lines.append(f"... and {len(exc.problems) - 6} more")
    return "\n".join(lines)


def _who(event: Any) -> str:
    """The browser an event came from, in the words the Log uses ("browser 3", "the server")."""
    cid = _client_id(event)
    return "the server" if cid is None else f"browser {cid}"
