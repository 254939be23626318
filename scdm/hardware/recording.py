"""Every run recorded: an MCAP file of a controller's targets, measurements and ground truth.

A :class:`RunRecorder` writes JSON messages, each channel with a JSON schema,
so that Foxglove opens the file and plots any field, and
:func:`read_recording` reads it back into arrays. Topics:

- ``/scdm/plan``: once, the plan as played (times, joint angles, joint points).
- ``/scdm/target``: every actuator target sent (3N cable lengths mm, drum rad).
- ``/scdm/measured``: every measurement of the actuators, against its target.
- ``/scdm/ground_truth``: the physical body (physics controllers only).

Log times are the controller's clock (virtual for a simulation) in nanoseconds.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import threading
from typing import IO, Any

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from scdm.errors import InputError, Problem
from scdm.hardware.trajectory import ControllerTrajectory

PROFILE = "scdm"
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
        "properties": {"index": {"type": "integer"}, "positions": _NUMBERS},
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
    """

    def __init__(self, output: str | pathlib.Path | IO[bytes], *, metadata: dict[str, str]) -> None:
        if isinstance(output, str | pathlib.Path):
            try:
                self._file: IO[bytes] = open(output, "wb")  # noqa: SIM115 (closed by close())
            except OSError as exc:
                raise InputError(
                    Problem("--record", f"cannot write {output}: {exc.strerror}")
                ) from exc
            self._owned = True
        else:
            self._file, self._owned = output, False
        self._writer = Writer(self._file)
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

    def write(self, topic: str, time: float, message: dict[str, Any]) -> None:
        """One message on ``topic`` at ``time`` (s, the controller's clock)."""
        stamp = max(0, int(round(time * 1e9)))
        data = json.dumps(message, separators=(",", ":")).encode()
        with self._lock:
            if self._closed:
                return
            self._sequence += 1
            self._writer.add_message(
                self._channels[topic],
                log_time=stamp,
                data=data,
                publish_time=stamp,
                sequence=self._sequence,
            )

    def plan(self, trajectory: ControllerTrajectory) -> None:
        """The plan being played, once per run."""
        self.write(
            "/scdm/plan",
            float(trajectory.t[0]),
            {
                "t": trajectory.t.tolist(),
                "period": trajectory.period,
                "drum_angle": trajectory.drum_angle.tolist(),
                "joint_angles": trajectory.joint_angles.tolist(),
                "joints": trajectory.joints.tolist(),
            },
        )

    def target(self, time: float, index: int, positions: np.ndarray) -> None:
        self.write("/scdm/target", time, {"index": index, "positions": positions.tolist()})

    def measured(self, time: float, index: int, positions: np.ndarray, target: np.ndarray) -> None:
        self.write(
            "/scdm/measured",
            time,
            {"index": index, "positions": positions.tolist(), "target": target.tolist()},
        )

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            if self._owned:
                self._file.close()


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
    messages: dict[str, list[tuple[float, dict[str, Any]]]] = {}
    metadata: dict[str, str] = {}
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            for record in reader.iter_metadata():
                if record.name == "run":
                    metadata = dict(record.metadata)
            for _, channel, message in reader.iter_messages(log_time_order=True):
                messages.setdefault(channel.topic, []).append(
                    (message.log_time / 1e9, json.loads(message.data))
                )
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(Problem(str(path), f"not a readable scdm recording: {exc}")) from exc
    except Exception as exc:  # the mcap reader raises its own kinds for a damaged file
        raise InputError(Problem(str(path), f"not a readable scdm recording: {exc}")) from exc
    return Recording(metadata=metadata, messages=messages)


__all__ = ["SCHEMAS", "Recording", "RunRecorder", "read_recording"]
