"""What a browser may send: every GUI value, gizmo pose and upload is checked before viser keeps it.

viser stores a browser's GUI value and rebroadcasts it to every other browser
before any app callback runs, and a value msgpack cannot encode (``1e300``
typed into an int box becomes a 300-digit int) then closes every browser's
connection, E-STOP included, until the server restarts. So the app decides
first: :class:`InputGuard` sees each incoming message through the hook of
:mod:`.viser_compat` and lets viser have it only when it is acceptable.

- A GUI update may set ``value`` only (viser would set any attribute of its
  handle state a client names, its callbacks included), and the value must
  fit its input: a finite number within the box's own ``min``/``max`` (an
  integer where the box holds one), a dropdown's option, a bool for a
  checkbox, ``True`` for a button, text of at most :data:`MAX_TEXT_INPUT`
  characters. A refused value is not stored; the browser that sent it gets
  its box reset to the server's value and a notification naming the field.
- A gizmo (transform control) pose must be finite and within the scene's
  coordinate bound (:data:`scdm.scene.bounds.MAX_COORDINATE`); a refused pose
  is put back for the browser that sent it.
- Any other message is refused if it holds a non-finite float or an int
  outside 64 bits (what msgpack can encode).
- Uploads are received here, not by viser: a transfer whose declared size
  exceeds :data:`~scdm.scene.bounds.MAX_SCENE_BYTES` is refused at its first
  message, at most :data:`MAX_UPLOADS` run at once and together declare at
  most :data:`MAX_UPLOAD_BYTES`, a browser's new upload replaces its
  unfinished one, a transfer with no part for :data:`UPLOAD_IDLE_S` seconds is
  dropped, a part beyond the declared size ends the transfer, and progress
  goes to the uploading browser only (viser kept every part's
  acknowledgement in the broadcast buffer that every later browser
  downloads). A finished upload reaches the upload button's callbacks as
  viser would deliver it.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from scdm.scene.bounds import MAX_COORDINATE, MAX_SCENE_BYTES

from .._markup import MAX_TEXT_CHARS
from .._units import MM
from .viser_compat import (
    FileTransferPart,
    FileTransferStartUpload,
    GuiUpdateMessage,
    TransformControlsUpdateMessage,
    call_later,
    deliver_upload,
    handle_uuid,
    handle_value,
    input_handles,
    is_transform_control,
    off_loop,
    reset_input,
    reset_pose,
    upload_progress,
)

MAX_TEXT_INPUT = 2_000
"""Longest text a browser may put into a text box (characters)."""
UNBOUNDED_LIMIT = 1e9
"""Magnitude refused in a number box that has no ``min`` or ``max`` of its own."""
MAX_POSE_M = MAX_COORDINATE * MM
"""Largest gizmo coordinate accepted (display units, metres: the scene's bound)."""
MAX_UPLOADS = 3
"""Uploads received at once, over all browsers."""
MAX_UPLOAD_BYTES = MAX_UPLOADS * MAX_SCENE_BYTES
"""Bytes all unfinished uploads may declare together."""
MAX_UPLOAD_PARTS = 64
"""Most parts one upload may come in (viser's browser sends 512 KiB parts: 10 for 5 MB)."""
UPLOAD_IDLE_S = 30.0
"""Seconds an unfinished upload may wait for its next part before it is dropped."""
INT64 = 2**63

Refused = Callable[[int, str, str], None]
"""``refused(client_id, title, body)``: tell one browser what was refused and why."""


class Refusal(ValueError):
    """A value a browser sent that its input does not accept (the message says why)."""


def _number(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise Refusal(f"expected a number, got {type(value).__name__}")
    if isinstance(value, int) and not -INT64 <= value < INT64:
        raise Refusal(f"{_short(value)} is too large")
    number = float(value)
    if not math.isfinite(number):
        raise Refusal(f"{_short(value)} is not a finite number")
    return number


def _short(value: object) -> str:
    """A value for a message: numbers in short form, anything else quoted and cut."""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int):
        if abs(value) < 10**15:
            return str(value)
        return f"an integer of {len(str(abs(value)))} digits"
    if isinstance(value, float):
        return f"{value:.6g}"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _bounded(number: float, low: float | None, high: float | None, *, integral: bool) -> float:
    lo = -UNBOUNDED_LIMIT if low is None else float(low)
    hi = UNBOUNDED_LIMIT if high is None else float(high)
    if not lo <= number <= hi:
        raise Refusal(f"{number:.6g} is outside [{lo:g}, {hi:g}]")
    if integral and number != math.floor(number):
        raise Refusal(f"{number:.6g} is not a whole number")
    return number


def _vector(value: object, size: int, low: Any, high: Any) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != size:
        raise Refusal(f"expected {size} numbers")
    lows = low if isinstance(low, list | tuple) else (low,) * size
    highs = high if isinstance(high, list | tuple) else (high,) * size
    out = []
    for axis, item in enumerate(value):
        try:
            out.append(_bounded(_number(item), lows[axis], highs[axis], integral=False))
        except Refusal as exc:
            raise Refusal(f"component {axis}: {exc}") from None
    return tuple(out)


def check_value(handle: Any, value: object) -> object:
    """The value ``handle`` would hold if a browser sent ``value``, or :class:`Refusal`.

    Args:
        handle: a viser GUI input handle (its own ``min``, ``max``, ``options``
            are the bounds).
        value: what the browser sent.

    Returns:
        The value as the handle stores it (ints for an int box, a tuple for a vector).

    Raises:
        Refusal: the value does not fit the input; the message says why.
    """
    if isinstance(handle, viser.GuiUploadButtonHandle):
        raise Refusal("files arrive as uploads, not as values")
    if isinstance(handle, viser.GuiButtonHandle):
        if value is not True:
            raise Refusal("a button's click is True")
        return True
    if isinstance(handle, viser.GuiCheckboxHandle):
        if not isinstance(value, bool):
            raise Refusal(f"expected true or false, got {_short(value)}")
        return value
    if isinstance(handle, viser.GuiDropdownHandle | viser.GuiButtonGroupHandle):
        if not isinstance(value, str) or value not in tuple(handle.options):
            raise Refusal(f"{_short(value)} is not one of its options")
        return value
    if isinstance(handle, viser.GuiTextHandle):
        if not isinstance(value, str):
            raise Refusal(f"expected text, got {type(value).__name__}")
        if len(value) > MAX_TEXT_INPUT:
            raise Refusal(f"{len(value)} characters, at most {MAX_TEXT_INPUT}")
        return value
    if isinstance(handle, viser.GuiNumberHandle | viser.GuiSliderHandle):
        integral = isinstance(handle_value(handle), int)
        number = _bounded(_number(value), handle.min, handle.max, integral=integral)
        return int(number) if integral else number
    if isinstance(handle, viser.GuiMultiSliderHandle):
        if not isinstance(value, list | tuple) or len(value) != len(handle.value):
            raise Refusal(f"expected {len(handle.value)} numbers")
        return tuple(_bounded(_number(v), handle.min, handle.max, integral=False) for v in value)
    if isinstance(handle, viser.GuiVector3Handle):
        return _vector(value, 3, handle.min, handle.max)
    if isinstance(handle, viser.GuiVector2Handle):
        return _vector(value, 2, handle.min, handle.max)
    if isinstance(handle, viser.GuiRgbHandle | viser.GuiRgbaHandle):
        size = 3 if isinstance(handle, viser.GuiRgbHandle) else 4
        if not isinstance(value, list | tuple) or len(value) != size:
            raise Refusal(f"expected {size} colour components")
        for item in value:
            if isinstance(item, bool) or not isinstance(item, int) or not 0 <= item <= 255:
                raise Refusal("colour components are whole numbers 0 to 255")
        return tuple(value)
    raise Refusal(f"a {type(handle).__name__} is not an input this app accepts values for")


def check_pose(position: object, wxyz: object) -> str | None:
    """Why a gizmo pose a browser sent is refused (None: accepted)."""
    if not isinstance(position, list | tuple) or len(position) != 3:
        return "a position has 3 numbers"
    if not isinstance(wxyz, list | tuple) or len(wxyz) != 4:
        return "an orientation has 4 numbers"
    try:
        p = [_number(v) for v in position]
        q = [_number(v) for v in wxyz]
    except Refusal as exc:
        return str(exc)
    if max(abs(v) for v in p) > MAX_POSE_M:
        shown = ", ".join(f"{v / MM:.4g}" for v in p)
        return f"({shown}) mm is outside the scene's bounds of +-{MAX_COORDINATE:g} mm"
    if not 0.5 <= math.sqrt(sum(v * v for v in q)) <= 2.0:
        return "the orientation is not a rotation"
    return None


def wire_safe(value: object, depth: int = 0) -> bool:
    """Whether ``value`` holds only finite floats and 64-bit ints (what msgpack can encode)."""
    if depth > 16:
        return False
    if isinstance(value, bool) or value is None or isinstance(value, str | bytes):
        return True
    if isinstance(value, int):
        return -INT64 <= value < INT64
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list | tuple):
        return all(wire_safe(v, depth + 1) for v in value)
    if isinstance(value, dict):
        return all(wire_safe(v, depth + 1) for v in value.values())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return all(wire_safe(getattr(value, f.name), depth + 1) for f in dataclasses.fields(value))
    return True  # numpy arrays of decoded messages are sent as raw bytes


@dataclasses.dataclass
class _Transfer:
    client_id: int
    handle: Any
    filename: str
    size: int
    part_count: int
    parts: dict[int, bytes]
    received: int
    last: float


class InputGuard:
    """The app's :class:`~scdm_app.server.viser_compat.MessageGate`: checks what browsers send.

    Args:
        refused: tells one browser what was refused (called off the event loop).
        clock: seconds, monotonic (tests pass their own).
        upload_idle: seconds an unfinished upload may wait for a part.
    """

    def __init__(
        self,
        refused: Refused,
        *,
        clock: Callable[[], float] = time.monotonic,
        upload_idle: float = UPLOAD_IDLE_S,
    ) -> None:
        self._refused = refused
        self.clock = clock
        """Seconds, monotonic, that upload timeouts are measured in (tests pass their own)."""
        self.upload_idle = upload_idle
        self._lock = threading.Lock()
        self._transfers: dict[str, _Transfer] = {}
        self._armed_at: float | None = None  # when the scheduled check runs (real monotonic s)
        self._owned: dict[str, Callable[[int], str | None]] = {}  # uuid -> who may set it
        self.refusals = 0
        """Messages refused so far (tests)."""

    # -- the gate ------------------------------------------------------------------------

    def admit(self, server: viser.ViserServer, scope: Any, client_id: int, message: Any) -> bool:
        """Whether viser may handle ``message`` (see the module docstring)."""
        if isinstance(message, FileTransferStartUpload | FileTransferPart):
            if scope is server.gui:  # a connection's own scope sees the same message: once
                self._upload(server, client_id, message)
            return False
        if isinstance(message, GuiUpdateMessage):
            return self._gui_update(server, scope, client_id, message)
        if isinstance(message, TransformControlsUpdateMessage):
            problem = check_pose(message.position, message.wxyz)
            if problem is None:
                return True
            if scope is server.gui and is_transform_control(server, message.name):
                reset_pose(server, client_id, message.name)
                self._refuse(server, client_id, "Drag refused", f"The handle at {problem}.")
            return False
        if not wire_safe(message):
            self.refusals += 1
            return False
        return True

    def owned(self, handle: Any, refusal: Callable[[int], str | None]) -> None:
        """Only a browser ``refusal`` answers None for may set ``handle``; others are reset.

        For the inputs every browser shares and one controls (the robot's
        settings): refused here, the value is never stored or broadcast, so no
        snap-back can race with the controlling browser's own update.
        ``refusal`` runs on viser's message thread: it must be quick.
        """
        with self._lock:
            self._owned[handle_uuid(handle)] = refusal

    def client_gone(self, client_id: int) -> None:
        """Drop the unfinished uploads of a browser that left."""
        with self._lock:
            for key in [k for k, t in self._transfers.items() if t.client_id == client_id]:
                del self._transfers[key]

    # -- GUI values ----------------------------------------------------------------------

    def _gui_update(
        self, server: viser.ViserServer, scope: Any, client_id: int, message: Any
    ) -> bool:
        if scope is None or not isinstance(message.uuid, str):
            return True  # no such handle in this scope: viser ignores the message
        handle = input_handles(scope).get(message.uuid)
        if handle is None:
            return True
        label = str(getattr(handle, "label", "") or "an input")[:MAX_TEXT_CHARS]
        updates = message.updates
        try:
            if not isinstance(updates, dict) or set(updates) != {"value"}:
                keys = sorted(str(k)[:40] for k in updates) if isinstance(updates, dict) else []
                raise Refusal(f"a browser may set its value only, not {keys}")
            accepted = check_value(handle, updates["value"])
        except Refusal as exc:
            if not isinstance(handle, viser.GuiButtonHandle):
                reset_input(server, client_id, handle)
            self._refuse(
                server,
                client_id,
                f"{label}: value refused",
                f"{label}: {exc}; it keeps {_short(handle_value(handle))}.",
            )
            return False
        with self._lock:
            owner = self._owned.get(message.uuid)
        why = None if owner is None else owner(client_id)
        if why is not None:
            if not isinstance(handle, viser.GuiButtonHandle):
                reset_input(server, client_id, handle)
            self._refuse(server, client_id, "Watching", why)
            return False
        message.updates = {"value": accepted}
        return True

    def _refuse(self, server: viser.ViserServer, client_id: int, title: str, body: str) -> None:
        self.refusals += 1
        off_loop(server, self._refused, client_id, title, body)

    # -- uploads -------------------------------------------------------------------------

    def stats(self) -> tuple[int, int]:
        """``(unfinished uploads, bytes they hold)`` (tests, and the memory bound)."""
        with self._lock:
            return len(self._transfers), sum(t.received for t in self._transfers.values())

    def _upload(self, server: viser.ViserServer, client_id: int, message: Any) -> None:
        self._expire(server)
        if isinstance(message, FileTransferStartUpload):
            self._start(server, client_id, message)
        else:
            self._part(server, client_id, message)

    def _start(self, server: viser.ViserServer, client_id: int, message: Any) -> None:
        key, size, count = message.transfer_uuid, message.size_bytes, message.part_count
        name = message.filename if isinstance(message.filename, str) else "upload"
        name = name[:MAX_TEXT_CHARS]
        handle = input_handles(server.gui).get(str(message.source_component_uuid))
        well_formed = (
            isinstance(key, str)
            and 0 < len(key) <= 100
            and all(isinstance(v, int) and not isinstance(v, bool) for v in (size, count))
            and isinstance(handle, viser.GuiUploadButtonHandle)
        )
        if not well_formed:
            self.refusals += 1
            return
        refusal = None
        if size > MAX_SCENE_BYTES:
            refusal = f"The file has {size} bytes; a scene may have at most {MAX_SCENE_BYTES}."
        elif size < 0 or count < 0 or count > MAX_UPLOAD_PARTS or (count == 0) != (size == 0):
            refusal = f"A transfer of {size} bytes in {count} parts is not a file upload."
        with self._lock:
            if refusal is None:
                # One upload per browser: its new one replaces an unfinished one.
                for old in [k for k, t in self._transfers.items() if t.client_id == client_id]:
                    del self._transfers[old]
                declared = sum(t.size for t in self._transfers.values())
                if key in self._transfers:
                    refusal = "The transfer is already under way."
                elif len(self._transfers) >= MAX_UPLOADS or declared + size > MAX_UPLOAD_BYTES:
                    refusal = "Other browsers are uploading; try again in a moment."
                else:
                    self._transfers[key] = _Transfer(
                        client_id, handle, name, size, count, {}, 0, self.clock()
                    )
        if refusal is not None:
            upload_progress(server, client_id, message, max(size, 0), max(size, 0))
            self._refuse(server, client_id, f"Cannot open {name}", refusal)
            return
        if count == 0:
            self._finish(server, key)
        else:
            self._arm(server, self.upload_idle)

    def _part(self, server: viser.ViserServer, client_id: int, message: Any) -> None:
        key, index, content = message.transfer_uuid, message.part_index, message.content
        with self._lock:
            transfer = self._transfers.get(key) if isinstance(key, str) else None
            if transfer is None or transfer.client_id != client_id:
                return  # not this browser's transfer (or already dropped)
            problem = None
            if not isinstance(content, bytes):
                problem = "a part that is not bytes"
            elif isinstance(index, bool) or not isinstance(index, int):
                problem = "a part without an index"
            elif not 0 <= index < transfer.part_count or index in transfer.parts:
                problem = f"part {index} of {transfer.part_count} again or out of range"
            elif transfer.received + len(content) > transfer.size:
                problem = f"more than the {transfer.size} bytes it declared"
            if problem is not None:
                del self._transfers[key]
            else:
                assert isinstance(content, bytes) and isinstance(index, int)
                transfer.parts[index] = content
                transfer.received += len(content)
                transfer.last = self.clock()
            done = problem is None and len(transfer.parts) == transfer.part_count
        if problem is not None:
            upload_progress(server, client_id, message, transfer.size, transfer.size)
            self._refuse(
                server,
                client_id,
                f"Cannot open {transfer.filename}",
                f"The browser sent {problem}.",
            )
            return
        upload_progress(server, client_id, message, transfer.received, transfer.size)
        if done:
            self._finish(server, key)

    def _finish(self, server: viser.ViserServer, key: str) -> None:
        with self._lock:
            transfer = self._transfers.pop(key, None)
        if transfer is None:
            return
        content = b"".join(transfer.parts[i] for i in range(transfer.part_count))
        if len(content) != transfer.size:
            self._refuse(
                server,
                transfer.client_id,
                f"Cannot open {transfer.filename}",
                f"The browser sent {len(content)} bytes of the {transfer.size} it declared.",
            )
            return
        deliver_upload(server, transfer.client_id, transfer.handle, transfer.filename, content)

    def _arm(self, server: viser.ViserServer, delay: float) -> None:
        """Schedule an expiry check in ``delay`` s, unless one runs by then (however many
        parts arrive, few timers wait)."""
        delay = max(delay, 0.01)
        with self._lock:
            deadline = time.monotonic() + delay  # the loop's timers run in real time
            if self._armed_at is not None and self._armed_at <= deadline:
                return
            self._armed_at = deadline
        call_later(server, delay, lambda: self._tick(server))

    def _tick(self, server: viser.ViserServer) -> None:
        with self._lock:
            self._armed_at = None
        self._expire(server)
        with self._lock:
            lasts = [t.last for t in self._transfers.values()]
        if lasts:
            self._arm(server, min(lasts) + self.upload_idle - self.clock())

    def _expire(self, server: viser.ViserServer) -> None:
        """Drop every upload that waited :attr:`upload_idle` seconds or more for a part."""
        now = self.clock()
        with self._lock:
            stale = [t for t in self._transfers.values() if now - t.last >= self.upload_idle]
            self._transfers = {
                k: t for k, t in self._transfers.items() if now - t.last < self.upload_idle
            }
        for transfer in stale:
            self._refuse(
                server,
                transfer.client_id,
                f"Cannot open {transfer.filename}",
                f"The upload stopped: no part arrived for {self.upload_idle:g} s.",
            )


__all__ = [
    "INT64",
    "InputGuard",
    "MAX_POSE_M",
    "MAX_TEXT_INPUT",
    "MAX_UPLOADS",
    "MAX_UPLOAD_BYTES",
    "MAX_UPLOAD_PARTS",
    "Refusal",
    "UPLOAD_IDLE_S",
    "check_pose",
    "check_value",
    "wire_safe",
]
