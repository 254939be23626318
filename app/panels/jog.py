"""Hold-to-jog in Live mode: the robot drives while a browser's *Jog* switch is on.

A click on *Forward* drives for the dead man's 0.5 s only (viser has no
press-and-hold events), so jogging by clicks moves the robot in stutters.
Each browser gets its own *Jog forward* and *Jog back* switches. While one is
on, the page sends a heartbeat every :data:`HEARTBEAT_S` seconds (a script in
that browser, on a hidden per-browser field, so nothing is broadcast), and
every heartbeat repeats the speed command to the Live loop. The robot
therefore stops when the switch goes off (a Stop), when the browser
disconnects (the loop's dead man), and when nothing is heard for the dead
man's 0.5 s: a frozen or hidden page (browsers throttle hidden pages' timers
to 1 Hz) or a lost network.

Only the browser holding Live control drives; anyone else's switch is put
back off with the reason.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from typing import Any

from scdm.motion import Command, Speed, Stop

from ..server.viser_compat import handle_uuid, queue_javascript

HEARTBEAT_S = 0.15
"""Seconds between a page's heartbeats (well inside the dead man's 0.5 s)."""

HEARTBEAT_JS = """
(() => {
  const field = %(field)s;
  let beats = 0;
  setInterval(() => {
    const viewer = window.__viserMutable;
    if (!viewer || typeof viewer.sendMessage !== "function") return;
    if (document.visibilityState !== "visible") return;  // a hidden page is nobody's hand
    beats = (beats + 1) %% 1000000;
    viewer.sendMessage(
      { type: "GuiUpdateMessage", uuid: field, updates: { value: String(beats) } });
  }, %(interval_ms)d);
})();
"""
"""The page's heartbeat: a counter written to the browser's hidden field."""

SendCommand = Callable[[Command, int], str | None]
"""Hands a Live command from a browser (by id) to the loop; the refusal, or None."""
Speed_ = Callable[[], float]
"""The holder's speed fraction (the *Speed (of max)* slider's value the holder set)."""
Notify = Callable[[int, str], None]
"""Tells one browser (by id) why its jog was refused."""


class Jog:
    """Every browser's jog switches and the commands they repeat.

    Args:
        send: hands a command to the Live loop for a browser.
        speed: the holder's speed fraction (0..1).
        refused: tells a browser why its switch went back off.
    """

    def __init__(self, send: SendCommand, speed: Speed_, refused: Notify) -> None:
        self._send = send
        self._speed = speed
        self._refused = refused
        self._lock = threading.Lock()
        self._sign: dict[int, int] = {}  # browser -> +1 forward, -1 back (absent: off)
        # browser -> its (forward, back) switches; the server's own writes to them call back
        # with the state already recorded, so they have no effect
        self._switches: dict[int, tuple[Any, Any]] = {}

    # -- browsers ------------------------------------------------------------------------------

    def add_browser(self, client: Any, guarded: Callable[[Any], Any]) -> None:
        """Give ``client`` its switches and heartbeat (call inside the Live folder)."""
        cid = int(client.client_id)
        hint = "Drives while on; stops when off, when the page is hidden or nothing is heard"
        forward = client.gui.add_checkbox("Jog forward", initial_value=False, hint=hint)
        back = client.gui.add_checkbox("Jog back", initial_value=False, hint=hint)
        beat = client.gui.add_text("jog heartbeat", "", visible=False)
        with self._lock:
            self._switches[cid] = (forward, back)
        forward.on_update(guarded(lambda e: self.switched(cid, 1, bool(e.target.value))))
        back.on_update(guarded(lambda e: self.switched(cid, -1, bool(e.target.value))))
        beat.on_update(guarded(lambda _: self.beat(cid)))
        source = HEARTBEAT_JS % {
            "field": json.dumps(handle_uuid(beat)),
            "interval_ms": round(HEARTBEAT_S * 1000),
        }
        queue_javascript(client.gui, source)

    def remove_browser(self, cid: int) -> None:
        """A browser left: forget its switches (the loop's dead man brakes its jog)."""
        with self._lock:
            self._sign.pop(cid, None)
            self._switches.pop(cid, None)

    # -- events --------------------------------------------------------------------------------

    def switched(self, cid: int, sign: int, on: bool) -> None:
        """Browser ``cid`` turned its forward (+1) or back (-1) switch ``on`` or off."""
        with self._lock:
            jogging = self._sign.get(cid) == sign
            if on == jogging:
                return  # as recorded already (the server's own write, or a repeat)
            if on:
                self._sign[cid] = sign
            else:
                del self._sign[cid]
        if not on:
            self._send(Stop(), cid)
            return
        self._show(cid, sign)  # the other switch goes off
        self._drive(cid, sign)

    def beat(self, cid: int) -> None:
        """A heartbeat from browser ``cid``: its jog, if on, goes on for another dead-man time."""
        with self._lock:
            sign = self._sign.get(cid)
        if sign is not None:
            self._drive(cid, sign)

    def stop_all(self) -> None:
        """Live ended: every switch goes off (a new session starts at rest)."""
        with self._lock:
            self._sign.clear()
            browsers = list(self._switches)
        for cid in browsers:
            self._show(cid, 0)

    def jogging(self, cid: int) -> int:
        """The direction browser ``cid`` jogs in: +1, -1, or 0 (its switches are off)."""
        with self._lock:
            return self._sign.get(cid, 0)

    # -- helpers -------------------------------------------------------------------------------

    def _drive(self, cid: int, sign: int) -> None:
        refusal = self._send(Speed(sign * float(self._speed())), cid)
        if refusal is None:
            return
        with self._lock:
            still = self._sign.pop(cid, None) is not None
        if still:
            self._show(cid, 0)
            self._refused(cid, refusal)

    def _show(self, cid: int, sign: int) -> None:
        """Put browser ``cid``'s switches at ``sign`` (0: both off)."""
        with self._lock:
            switches = self._switches.get(cid)
        if switches is None:
            return
        for handle, on in zip(switches, (sign > 0, sign < 0), strict=True):
            if bool(handle.value) != on:
                handle.value = on


__all__ = ["HEARTBEAT_JS", "HEARTBEAT_S", "Jog"]
