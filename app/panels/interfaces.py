"""What the panels may see of the app and ask of it: small interfaces instead of the whole App.

:class:`App` implements all three; the panels are typed against these, so a
panel can neither reach into the app's editor, player or view nor call
anything the app does not offer it. Data flows one way: the app writes the
panels (``show_frame``, ``show_analysis``); the panels only make requests.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Literal, Protocol

import numpy as np

from scdm import Scene

from ..compute.frames import Frame
from ..compute.motion import Motion
from ..compute.player import Direction, LoopMode

ExportFormat = Literal["csv", "json"]
Callback = Callable[[Any], None]
"""A viser event callback."""


class StateView(Protocol):
    """A read-only view of the editing state."""

    @property
    def scene(self) -> Scene: ...

    @property
    def frame(self) -> Frame | None: ...

    @property
    def can_undo(self) -> bool: ...

    @property
    def can_redo(self) -> bool: ...

    @property
    def playing(self) -> bool: ...

    @property
    def head(self) -> float: ...

    def motion(self) -> Motion | None: ...

    def rscp_state(self) -> str: ...


class GoesToProblems(Protocol):
    """Showing a problem: what the Problems tab and the Send verdict's button ask."""

    def go_to_problem(
        self,
        *,
        head: float | None,
        point: int | None,
        obstacle: int | None = None,
        client: Any | None = None,
    ) -> None: ...


class PanelActions(GoesToProblems, Protocol):
    """The requests the panels may make. Each is cheap and never raises."""

    def select(self, index: int, *, client: Any | None = None) -> None: ...

    def move_point(
        self, index: int, point_mm: np.ndarray, *, client: Any | None = None
    ) -> None: ...

    def insert_after_selected(self, *, client: Any | None = None) -> None: ...

    def delete_selected(self, *, client: Any | None = None) -> None: ...

    def undo(self, *, client: Any | None = None) -> None: ...

    def redo(self, *, client: Any | None = None) -> None: ...

    def step_move(
        self, *, step: float, alpha_deg: float, beta_deg: float, client: Any | None = None
    ) -> None: ...

    def set_head(self, head: float) -> None: ...

    def head_slider(self, head: float, *, client: int) -> None: ...

    def preview_head(self, head: float, *, client: int) -> None: ...

    def show_labels(self, visible: bool) -> None: ...

    def show_region(self, visible: bool) -> None: ...

    def set_playback(self, *, speed: float, direction: Direction, loop: LoopMode) -> None: ...

    def play(self, *, client: Any | None = None) -> bool: ...

    def pause(self) -> None: ...

    def load_scene_text(
        self, text: str, *, name: str = "scene", client: Any | None = None
    ) -> bool: ...

    def open_bundled(self, name: str, *, client: Any | None = None) -> bool: ...

    def scene_json(self) -> str: ...

    def export_motion(self, fmt: ExportFormat) -> bytes: ...


class DeviceHost(GoesToProblems, Protocol):
    """What the controller panel needs of the app."""

    @property
    def lock(self) -> threading.RLock:
        """The editing state's lock (taken after the robot session's, never before)."""
        ...

    def scene_pending(self) -> bool:
        """Whether another scene was opened and is not drawn yet (under :attr:`lock`)."""
        ...

    @property
    def head(self) -> float: ...

    def edited_scene(self) -> Scene: ...

    def path_length(self) -> float: ...

    def set_head(self, head: float) -> None: ...

    def pause(self) -> None: ...

    def show_actual(self, joints: np.ndarray | None) -> None: ...

    def show_contacts(self, points: np.ndarray | None) -> None: ...

    def path_key(self) -> object | None:
        """Changes with every edit of the path or scene; None while a point is dragged."""
        ...

    def live_refused(self, reason: str, followed: np.ndarray) -> None:
        """The Live follower refused an edit: the screen goes back to the path it follows."""
        ...


class Notify(Protocol):
    """Show a notification (to one client, or to all when ``client`` is None)."""

    def __call__(
        self, title: str, body: str, *, error: bool = False, client: Any | None = None
    ) -> None: ...


__all__ = [
    "Callback",
    "DeviceHost",
    "ExportFormat",
    "GoesToProblems",
    "Notify",
    "PanelActions",
    "StateView",
]
