"""The physics controller's live plots: the body's error against its plan, its sag, and the
largest cable tension, over the last :data:`WINDOW_S` seconds of robot time.

The device panel's poll thread feeds them (:meth:`PhysicsPlots.add`) with the ground truth of
a physics controller; any other controller leaves them hidden.
"""

from __future__ import annotations

import collections
import threading
from typing import TYPE_CHECKING

import numpy as np
import viser
import viser.uplot

if TYPE_CHECKING:  # MuJoCo is an extra: the app runs without it
    from scdm.physics import GroundTruth

WINDOW_S = 30.0
"""Seconds of robot time the live plots show."""


class PhysicsPlots:
    """Two uPlot charts of the physical body, hidden until a physics controller reports."""

    def __init__(self, gui: viser.GuiApi) -> None:
        self._lock = threading.Lock()
        self._rows: collections.deque[tuple[float, float, float, float]] = collections.deque()
        self.folder = gui.add_folder("Physics (live)", visible=False)
        with self.folder:
            self.body = chart(
                gui,
                "Body against its plan",
                (("body error (mm)", "#2a7ad6"), ("sag (mm)", "#e07b10")),
            )
            self.tension = chart(gui, "Cable tension", (("largest tension (N)", "#2aa05a"),))

    def add(self, truth: GroundTruth, planned: np.ndarray) -> None:
        """One reading of the ground truth, against the planned joints (N + 1, 3)."""
        error = float(np.linalg.norm(truth.joints - planned, axis=1).max())
        sag = max(float((planned - truth.joints)[:, 2].max()), 0.0)
        row = (truth.time, error, sag, float(truth.tensions.max()))
        with self._lock:
            if self._rows and row[0] <= self._rows[-1][0]:
                return  # the robot's time stood: nothing new
            self._rows.append(row)
            while self._rows[-1][0] - self._rows[0][0] > WINDOW_S:
                self._rows.popleft()
            data = np.array(self._rows).T
        self.body.data = (data[0], data[1], data[2])
        self.tension.data = (data[0], data[3])
        if not self.folder.visible:
            self.folder.visible = True

    def clear(self) -> None:
        """Forget the readings and hide the plots (another controller, a disconnect)."""
        with self._lock:
            self._rows.clear()
        self.folder.visible = False


def chart(
    gui: viser.GuiApi, title: str, lines: tuple[tuple[str, str], ...], *, visible: bool = True
) -> viser.GuiUplotHandle:
    """A uPlot chart of ``lines`` (label, colour) over time, empty."""
    series: list[viser.uplot.Series] = [{"label": "t (s)"}]
    for label, color in lines:
        line: viser.uplot.Series = {"label": label, "stroke": color, "width": 1.5}
        series.append(line)
    return gui.add_uplot(
        data=(np.zeros(2),) * (len(lines) + 1),
        series=tuple(series),
        title=title,
        scales={"x": {"time": False}},
        legend={"live": False},
        aspect=1.6,
        visible=visible,
    )


__all__ = ["PhysicsPlots", "WINDOW_S", "chart"]
