"""The controller panel: off, simulated or serial; connect, send the motion, e-stop, telemetry.

The controllers are scdm's (:mod:`scdm._sim_controller`,
:mod:`scdm._serial_controller`); the motion they are sent is planned by
``scdm._trajectory.plan_for_controller`` (the R-SCP trajectory at the control
period, checked against every cable and drum limit when it is loaded). A
poll thread reads the status and the latest telemetry ten times a second and
draws the actual robot (forward kinematics of the measured cable lengths)
beside the planned one.
"""

from __future__ import annotations

import importlib
import threading
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import viser

from scdm import ScdmError

if TYPE_CHECKING:
    from app._app import App

ControllerMode = Literal["off", "simulated", "serial"]
POLL_PERIOD = 0.1
"""Seconds between status and telemetry reads."""


def _optional(module: str, name: str) -> Any | None:
    """``module.name`` when that part of scdm is installed, else None."""
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return None


class DevicePanel:
    """GUI and poll thread of the controller connection.

    Args:
        server: the viser server.
        app: the app (for the edited scene, the head length and the view).
    """

    def __init__(self, server: viser.ViserServer, app: App) -> None:
        self.app = app
        self.gui = server.gui
        self._controller: Any = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._last_text = ""
        self._timing: tuple[Any, Any] | None = None  # (t, head lengths) of the run
        with app.panels.device_tab:
            self._build()
        self._thread = threading.Thread(target=self._poll, name="scdm-app-device", daemon=True)
        self._thread.start()

    def _build(self) -> None:
        gui = self.gui
        self.mode = gui.add_dropdown(
            "Controller", ("off", "simulated", "serial"), initial_value="off"
        )
        self.port = gui.add_text("Serial port", "/dev/ttyUSB0", visible=False)
        self.baud = gui.add_number("Baud", 115200, min=300, step=1, visible=False)
        self.connect = gui.add_button("Connect", icon=viser.Icon.PLUG_CONNECTED, disabled=True)
        self.range = gui.add_dropdown(
            "Send", ("whole path", "up to the head slider"), initial_value="whole path"
        )
        self.send = gui.add_button("Send trajectory", icon=viser.Icon.SEND, disabled=True)
        self.stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, disabled=True)
        self.estop = gui.add_button("EMERGENCY STOP", color="red", icon=viser.Icon.ALERT_OCTAGON)
        self.reset = gui.add_button("Reset", icon=viser.Icon.REFRESH, disabled=True)
        self.show_actual = gui.add_checkbox("Show actual robot", initial_value=True)
        self.follow = gui.add_checkbox(
            "Planned robot follows the run",
            initial_value=True,
            hint="During a run, move the head slider to the sample the device is at",
        )
        self.info = gui.add_markdown("Controller off.")
        panels = self.app.panels
        self.mode.on_update(panels.guarded(self._mode_changed))
        self.connect.on_click(panels.guarded(self._toggle_connect))
        self.send.on_click(panels.guarded(self._send))
        self.stop.on_click(panels.guarded(lambda _: self._call("stop")))
        self.estop.on_click(panels.guarded(self._estop))
        self.reset.on_click(panels.guarded(lambda _: self._call("reset")))
        self.show_actual.on_update(panels.guarded(lambda _: self._draw_actual(None)))

    # -- callbacks ---------------------------------------------------------------------------

    def _mode_changed(self, _: Any) -> None:
        serial = self.mode.value == "serial"
        self.port.visible = serial
        self.baud.visible = serial
        with self._lock:
            connected = self._controller is not None
        self.connect.disabled = self.mode.value == "off" and not connected

    def _make_controller(self) -> Any:
        if self.mode.value == "serial":
            cls = _optional("scdm._serial_controller", "SerialController")
            if cls is None:
                raise RuntimeError("the serial controller (scdm._serial_controller) is missing")
            return cls(port=str(self.port.value), baudrate=int(self.baud.value))
        cls = _optional("scdm._sim_controller", "SimController")
        if cls is None:
            raise RuntimeError("the simulated controller (scdm._sim_controller) is missing")
        return cls(realtime=True)

    def _toggle_connect(self, _: Any) -> None:
        with self._lock:
            controller = self._controller
        if controller is not None:
            self.disconnect()
            return
        if self.mode.value == "off":
            return
        controller = self._make_controller()
        try:
            controller.connect()
        except ScdmError as exc:
            self.app.panels.notify("Cannot connect", _problems(exc), error=True)
            return
        with self._lock:
            self._controller = controller
        self._buttons(connected=True)

    def disconnect(self) -> None:
        """Close the controller (holding any run) and forget it."""
        with self._lock:
            controller, self._controller = self._controller, None
        if controller is not None:
            controller.close()
        self._buttons(connected=False)
        self.app.view.show_actual(None)
        self.info.content = "Disconnected."

    def _buttons(self, *, connected: bool) -> None:
        self.connect.label = "Disconnect" if connected else "Connect"
        self.connect.disabled = not connected and self.mode.value == "off"
        self.mode.disabled = connected
        self.send.disabled = not connected
        self.stop.disabled = not connected
        self.reset.disabled = not connected

    def _send(self, _: Any) -> None:
        plan = _optional("scdm._trajectory", "plan_for_controller")
        if plan is None:
            self.app.panels.notify(
                "Cannot send",
                "Planning for controllers needs scdm._trajectory.plan_for_controller "
                "(the R-SCP trajectory), which is not installed.",
                error=True,
            )
            return
        with self._lock:
            controller = self._controller
        if controller is None:
            return
        scene = self.app.edited_scene()
        stop = None if self.range.value == "whole path" else float(self.app.editor.head)
        try:
            trajectory = plan(scene, start=0.0, stop=stop)
            controller.load(trajectory)
            self._timing = self._run_timing(scene, stop)
            controller.start()
        except ScdmError as exc:
            self.app.panels.notify("Trajectory refused", _problems(exc), error=True)

    def _run_timing(self, scene: Any, stop: float | None) -> tuple[Any, Any] | None:
        """Sample times and head lengths of the run's R-SCP plan (to follow it on screen)."""
        rscp = _optional("scdm._rscp", "plan")
        if rscp is None:
            return None
        run = rscp(scene, start=0.0, stop=stop)
        return run.t, run.head_lengths

    def _estop(self, _: Any) -> None:
        with self._lock:
            controller = self._controller
        self.app.player.pause()
        if controller is None:
            self.app.panels.notify("E-stop", "No controller is connected.")
            return
        controller.emergency_stop("emergency stop pressed in the app")

    def _call(self, action: str) -> None:
        with self._lock:
            controller = self._controller
        if controller is None:
            return
        try:
            getattr(controller, action)()
        except ScdmError as exc:
            self.app.panels.notify(f"Cannot {action}", _problems(exc), error=True)

    # -- polling -----------------------------------------------------------------------------

    def _poll(self) -> None:
        while not self._stop.wait(POLL_PERIOD):
            with self._lock:
                controller = self._controller
            if controller is None:
                continue
            try:
                self._show(controller)
            except Exception as exc:
                self.info.content = f"Telemetry error: {type(exc).__name__}: {exc}"

    def _show(self, controller: Any) -> None:
        status = controller.status()
        telemetry = controller.telemetry()
        lines = [f"**State:** {status.state}" + (f" ({status.reason})" if status.reason else "")]
        if status.n_targets:
            lines.append(
                f"targets {status.targets_acked}/{status.n_targets} acknowledged, "
                f"{len(status.not_delivered)} not delivered, {status.not_sent} not sent  \n"
                f"frames {status.frames_sent} sent, {status.frames_acked} acked, "
                f"{status.retries} retried"
            )
        if telemetry is not None:
            lines.append(
                f"t = {telemetry.time:.2f} s: tracking error {telemetry.tracking_error:.2f} mm, "
                f"head error {telemetry.tip_error:.2f} mm, drum {telemetry.drum_angle:.3f} rad"
            )
        text = "\n\n".join(lines)
        if text != self._last_text:
            self.info.content = text
            self._last_text = text
        self._draw_actual(None if telemetry is None else telemetry.joints)
        timing = self._timing
        running = status.state in ("running", "paused")
        if self.follow.value and running and timing is not None and telemetry is not None:
            self.app.set_head(float(np.interp(telemetry.time, timing[0], timing[1])))

    def _draw_actual(self, joints: Any) -> None:
        if joints is None:
            with self._lock:
                controller = self._controller
            telemetry = controller.telemetry() if controller is not None else None
            joints = None if telemetry is None else telemetry.joints
        shown = joints if self.show_actual.value else None
        with self.app.server.atomic():
            self.app.view.show_actual(shown)

    def close(self) -> None:
        """Stop polling and close the controller."""
        self._stop.set()
        self.disconnect()
        self._thread.join(1.0)


def _problems(exc: ScdmError) -> str:
    lines = [str(p) for p in exc.problems[:6]]
    if len(exc.problems) > 6:
        lines.append(f"... and {len(exc.problems) - 6} more")
    return "\n".join(lines)
