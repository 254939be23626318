"""The controller panel: off, simulated or serial; connect, send the motion, e-stop, telemetry.

The controllers are scdm's (:mod:`scdm.hardware.sim`,
:mod:`scdm.hardware.serial`); the motion they are sent is planned by
``scdm.hardware.plan_for_controller`` (the R-SCP trajectory at the control
period, checked against every cable and drum limit when it is loaded). A
poll thread reads the status and the latest telemetry ten times a second and
draws the actual robot (forward kinematics of the measured cable lengths)
beside the planned one.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import viser

from scdm import ScdmError, Scene, plan
from scdm.hardware import Controller, SerialController, SimController, plan_for_controller

from ._interfaces import Callback, DeviceHost, Notify
from ._markup import md_text

ControllerMode = Literal["off", "simulated", "serial"]
POLL_PERIOD = 0.1
"""Seconds between status and telemetry reads."""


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
    ) -> None:
        self.host = host
        self.allowed_ports = allowed_ports
        self.notify = notify
        self.guarded = guarded
        self.gui = server.gui
        self._controller: Controller | None = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._last_text = ""
        self._timing: tuple[np.ndarray, np.ndarray] | None = None  # (t, head lengths) of the run
        with tab:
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
        guarded = self.guarded
        self.mode.on_update(guarded(self._mode_changed))
        self.connect.on_click(guarded(self._toggle_connect))
        self.send.on_click(guarded(self._send))
        self.stop.on_click(guarded(lambda _: self._call("stop")))
        self.estop.on_click(guarded(self._estop))
        self.reset.on_click(guarded(lambda _: self._call("reset")))
        self.show_actual.on_update(guarded(lambda _: self._draw_actual(None)))

    # -- callbacks ---------------------------------------------------------------------------

    def _mode_changed(self, _: Any) -> None:
        serial = self.mode.value == "serial"
        self.port.visible = serial
        self.baud.visible = serial
        with self._lock:
            connected = self._controller is not None
        self.connect.disabled = self.mode.value == "off" and not connected

    def _make_controller(self) -> Controller:
        if self.mode.value == "serial":
            return SerialController(
                port=str(self.port.value),
                baudrate=int(self.baud.value),
                allowed_ports=self.allowed_ports,
            )
        return SimController(realtime=True)

    def _toggle_connect(self, _: Any) -> None:
        with self._lock:
            controller = self._controller
        if controller is not None:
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
        self.host.show_actual(None)
        self.info.content = "Disconnected."

    def _buttons(self, *, connected: bool) -> None:
        self.connect.label = "Disconnect" if connected else "Connect"
        self.connect.disabled = not connected and self.mode.value == "off"
        self.mode.disabled = connected
        self.send.disabled = not connected
        self.stop.disabled = not connected
        self.reset.disabled = not connected

    def _send(self, _: Any) -> None:
        with self._lock:
            controller = self._controller
        if controller is None:
            return
        scene = self.host.edited_scene()
        stop = None if self.range.value == "whole path" else float(self.host.head)
        try:
            trajectory = plan_for_controller(scene, start=0.0, stop=stop)
            controller.load(trajectory)
            self._timing = self._run_timing(scene, stop)
            controller.start()
        except ScdmError as exc:
            self.notify("Trajectory refused", _problems(exc), error=True)

    def _run_timing(self, scene: Scene, stop: float | None) -> tuple[np.ndarray, np.ndarray]:
        """Sample times and head lengths of the run's R-SCP plan (to follow it on screen)."""
        run = plan(scene, start=0.0, stop=stop)
        return run.t, run.head_lengths

    def _estop(self, _: Any) -> None:
        with self._lock:
            controller = self._controller
        self.host.pause()
        if controller is None:
            self.notify("E-stop", "No controller is connected.")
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
            self.notify(f"Cannot {action}", _problems(exc), error=True)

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
                self.info.content = f"Telemetry error: {md_text(f'{type(exc).__name__}: {exc}')}"

    def _show(self, controller: Controller) -> None:
        status = controller.status()
        telemetry = controller.telemetry()
        reason = f" ({md_text(status.reason)})" if status.reason else ""
        lines = [f"**State:** {md_text(status.state)}{reason}"]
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
            self.host.set_head(float(np.interp(telemetry.time, timing[0], timing[1])))

    def _draw_actual(self, joints: np.ndarray | None) -> None:
        if joints is None:
            with self._lock:
                controller = self._controller
            telemetry = controller.telemetry() if controller is not None else None
            joints = None if telemetry is None else telemetry.joints
        shown = joints if self.show_actual.value else None
        self.host.show_actual(shown)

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
