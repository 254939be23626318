"""The Plots tab: the planned motion over time, a time cursor at the head, and seeking.

Three uPlot charts (joint speed, planning angle, head position) show the
planned motion. A vertical *time cursor* marks where the head is: the time
at which the motion reaches the head length being shown, so it moves with
the head slider, with playback, with a controller run the planned robot
follows, and in Live mode with the robot's commanded head. The legend shows
the plotted values under that cursor.

What viser 1.1.1's uPlot element can and cannot do decides how:

- It sends nothing back to the server (no click, hover or zoom event;
  :class:`viser.GuiUplotHandle` has no callback), and its options travel as
  msgpack, so uPlot hooks, plugins, ``cursor.bind`` handlers and legend
  ``value`` formatters (all JavaScript functions) cannot be given. The
  public way to seek is therefore the *Time (s)* slider above the plots:
  moving it sets the head to where the motion is at that time (in Live mode
  it is a target, like the head slider).
- A click on a plot seeks too, through viser internals that are not public
  API: the server sends a small script (viser's ``RunJavascriptMessage``, the
  one it sends plotly.js with) that finds the charts through the client's
  ``window.__viserTestpoints.uplots`` registry and, on a click (not a drag,
  which zooms), sends the clicked time as a value of the Time (s) slider
  with ``window.__viserMutable.sendMessage``. The server handles it as any
  browser value of that slider (finite, clamped to the motion). Without
  those internals (another viser) the script does nothing and the slider
  still seeks; the browser test of the click fails then, to say so.
- uPlot's own cursor and live legend follow the mouse only; without a hover
  the legend shows "--". Legend values are therefore written into the series
  labels (``live: False`` drops the hover-only "--" column).
- The cursor is drawn as a third x axis on top whose only tick is the
  cursor time and whose grid line is the cursor: changing ``axes`` is a
  message of a few hundred bytes that uPlot applies in place, where a marker
  series would resend every series (and a gap in a Float64Array is a NaN,
  which breaks uPlot's y range).

Updates happen on the worker's frame (inside its ``server.atomic()``) and
only when the cursor time changes; a frame of a drag (no motion for the
path being edited) costs nothing here.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import viser
import viser.uplot

from scdm import Scene

from ..compute.motion import Motion
from ..compute.series import plot_series
from ..server.viser_compat import handle_uuid, queue_javascript, reset_input

Seek = Callable[[float, int], None]
"""Moves the head to a head length (mm) for a client id (-1: not from a browser)."""
CURSOR_COLOR = "#111"
TIME_STEP = 0.01
"""Resolution of the Time (s) slider (s)."""

CLICK_TO_SEEK_JS = """
(() => {
  const charts = new Set(%(charts)s);
  const slider = %(slider)s;
  const bound = new WeakSet();
  const attach = () => {
    const reg = window.__viserTestpoints && window.__viserTestpoints.uplots;
    const viewer = window.__viserMutable;
    if (!reg || !viewer || typeof viewer.sendMessage !== "function") return;
    for (const [uuid, entry] of Object.entries(reg)) {
      const u = entry && entry.chart;
      if (!charts.has(uuid) || !u || !u.over || bound.has(u)) continue;
      bound.add(u);
      let downX = null;
      u.over.addEventListener("mousedown", (e) => { downX = e.clientX; });
      u.over.addEventListener("click", (e) => {
        if (downX !== null && Math.abs(e.clientX - downX) > 4) return;  // a drag zooms
        const rect = u.over.getBoundingClientRect();
        const t = u.posToVal(e.clientX - rect.left, "x");
        if (!Number.isFinite(t)) return;
        viewer.sendMessage({ type: "GuiUpdateMessage", uuid: slider, updates: { value: t } });
      });
    }
  };
  attach();
  setInterval(attach, 500);  // charts mount when their tab opens, and remount on a theme change
})();
"""
"""Seek by clicking a chart: sends the clicked time as the Time (s) slider's value."""

# (key in plot_series, legend name, decimals) of each chart's y series, in order.
SPEED_SERIES = (("joint_speed", "max joint speed", 1), ("head_speed", "head speed", 1))
ANGLE_SERIES = (("planning", "max planning angle", 1),)
HEAD_SERIES = (("head_x", "x", 1), ("head_y", "y", 1), ("head_z", "z", 1))
SPEED_LIMIT = ("v_max", "limit", 0)
ANGLE_LIMIT = ("planning_limit", "limit", 0)


class Plots:
    """The charts of the planned motion with a time cursor, and the Time (s) seek slider.

    Args:
        gui: the GUI API to build in (inside the Plots tab).
        guarded: wraps a callback so that it never raises and ignores the
            worker's own writes.
        quiet: a context manager under which the worker writes inputs.
        seek: moves the head to a head length for a client (the head
            slider's request).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        *,
        server: viser.ViserServer,
        guarded: Callable[[Callable[[Any], None]], Callable[[Any], None]],
        quiet: Callable[[], contextlib.AbstractContextManager[None]],
        seek: Seek,
    ) -> None:
        self._server = server
        self._quiet = quiet
        self._seek = seek
        self._lock = threading.Lock()
        self._motion: Motion | None = None
        self._series: dict[str, np.ndarray] | None = None
        self._t: float | None = None  # the cursor time shown (s), None: no cursor
        self._sought: tuple[float, float] | None = None  # (time, head) last asked for by seeking
        self._charts: list[tuple[viser.GuiUplotHandle, tuple[tuple[str, str, int], ...]]] = []
        self.time = gui.add_slider(
            "Time (s)",
            min=0.0,
            max=1.0,
            step=TIME_STEP,
            initial_value=0.0,
            disabled=True,
            hint="Seek: puts the head where the planned motion is at this time "
            "(a click on a plot does the same; a drag on it zooms, a double click resets)",
        )
        self.time.on_update(guarded(self._time_moved))
        empty = np.zeros(2)
        time_scale: dict[str, viser.uplot.Scale] = {"x": {"time": False}}
        self.speed_plot = self._chart(
            gui, "Joint speed (mm/s)", SPEED_SERIES, SPEED_LIMIT, empty, time_scale
        )
        self.angle_plot = self._chart(
            gui, "Planning angle (deg)", ANGLE_SERIES, ANGLE_LIMIT, empty, time_scale
        )
        self.head_plot = self._chart(
            gui, "Head position (mm)", HEAD_SERIES, None, empty, time_scale
        )
        self._send_click_to_seek(gui)

    def _send_click_to_seek(self, gui: viser.GuiApi) -> None:
        """Send the click-to-seek script to every browser (viser replays it to later ones)."""
        uuids = [handle_uuid(handle) for handle, _ in self._charts]
        source = CLICK_TO_SEEK_JS % {
            "charts": json.dumps(uuids),
            "slider": json.dumps(handle_uuid(self.time)),
        }
        queue_javascript(gui, source)

    def _chart(
        self,
        gui: viser.GuiApi,
        title: str,
        lines: tuple[tuple[str, str, int], ...],
        limit: tuple[str, str, int] | None,
        empty: np.ndarray,
        scales: dict[str, viser.uplot.Scale],
    ) -> viser.GuiUplotHandle:
        shown = lines + ((limit,) if limit is not None else ())
        handle = gui.add_uplot(
            data=(empty,) * (len(shown) + 1),
            series=_series(shown, None),
            title=title,
            scales=scales,
            axes=_axes(None),
            legend={"live": False},
            aspect=1.6,
        )
        self._charts.append((handle, shown))
        return handle

    # -- reading (tests) -----------------------------------------------------------------------

    @property
    def cursor_time(self) -> float | None:
        """The time the cursor is drawn at (s), or None when there is none."""
        return self._t

    @property
    def motion(self) -> Motion | None:
        """The motion the charts show."""
        return self._motion

    # -- requests ------------------------------------------------------------------------------

    def _time_moved(self, event: Any) -> None:
        motion = self._motion
        if motion is None:
            return
        t = float(event.target.value)
        if not math.isfinite(t):  # a browser's value
            return
        t = min(max(t, float(motion.t[0])), float(motion.t[-1]))
        head = motion.head_at(t)
        self._sought = (t, head)
        client = getattr(event, "client_id", None)
        if client is not None:
            # A click on a chart set the value behind the browser's own box, and viser echoes
            # a value to every browser but its sender: show the sender what it chose.
            reset_input(self._server, int(client), self.time)
        self._seek(head, -1 if client is None else int(client))

    # -- output (the worker's thread) ----------------------------------------------------------

    def show_motion(self, motion: Motion, scene: Scene, head: float) -> None:
        """Plot ``motion`` and draw the cursor at ``head`` (mm)."""
        p = plot_series(motion, scene)
        with self._lock:
            self._motion, self._series, self._t = motion, p, None
            for handle, shown in self._charts:
                handle.data = (p["t"],) + tuple(p[key] for key, _, _ in shown)
            with self._quiet():
                self.time.max = max(math.ceil(motion.duration * 100.0) / 100.0, TIME_STEP)
                self.time.disabled = False
        self.show_cursor(head)

    def show_cursor(self, head: float) -> None:
        """Draw the cursor at the time the plotted motion reaches ``head`` (mm).

        Nothing is sent when the cursor time is the one shown.
        """
        with self._lock:
            motion, series = self._motion, self._series
            if motion is None or series is None:
                return
            sought = self._sought
            if sought is not None and abs(sought[1] - head) <= 1e-9:
                t = sought[0]  # the time the operator chose (the head may rest a while)
            else:
                t = motion.time_at(head)
            if self._t is not None and t == self._t:
                return
            self._t = t
            for handle, shown in self._charts:
                values = [float(np.interp(t, series["t"], series[key])) for key, _, _ in shown]
                handle.axes = _axes(t)
                handle.series = _series(shown, values)
            with self._quiet():
                shown_t = round(t, 2)
                if abs(float(self.time.value) - shown_t) > TIME_STEP / 2:
                    self.time.value = shown_t

    def clear(self) -> None:
        """Forget the motion (a new scene): no cursor until the next one is plotted."""
        with self._lock:
            self._motion, self._series, self._t, self._sought = None, None, None, None
            for handle, shown in self._charts:
                handle.axes = _axes(None)
                handle.series = _series(shown, None)
            with self._quiet():
                self.time.disabled = True


def _series(
    shown: tuple[tuple[str, str, int], ...], values: list[float] | None
) -> tuple[viser.uplot.Series, ...]:
    """The x series then one per line; labels carry the value under the cursor when known."""
    out: list[viser.uplot.Series] = [{"label": "t (s)"}]
    colors = {"x": "#d33", "y": "#3a3", "z": "#33d"}
    line_colors = ("#2a7ad6", "#2aa05a")
    for i, (key, name, decimals) in enumerate(shown):
        label = name if values is None else f"{name} {values[i]:.{decimals}f}"
        if key in ("v_max", "planning_limit"):
            out.append({"label": label, "stroke": "#d22", "dash": (6.0, 4.0), "width": 1.5})
        elif name in colors:
            out.append({"label": label, "stroke": colors[name], "width": 1.5})
        elif key == "planning":
            out.append({"label": label, "stroke": "#e07b10", "width": 1.5})
        else:
            out.append({"label": label, "stroke": line_colors[i % 2], "width": 1.5})
    return tuple(out)


def _axes(t: float | None) -> tuple[viser.uplot.Axis, ...]:
    """The x and y axes, and on top the cursor axis: its one tick at ``t``, its grid the line."""
    cursor: viser.uplot.Axis = {
        "scale": "x",
        "side": 0,
        "show": t is not None,
        "splits": (t if t is not None else 0.0,),
        "values": (f"{t:.2f} s" if t is not None else "",),
        "grid": {"show": True, "stroke": CURSOR_COLOR, "width": 1.5},
        "ticks": {"show": False},
        "size": 18,
    }
    return ({}, {}, cursor)


__all__ = ["Plots", "Seek"]
