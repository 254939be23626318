"""The robot the app drives, in one place: its controller, where it is, who controls it.

Every fact about the connected robot that the screen, the verdict and the
robot itself must agree on lives here, and only here: the controller, the
Live loop, the browser in control, the head length the robot was last
commanded to or located at, and what is known of its last run. The device
panel draws it and sends it commands; nothing else keeps a copy.

A pose belongs to its robot and its scene: :meth:`RobotSession.forget_pose`
runs on disconnect, connect, a controller switch and a scene change, so no
pose outlives what it described.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from scdm import Scene
from scdm.hardware import Controller

from .live import ClientId, LiveEnd, LiveLoop


class RobotSession:
    """The connected robot's state and who may act on it (see the module docstring).

    Attributes are written under :attr:`lock`; a single read of one attribute (is Live on?)
    may go without it, a decision on two or more of them may not.

    Attributes:
        lock: guards every attribute (re-entrant).
        controller: the connected controller, or None.
        live: the running Live loop, or None.
        holder_id: the browser in control while Live is off (None: nobody, or the
            server itself); while Live runs the loop's owner is, and this is unused.
        head: where the robot was last commanded to, or located at (mm).
        relocate: the scene changed: locate the connected robot on the new path.
        where: where the robot was found on connecting, in words.
        commanded: a run or Live moved it since it was located (``where`` is history).
        live_ended: how the last Live session ended, and its error, until it is shown.
        moving_in: the scene of the last Send or Live (its obstacles bound the approach).
        timing: (t, head lengths) of the run being sent, for the head slider.
        follow_end: the run's end is still to be shown on the head slider.
        settings: the operator's settings of this robot, by name (controller, port,
            baud, Live speed, Send range and Send target): the holder's values,
            which a watcher's input never changes; the panel shows them.
    """

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self.controller: Controller | None = None
        self.live: LiveLoop | None = None
        self.holder_id: ClientId | None = None
        self.head = 0.0
        self.relocate = False
        self.where = ""
        self.commanded = False
        self.live_ended: tuple[LiveEnd, str | None] | None = None
        self.moving_in: Scene | None = None
        self.timing: tuple[np.ndarray, np.ndarray] | None = None
        self.follow_end = False
        self.settings: dict[str, Any] = {}

    @property
    def connected(self) -> bool:
        """Whether a controller is connected."""
        with self.lock:
            return self.controller is not None

    def holder(self) -> ClientId | None:
        """The browser in control of the robot: Live's owner, else the one that connected it."""
        with self.lock:
            if self.controller is None:
                return None
            return self.live.owner if self.live is not None else self.holder_id

    def control_refusal(self, client: ClientId | None, action: str) -> str | None:
        """Why browser ``client`` may not ``action`` (it watches a robot another controls).

        None: it may (nothing is connected, it holds control, nobody holds it
        outside Live, or ``client`` is None: the server's own request).
        """
        if client is None:
            return None
        with self.lock:
            if self.controller is None:
                return None
            live = self.live
            holder = self.holder()
        if holder == client:
            return None
        if live is not None and holder is None:
            return f"Cannot {action}: nobody holds control of the robot in Live; take it first."
        if holder is None:
            return None
        return f"Cannot {action}: browser {holder} controls the robot; you are watching."

    def forget_pose(self) -> None:
        """Forget where the robot is: no pose outlives its connection, controller or scene."""
        with self.lock:
            self.head = 0.0
            self.where = ""
            self.commanded = False
            self.timing = None
            self.follow_end = False

    def scene_changed(self) -> None:
        """Another scene opened: outside Live, the pose was on the old path; locate it again."""
        with self.lock:
            if self.live is None:  # Live follows its own scene until it is turned off
                self.forget_pose()
                self.relocate = self.controller is not None


__all__ = ["RobotSession"]
