"""Every run recorded: an MCAP file of a controller's targets, measurements and ground truth.

A :class:`RunRecorder` writes JSON messages, each channel with a JSON schema,
so that Foxglove opens the file and plots any field, and
:func:`read_recording` reads it back into arrays. Topics:

- ``/scdm/plan``: once, the plan as played (times, joint angles, joint points).
- ``/scdm/target``: every actuator target delivered (3N cable lengths mm, drum rad; index
  -1 for the approach to a run's start; a streamed target carries its planned joints).
- ``/scdm/measured``: every measurement of the actuators, against its target.
- ``/scdm/ground_truth``: the physical body (physics controllers only).
- ``/scdm/command``: the operator's commands (teleop lines, Live requests).
- ``/scdm/telemetry``: the body the measurements imply (the encoders' view: joint points
  from the measured lengths, and their error against the plan), computed when the
  recording closes, in batches, so that the inverse cable model stays off the control loop.

Log times are the controller's clock (virtual for a simulation) in nanoseconds.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import struct
import threading
from typing import IO, Any

import numpy as np
from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from scdm.errors import InputError, Problem
from scdm.hardware.telemetry import telemetry_from_measurements
from scdm.hardware.trajectory import ControllerTrajectory

PROFILE = "scdm"
CHUNK_BYTES = 64 * 1024
"""Bytes of messages written per chunk: what a killed run can lose at most."""
_NUMBERS = {"type": "array", "items": {"type": "number"}}
_MATRIX = {"type": "array", "items": _NUMBERS}
SCHEMAS: dict[str, dict[str, Any]] = {
    "/scdm/plan": {
        "title": "scdm.Plan",
        "type": "object",
        "properties": {
            "t": _NUMBERS,
            "period": {"type": "number"},
            "drum_angle": _NUMBERS,
            "joint_angles": {"type": "array", "items": _MATRIX},
            "joints": {"type": "array", "items": _MATRIX},
        },
    },
    "/scdm/target": {
        "title": "scdm.ActuatorTarget",
        "type": "object",
        "properties": {"index": {"type": "integer"}, "positions": _NUMBERS, "joints": _MATRIX},
    },
    "/scdm/measured": {
        "title": "scdm.ActuatorMeasurement",
        "type": "object",
        "properties": {
            "index": {"type": "integer"},
            "positions": _NUMBERS,
            "target": _NUMBERS,
        },
    },
    "/scdm/command": {
        "title": "scdm.Command",
        "type": "object",
        "properties": {"command": {"type": "string"}, "source": {"type": "string"}},
    },
    "/scdm/telemetry": {
        "title": "scdm.Telemetry",
        "type": "object",
        "properties": {
            "index": {"type": "integer"},
            "joints": _MATRIX,
            "joint_errors": _NUMBERS,
            "tracking_error": {"type": "number"},
            "tip_error": {"type": "number"},
        },
    },
    "/scdm/ground_truth": {
        "title": "scdm.GroundTruth",
        "type": "object",
        "properties": {
            "index": {"type": "integer"},
            "joints": _MATRIX,
            "planned_joints": _MATRIX,
            "joint_angles": _MATRIX,
            "tensions": _NUMBERS,
            "slack": {"type": "array", "items": {"type": "boolean"}},
            "drum_angle": {"type": "number"},
            "drum_torque": {"type": "number"},
            "clearance": {"type": "number"},
            "nearest": {"type": "string"},
            "contacts": {"type": "array", "items": {"type": "object"}},
        },
    },
}


class RunRecorder:
    """Writes one run to an MCAP file; thread-safe (the controller's worker writes).

    Args:
        output: a path or a binary file open for writing.
        metadata: strings stored with the run (scene name, controller, ...).
        replace: write over a file of that name (False: refuse it, an ``InputError``).
    """

    def __init__(
        self,
        output: str | pathlib.Path | IO[bytes],
        *,
        metadata: dict[str, str],
        replace: bool = True,
    ) -> None:
        self.path = pathlib.Path(output) if isinstance(output, str | pathlib.Path) else None
        """The file written (None for a stream given)."""
        if isinstance(output, str | pathlib.Path):
            try:
                mode = "wb" if replace else "xb"  # xb: a name taken is refused, not truncated
                self._file: IO[bytes] = open(output, mode)  # noqa: SIM115 (closed by close())
            except OSError as exc:
                raise InputError(
                    Problem("--record", f"cannot write {output}: {exc.strerror}")
                ) from exc
            self._owned = True
        else:
            self._file, self._owned = output, False
        # Small chunks: a run that is killed keeps all but its last chunk (read_recording reads
        # a file without its summary record by record).
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES)
        self._writer.start(profile=PROFILE, library="scdm")
        self._writer.add_metadata("run", {str(k): str(v) for k, v in metadata.items()})
        self._channels: dict[str, int] = {}
        for topic, schema in SCHEMAS.items():
            schema_id = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
        self._sequence = 0
        self._lock = threading.Lock()
        self._closed = False
        self.error: str | None = None
        """Why the recording stopped early (a write failed), or None."""
        self._measured: list[tuple[float, int, np.ndarray, ControllerTrajectory]] = []

    def write(self, topic: str, time: float, message: dict[str, Any]) -> None:
        """One message on ``topic`` at ``time`` (s, the controller's clock)."""
        stamp = max(0, int(round(time * 1e9)))
        data = json.dumps(message, separators=(",", ":")).encode()
        with self._lock:
            if self._closed:
                return
            self._sequence += 1
            try:
                self._writer.add_message(
                    self._channels[topic],
                    log_time=stamp,
                    data=data,
                    publish_time=stamp,
                    sequence=self._sequence,
                )
            except OSError as exc:  # a full disk ends the recording, never the run
                self.error = f"recording stopped: {exc.strerror or exc}"
                self._closed = True
                self._file.close()

    def plan(self, trajectory: ControllerTrajectory, *, time: float) -> None:
        """The plan loaded at ``time`` (the clock of the targets that follow), once per run."""
        self.write(
            "/scdm/plan",
            time,
            {
                "t": trajectory.t.tolist(),
                "period": trajectory.period,
                "drum_angle": trajectory.drum_angle.tolist(),
                "joint_angles": trajectory.joint_angles.tolist(),
                "joints": trajectory.joints.tolist(),
            },
        )

    def target(
        self, time: float, index: int, positions: np.ndarray, *, joints: np.ndarray | None = None
    ) -> None:
        """A target delivered: its plan sample (-1: approach), positions and, for a streamed
        target, its planned joint points."""
        message: dict[str, Any] = {"index": index, "positions": positions.tolist()}
        if joints is not None:
            message["joints"] = np.asarray(joints).tolist()
        self.write("/scdm/target", time, message)

    def measured(
        self,
        time: float,
        index: int,
        positions: np.ndarray,
        target: np.ndarray,
        *,
        trajectory: ControllerTrajectory | None = None,
    ) -> None:
        """A measurement against its target; with the trajectory it is a sample of, its
        telemetry is written when the recording closes."""
        self.write(
            "/scdm/measured",
            time,
            {"index": index, "positions": positions.tolist(), "target": target.tolist()},
        )
        if trajectory is not None:
            with self._lock:
                self._measured.append((time, index, np.array(positions), trajectory))

    def _write_telemetry(self) -> None:
        with self._lock:
            measured, self._measured = self._measured, []
            if self._closed:
                return
        for run in _runs(measured):
            trajectory = run[0][3]
            index = np.clip([k for _, k, _, _ in run], 0, trajectory.n_samples - 1)
            positions = np.stack([p for _, _, p, _ in run])
            found = telemetry_from_measurements(trajectory, index=index, positions=positions)
            for (time, k, _, _), item in zip(run, found, strict=True):
                message = {
                    "index": k,
                    "joints": item.joints.tolist(),
                    "joint_errors": item.joint_errors.tolist(),
                    "tracking_error": item.tracking_error,
                    "tip_error": item.tip_error,
                }
                self.write("/scdm/telemetry", time, message)

    def close(self) -> None:
        """Write the telemetry of the measurements, then finish the file."""
        self._write_telemetry()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            except OSError as exc:
                self.error = f"recording not finished: {exc.strerror or exc}"
            finally:
                if self._owned:
                    self._file.close()


def _runs(
    measured: list[tuple[float, int, np.ndarray, ControllerTrajectory]],
) -> list[list[tuple[float, int, np.ndarray, ControllerTrajectory]]]:
    """Consecutive measurements of the same trajectory, grouped (one batch each)."""
    runs: list[list[tuple[float, int, np.ndarray, ControllerTrajectory]]] = []
    for item in measured:
        if runs and runs[-1][-1][3] is item[3]:
            runs[-1].append(item)
        else:
            runs.append([item])
    return runs


@dataclasses.dataclass(frozen=True)
class Recording:
    """A recorded run read back: every topic's messages in log-time order.

    Attributes:
        metadata: the run's metadata strings.
        messages: topic -> list of (log time in s, decoded message).
    """

    metadata: dict[str, str]
    messages: dict[str, list[tuple[float, dict[str, Any]]]]

    def times(self, topic: str) -> np.ndarray:
        return np.array([t for t, _ in self.messages.get(topic, [])])

    def field(self, topic: str, name: str) -> np.ndarray:
        """One field of every message of ``topic``, stacked into an array."""
        return np.array([m[name] for _, m in self.messages.get(topic, [])], dtype=float)


def read_recording(path: str | pathlib.Path) -> Recording:
    """Read a run written by :class:`RunRecorder`.

    Raises:
        InputError: not a readable MCAP file of scdm's.
    """
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(MAGIC))
            if head != MAGIC:
                raise ValueError("not an MCAP file")
            stream.seek(0)
            return _read_records(stream)
    except Exception as exc:  # OSError, JSON, or the mcap reader's own kinds of damage
        raise InputError(Problem(str(path), f"not a readable scdm recording: {exc}")) from exc


MAGIC = b"\x89MCAP0\r\n"


def _read_records(stream: IO[bytes]) -> Recording:
    """Every message, record by record: a file cut short (a killed run, a recording still
    being written) reads up to its last whole chunk."""
    messages: dict[str, list[tuple[float, dict[str, Any]]]] = {}
    metadata: dict[str, str] = {}
    topics: dict[int, str] = {}
    try:
        for record in StreamReader(stream, skip_magic=False).records:
            if isinstance(record, Metadata) and record.name == "run":
                metadata = dict(record.metadata)
            elif isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message) and record.channel_id in topics:
                topic = topics[record.channel_id]
                messages.setdefault(topic, []).append(
                    (record.log_time / 1e9, json.loads(record.data))
                )
    except (EndOfFile, RecordLengthLimitExceeded, InvalidMagic, EOFError, struct.error):
        if not topics:
            raise
    for items in messages.values():
        items.sort(key=lambda item: item[0])
    return Recording(metadata=metadata, messages=messages)


__all__ = ["SCHEMAS", "Recording", "RunRecorder", "read_recording"]
