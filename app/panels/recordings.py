"""Recorded runs: a switch that records every connection's runs, and a replay of a recording.

With ``scdm-app --record-dir DIR``, the *Record runs* switch writes each controller
connection (every Send and Live run on it) to an MCAP file in DIR
(:class:`scdm.hardware.RunRecorder`), named by the time it began. *Replay* lists the
recordings in DIR; scrubbing its time slider draws the recorded body: the physical one
where the run had physics (its ground truth), else the plan at the target being sent.
Only files of DIR's own listing are opened: the browser names a choice, never a path.
"""

from __future__ import annotations

import dataclasses
import pathlib
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from scdm import ScdmError
from scdm.hardware import Controller, Recording, RunRecorder, read_recording

from .._markup import md_text
from .physics import chart

NONE: str = "(none)"
MAX_LISTED = 200
"""The newest recordings listed (a long-running lab fills a folder)."""


@dataclasses.dataclass(frozen=True)
class Replay:
    """A recording as bodies over time.

    Attributes:
        t: (K,) times (s), increasing.
        joints: (K, N + 1, 3) the body at each time (mm).
        physical: whether the bodies are the physics' ground truth (else the plan's).
        error: (K,) the body's largest distance from plan (mm; physics only, else zeros).
        sag: (K,) its largest drop below plan along -Z (mm; physics only).
        tension: (K,) the largest cable tension (N; physics only).
    """

    t: np.ndarray
    joints: np.ndarray
    physical: bool
    error: np.ndarray
    sag: np.ndarray
    tension: np.ndarray

    def at(self, time_s: float) -> np.ndarray:
        """The body at ``time_s``: the last one recorded at or before it."""
        k = int(np.searchsorted(self.t, time_s, side="right")) - 1
        return self.joints[min(max(k, 0), len(self.t) - 1)]


def replay_of(recording: Recording) -> Replay | None:
    """The bodies of a recording over time, or None when it holds no body at all."""
    truth = recording.messages.get("/scdm/ground_truth", [])
    if truth:
        t = np.array([time_s for time_s, _ in truth])
        joints = np.array([message["joints"] for _, message in truth], dtype=float)
        planned = np.array([message["planned_joints"] for _, message in truth], dtype=float)
        tension = np.array([max(message["tensions"]) for _, message in truth], dtype=float)
        return Replay(
            t=t,
            joints=joints,
            physical=True,
            error=np.linalg.norm(joints - planned, axis=-1).max(axis=1),
            sag=np.maximum((planned - joints)[..., 2].max(axis=1), 0.0),
            tension=tension,
        )
    # A streamed target carries its body; a played one is a sample of the plan loaded last
    # before it (a connection records every Send it makes).
    plans = [
        (t, np.asarray(m["joints"], dtype=float))
        for t, m in recording.messages.get("/scdm/plan", [])
    ]
    times, bodies = [], []
    for time_s, message in recording.messages.get("/scdm/target", []):
        body = message.get("joints")
        if body is None:
            loaded = [plan for t, plan in plans if t <= time_s + 1e-9]
            index = int(message["index"])
            if not loaded or not 0 <= index < len(loaded[-1]):
                continue  # an approach target, or one before any plan
            body = loaded[-1][index]
        times.append(time_s)
        bodies.append(np.asarray(body, dtype=float))
    if not times:
        return None
    zeros = np.zeros(len(times))
    return Replay(
        t=np.array(times),
        joints=np.stack(bodies),
        physical=False,
        error=zeros,
        sag=zeros,
        tension=zeros,
    )


class RecordingsPanel:
    """The Record switch and the Replay of recorded runs.

    Args:
        server: the viser server.
        record_dir: the folder recordings go to and are replayed from (the operator's
            ``--record-dir``); None: recording and replay are off.
        controller_mode: the controller panel's chosen mode (named in the file).
        draw: draws a replayed body (None hides it).
        notify: shows a notification.
        guarded: wraps a GUI callback so that it never raises.
        may_change: why the browser of an event may not change the switch, or None.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        record_dir: pathlib.Path | None,
        controller_mode: Callable[[], str],
        draw: Callable[[np.ndarray | None], None],
        notify: Callable[..., None],
        guarded: Callable[[Callable[[Any], None]], Callable[[Any], None]],
        may_change: Callable[[Any], str | None],
    ) -> None:
        self.record_dir = record_dir
        self._mode = controller_mode
        self._draw = draw
        self._notify = notify
        self._may_change = may_change
        self._lock = threading.Lock()
        self._recorder: RunRecorder | None = None
        self._replay: Replay | None = None
        self._wanted = False  # the switch as its last allowed change left it
        gui = server.gui
        off = record_dir is None
        self.folder = gui.add_folder("Recordings")
        with self.folder:
            self.note = gui.add_markdown(
                "Start the app with `--record-dir DIR` to record runs and replay them."
                if off
                else f"Recordings go to `{md_text(str(record_dir))}`."
            )
            self.record = gui.add_checkbox(
                "Record runs",
                initial_value=False,
                disabled=off,
                hint="Write every run of the next connection (targets, measurements and, with "
                "physics, the ground truth) to an MCAP file that Foxglove opens",
            )
            choices: tuple[str, ...] = (NONE,)
            self.files: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "Replay", choices, initial_value=NONE, disabled=off
            )
            self.refresh = gui.add_button("List recordings", disabled=off)
            self.time = gui.add_slider(
                "Replay time (s)", min=0.0, max=1.0, step=0.01, initial_value=0.0, visible=False
            )
            self.replay_info = gui.add_markdown("")
            self.error_plot = chart(
                gui,
                "Recorded body against its plan",
                (("body error (mm)", "#2a7ad6"), ("sag (mm)", "#e07b10")),
                visible=False,
            )
            self.tension_plot = chart(
                gui, "Cable tension", (("largest tension (N)", "#2aa05a"),), visible=False
            )
        self.record.on_update(guarded(self._record_changed))
        self.refresh.on_click(guarded(lambda _: self.list_recordings()))
        self.files.on_update(guarded(self._file_chosen))
        self.time.on_update(guarded(lambda _: self._show_time()))

    # -- recording ---------------------------------------------------------------------------

    def connected(self, controller: Controller | None) -> None:
        """A controller was connected (record it, if asked) or disconnected (None)."""
        self.close()
        if controller is None or not self._wanted or self.record_dir is None:
            return
        record_to = getattr(controller, "record_to", None)
        if record_to is None:
            return
        now = time.time()
        stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
        path = self.record_dir / f"run-{stamp}-{int(now * 1e3) % 1000:03d}-{self._mode()}.mcap"
        metadata = {"controller": self._mode(), "app": "scdm-app"}
        try:
            recorder = RunRecorder(path, metadata=metadata, replace=False)
        except ScdmError as exc:
            self._notify("Not recording", str(exc), error=True)
            return
        with self._lock:
            self._recorder = recorder
        record_to(recorder)

    def _record_changed(self, event: Any) -> None:
        refusal = self._may_change(event)
        if refusal is not None:
            self._notify("Watching", refusal, error=True)
            self.record.value = self._wanted  # the holder's choice stands
            return
        self._wanted = bool(self.record.value)
        if not self._wanted:
            self.close()  # the controller writes no more once the file is closed

    def close(self) -> None:
        """Finish the recording being written, if any."""
        with self._lock:
            recorder, self._recorder = self._recorder, None
        if recorder is not None:
            recorder.close()

    # -- replay ------------------------------------------------------------------------------

    def recordings(self) -> list[str]:
        """The finished recordings in the folder, newest first (names only)."""
        if self.record_dir is None or not self.record_dir.is_dir():
            return []
        with self._lock:
            writing = None if self._recorder is None else self._recorder.path
        found = sorted(
            (p for p in self.record_dir.glob("*.mcap") if p != writing),
            key=lambda p: p.stat().st_mtime,
        )
        return [p.name for p in reversed(found)][:MAX_LISTED]

    def list_recordings(self) -> None:
        names = self.recordings()
        self.files.options = (NONE, *names)
        self.replay_info.content = f"{len(names)} recordings." if names else "No recordings yet."

    def _file_chosen(self, _event: Any) -> None:
        self.replay(str(self.files.value))

    def replay(self, name: str) -> None:
        """Replay the recording ``name`` of the folder's listing (any other name is refused)."""
        if name == NONE:
            self._stop_replay()
            return
        if self.record_dir is None or name not in self.recordings():
            self._stop_replay("Not a recording of this folder.")
            return
        try:
            replay = replay_of(read_recording(self.record_dir / name))
        except ScdmError as exc:
            self._stop_replay(f"Cannot replay {md_text(name)}: {md_text(str(exc))}")
            return
        if replay is None:
            self._stop_replay(f"{md_text(name)} holds no run to replay.")
            return
        self._replay = replay
        start, end = float(replay.t[0]), float(replay.t[-1])
        self.time.min, self.time.max = start, max(end, start + 0.01)
        self.time.value = start
        self.time.visible = True
        kind = "the physical body (ground truth)" if replay.physical else "the plan as sent"
        self.replay_info.content = (
            f"{md_text(name)}: {len(replay.t)} samples over {end - start:.2f} s, {kind}."
        )
        self.error_plot.data = (replay.t, replay.error, replay.sag)
        self.tension_plot.data = (replay.t, replay.tension)
        self.error_plot.visible = self.tension_plot.visible = replay.physical
        self._show_time()

    def _show_time(self) -> None:
        replay = self._replay
        if replay is not None:
            self._draw(replay.at(float(self.time.value)))

    def _stop_replay(self, why: str = "") -> None:
        self._replay = None
        self.time.visible = False
        self.error_plot.visible = self.tension_plot.visible = False
        self.replay_info.content = why
        self._draw(None)


__all__ = ["Replay", "RecordingsPanel", "replay_of"]
