"""The app's server refuses hostile values, framing and uploads (issue 22), without a browser.

Messages go through the path viser's websocket consumer takes: raw websocket
clients speaking viser's protocol, or :func:`scdm_app.server.viser_compat.dispatch`
(the consumer's own call, on the server's event loop) for values no wire can
carry (``10**300``). What must hold afterwards: the broadcast buffer, which
every browser that connects later downloads, stays encodable by msgpack (so
no browser is disconnected), every stored GUI value is one its input
accepts, and the app still answers (E-STOP included).
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import tracemalloc
import urllib.error
import urllib.request
import uuid
from collections.abc import Iterator
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
import websockets.sync.client as ws_client
import zstandard
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from viser._gui_handles import GuiProgressBarHandle
from websockets.exceptions import ConnectionClosed

from scdm import Scene
from scdm.hardware.wire import STANDARD_BAUDS
from scdm.scene import app_scene_path
from scdm.scene.bounds import MAX_COORDINATE, MAX_SCENE_BYTES
from scdm_app import App
from scdm_app._units import MM
from scdm_app.server import viser_compat as compat
from scdm_app.server.guard import (
    MAX_UPLOAD_PARTS,
    MAX_UPLOADS,
    UPLOAD_IDLE_S,
    Refusal,
    check_value,
)
from scdm_app.server.origin import FRAME_HEADERS, MAX_MESSAGE_BYTES
from tests._helpers import sent_pose, serve, wait_for, websocket_handshake

PART = 512 * 1024  # what viser's browser sends per upload part


# -- a raw websocket client speaking viser's protocol -----------------------------------------


class RawClient:
    """A websocket client as viser's browser is one: it connects, reports a camera, reads.

    A thread reads every message the server sends (decoded), so the server's
    producers never block on it; :attr:`closed` holds the close code if the
    server closed it.
    """

    def __init__(self, port: int, *, origin: str | None = None) -> None:
        headers = {"Origin": origin} if origin is not None else None
        self.ws = ws_client.connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            additional_headers=headers,
            max_size=None,
            open_timeout=30,
        )
        self.messages: list[dict[str, Any]] = []
        self.closed: int | None = None
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        self.send(
            {
                "type": "ViewerCameraMessage",
                "wxyz": [1.0, 0.0, 0.0, 0.0],
                "position": [3.0, 3.0, 3.0],
                "fov": 1.0,
                "near": 0.01,
                "far": 1000.0,
                "image_height": 600,
                "image_width": 800,
                "look_at": [0.0, 0.0, 0.0],
                "up_direction": [0.0, 0.0, 1.0],
            }
        )

    def _read(self) -> None:
        unzip = zstandard.ZstdDecompressor()
        try:
            for raw in self.ws:
                assert isinstance(raw, bytes)
                size = int.from_bytes(raw[:8], "little")
                packed = int.from_bytes(raw[8:16], "little")
                inner = unzip.decompress(raw[16 : 16 + packed], max_output_size=size)
                batch = msgspec.msgpack.decode(inner)
                with self._lock:
                    self.messages.extend(batch["messages"])
        except ConnectionClosed as exc:
            self.closed = exc.rcvd.code if exc.rcvd is not None else -1
        finally:
            if self.closed is None:
                self.closed = -1 if self.ws.close_code is None else self.ws.close_code

    def send(self, message: dict[str, Any]) -> None:
        self.ws.send(msgspec.msgpack.encode(message))

    def received(self, kind: str) -> list[dict[str, Any]]:
        with self._lock:
            return [m for m in self.messages if m.get("type") == kind]

    def close(self) -> None:
        self.ws.close()
        self._thread.join(10)


@contextlib.contextmanager
def raw_clients(app: App, count: int) -> Iterator[list[RawClient]]:
    before = set(app.server.get_clients())
    clients = [RawClient(app.server.get_port()) for _ in range(count)]
    try:
        assert wait_for(lambda: len(set(app.server.get_clients()) - before) == count, 30)
        yield clients
    finally:
        for c in clients:
            c.close()


def client_ids(app: App, before: set[int]) -> list[int]:
    return sorted(set(app.server.get_clients()) - before)


def gui_update(handle: Any, value: Any) -> dict[str, Any]:
    return {
        "type": "GuiUpdateMessage",
        "uuid": compat.handle_uuid(handle),
        "updates": {"value": value},
    }


def assert_buffer_encodable(app: App) -> None:
    messages = compat.broadcast_messages(app.server)
    assert compat.unencodable(messages) == []


@pytest.fixture(scope="module")
def app() -> Iterator[App]:
    with serve(Scene.load(app_scene_path())) as a:  # as scdm-app serves: Origin checked
        yield a


def estop_answers(app: App, client_id: int) -> bool:
    """The E-STOP button still works: browser ``client_id`` presses it (no controller): said so."""
    app.panels.notices.clear()  # a bounded deque: counting entries would not work when full
    compat.dispatch(
        app.server,
        client_id,
        compat.GuiUpdateMessage(compat.handle_uuid(app.device.estop), {"value": True}),
    )
    return wait_for(
        lambda: (
            ("E-stop", f"Pressed by browser {client_id}; no controller is connected.")
            in list(app.panels.notices)
        ),
        10.0,
    )


# -- every input is bounded ------------------------------------------------------------------


def server_inputs(app: App) -> dict[str, Any]:
    return compat.input_handles(app.server.gui)


def test_every_number_input_has_finite_bounds_and_baud_is_a_list(app: App) -> None:
    numbers = [
        h
        for h in server_inputs(app).values()
        if isinstance(h, viser.GuiNumberHandle | viser.GuiSliderHandle)
    ]
    assert len(numbers) >= 8
    for handle in numbers:
        assert handle.min is not None and handle.max is not None, handle.label
        assert math.isfinite(handle.min) and math.isfinite(handle.max), handle.label
    assert app.panels.step.max == MAX_COORDINATE
    assert tuple(app.panels.position.max) == (MAX_COORDINATE,) * 3
    baud = app.device.baud
    assert isinstance(baud, viser.GuiDropdownHandle)
    assert tuple(baud.options) == tuple(str(b) for b in STANDARD_BAUDS)


def test_the_guard_is_installed_and_a_server_without_it_is_refused(app: App) -> None:
    assert compat.guard_installed(app.server)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        assert not compat.guard_installed(server)
        ws = server._websock_server
        del ws._incoming_handlers[compat.GuiUpdateMessage]  # a viser that dispatches otherwise
        with pytest.raises(compat.ViserCompatError, match="GuiUpdateMessage"):
            App(server, Scene.load(app_scene_path()))
    finally:
        server.stop()


# -- hostile values through the real message path --------------------------------------------

HOSTILE = st.one_of(
    st.sampled_from(
        [10**300, -(10**300), 2**63, 2**64, -(2**63) - 1, 1e308, -1e308, 1e300, 0, -1, 0.0]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.booleans(),
    st.none(),
    st.text(max_size=30),
    st.just("1" * 300),
    st.just("x" * 5000),
    st.binary(max_size=20),
    st.lists(st.floats(allow_nan=True), max_size=4),
    st.lists(st.integers(min_value=-(10**300), max_value=10**300), min_size=3, max_size=3),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)


@pytest.fixture(scope="module")
def observers(app: App) -> Iterator[tuple[int, list[RawClient]]]:
    """Two raw clients: the sender (its id) and an observer that must stay connected."""
    before = set(app.server.get_clients())
    with raw_clients(app, 2) as clients:
        sender = client_ids(app, before)[0]
        yield sender, clients


@settings(max_examples=120, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_hostile_values_to_every_input_are_refused_and_every_browser_stays(
    app: App, observers: tuple[int, list[RawClient]], data: st.DataObject
) -> None:
    sender, clients = observers
    inputs = server_inputs(app)
    key = data.draw(st.sampled_from(sorted(inputs)), label="input")
    handle = inputs[key]
    value = data.draw(HOSTILE, label="value")
    if isinstance(handle, viser.GuiButtonHandle) and value is True:
        value = 1  # a real click is an action, not a hostile value; 1 is refused
    updates: dict[str, Any] = {"value": value}
    if data.draw(st.booleans(), label="extra key"):
        updates[data.draw(st.sampled_from(["update_cb", "removed", "props", "sync_cb"]))] = None
    try:
        accepted = check_value(handle, value)
        refused = len(updates) > 1
    except Refusal:
        accepted, refused = None, True
    before = compat.handle_value(handle)
    # The guard's decision alone: the app's callbacks run on viser's thread pool, and one
    # that answers a value by putting it back (a jog switch outside Live) raced this read
    # (CI: True accepted, False read). They are detached for the dispatch.
    callbacks, detached = handle._impl.update_cb, []
    handle._impl.update_cb = detached
    try:
        compat.dispatch(app.server, sender, compat.GuiUpdateMessage(key, updates))
        stored = compat.handle_value(handle)
        assert handle._impl.update_cb is detached  # nothing but the value was set
    finally:
        handle._impl.update_cb = callbacks
    if refused:
        assert stored == before
    elif not isinstance(handle, viser.GuiButtonHandle):
        assert stored == accepted
    assert_buffer_encodable(app)
    assert all(c.closed is None for c in clients), [c.closed for c in clients]


def test_after_the_hostile_values_the_app_still_answers(
    app: App, observers: tuple[int, list[RawClient]]
) -> None:
    sender, clients = observers
    assert app.wait_idle(60)
    assert estop_answers(app, sender)
    for handle in server_inputs(app).values():  # what is stored is what its input accepts
        # A progress bar is shown, never set by a browser: the guard refuses every value.
        shown_only = viser.GuiButtonHandle | viser.GuiUploadButtonHandle | GuiProgressBarHandle
        if not isinstance(handle, shown_only):
            check_value(handle, compat.handle_value(handle))
    late = RawClient(app.server.get_port())  # a browser that connects now gets the backlog
    try:
        assert wait_for(
            lambda: len(late.received("GuiUpdateMessage")) > 0 or len(late.messages) > 50, 30
        )
        assert late.closed is None
    finally:
        late.close()
    assert all(c.closed is None for c in clients)


def test_a_second_client_stays_connected_after_a_300_digit_baud(app: App) -> None:
    """Over the socket, as the browser sends it: 300 typed digits arrive as the float 1e300."""
    before = set(app.server.get_clients())
    with raw_clients(app, 2) as (attacker, observer):
        attacker_id = client_ids(app, before)[0]
        device, panels = app.device, app.panels
        baud = device.baud.value
        attacker.send(gui_update(device.baud, 1e300))
        attacker.send(gui_update(device.baud, "1" * 300))
        attacker.send(gui_update(panels.selected, 1e300))
        attacker.send(gui_update(panels.step, 1e308))
        attacker.send(gui_update(panels.alpha, float("nan")))
        attacker.send(gui_update(panels.position, [1e300, 0.0, 0.0]))
        attacker.send(
            {
                "type": "SceneNodeClickMessage",
                "name": "/path/points",
                "instance_index": 2**63,
                "screen_pos": [0.0, 0.0],
                "ray_origin": [0, 0, 0],
                "ray_direction": [1, 0, 0],
                "modifier": None,
            }
        )
        assert wait_for(
            lambda: (
                app.guard.refusals >= 7
                and len(
                    [m for m in attacker.received("NotificationShowMessage") if "refused" in str(m)]
                )
                >= 6
            ),
            20,
        )
        assert device.baud.value == baud and str(baud) in {str(b) for b in STANDARD_BAUDS}
        assert app.panels.step.value <= MAX_COORDINATE
        # The sender's boxes snap back: it is sent the server's value, only it.
        resets = [
            m
            for m in attacker.received("GuiUpdateMessage")
            if m["uuid"] == compat.handle_uuid(device.baud)
        ]
        assert resets and resets[-1]["updates"]["value"] == baud
        notes = attacker.received("NotificationShowMessage")
        assert any("Baud" in str(m) for m in notes)
        assert not any("refused" in str(m) for m in observer.received("NotificationShowMessage"))
        assert_buffer_encodable(app)
        # The observer stays connected and keeps receiving the shared state.
        seen = len(observer.messages)
        panels.status.content = "still here"
        assert wait_for(lambda: len(observer.messages) > seen, 20)
        assert observer.closed is None and attacker.closed is None
        assert attacker_id in app.server.get_clients()
        assert estop_answers(app, attacker_id)


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    position=st.tuples(*[st.one_of(st.floats(), st.sampled_from([1e300, -1e308, 2e3]))] * 3),
    wxyz=st.one_of(st.just((1.0, 0.0, 0.0, 0.0)), st.tuples(*[st.floats()] * 4)),
)
def test_hostile_gizmo_poses_are_refused_and_the_path_stays_bounded(
    app: App, observers: tuple[int, list[RawClient]], position: tuple, wxyz: tuple
) -> None:
    sender, clients = observers
    name = app.gizmo.name
    path = app.editor.path.copy()
    for message in (
        compat.TransformControlsDragStartMessage(name),
        compat.TransformControlsUpdateMessage(name, wxyz, position),
        compat.TransformControlsDragEndMessage(name),
    ):
        compat.dispatch(app.server, sender, message)
    assert app.wait_frame(30)
    now = app.editor.path
    assert np.isfinite(now).all() and np.abs(now).max() <= MAX_COORDINATE
    ok = all(math.isfinite(v) for v in (*position, *wxyz))
    if not ok or max(abs(v) for v in position) > MAX_COORDINATE * MM:
        np.testing.assert_array_equal(now, path)
    assert_buffer_encodable(app)
    assert all(c.closed is None for c in clients)
    if not np.array_equal(now, path):
        app.undo()


def test_a_step_or_drag_beyond_the_scene_bound_is_refused_where_it_is(app: App) -> None:
    path = app.editor.path.copy()
    app.step_move(step=1e308, alpha_deg=0.0, beta_deg=0.0)
    title, body = app.panels.notices[-1]
    assert title == "Step move" and body.startswith("Step length (mm): ")
    assert f"path[{len(path)}]" in body and "outside the scene's bounds" in body
    app.step_move(step=float("inf"), alpha_deg=0.0, beta_deg=0.0)
    assert app.panels.notices[-1][1].startswith("Step length (mm): must be a positive number")
    app.step_move(step=10.0, alpha_deg=float("nan"), beta_deg=0.0)
    assert app.panels.notices[-1][1].startswith("Alpha (deg): ")
    np.testing.assert_array_equal(app.editor.path, path)
    app.select(3)
    handle = app.gizmo
    target = sent_pose(handle, (1e300 / MM, 0.0, 0.0))
    event = type("E", (), {"target": target, "phase": "update", "client_id": 7, "client": None})
    app.handle_gizmo(event)
    title, body = app.panels.notices[-1]
    assert title == "Drag refused" and "outside the scene's bounds" in body
    assert app.wait_idle(60)
    np.testing.assert_array_equal(app.editor.path, path)
    assert app.frame is not None and app.frame.valid
    assert not any(t == "Internal error" for t, _ in app.panels.notices)


def test_baud_outside_the_standard_rates_is_refused_with_its_field(app: App) -> None:
    from scdm import InputError

    device = app.device
    for bad in ("0", "1" * 300, "-9600", "abc"):
        device.baud._impl.value = bad  # what a guard-less viser would have stored
        with pytest.raises(InputError, match=r"^Baud: .* is not a standard rate"):
            device.baudrate()
    device.baud.value = "115200"
    assert device.baudrate() == 115_200
    device.baud.value = "460800"


# -- uploads -----------------------------------------------------------------------------------


def start(app: App, cid: int, size: int, parts: int, name: str = "scene.json") -> str:
    key = uuid.uuid4().hex
    compat.dispatch(
        app.server,
        cid,
        compat.FileTransferStartUpload(
            compat.handle_uuid(app.panels.upload), key, name, "application/json", parts, size
        ),
    )
    return key


def part(app: App, cid: int, key: str, index: int, content: bytes) -> None:
    compat.dispatch(
        app.server,
        cid,
        compat.FileTransferPart(compat.handle_uuid(app.panels.upload), key, index, content),
    )


def acks_kept(app: App) -> int:
    return sum(
        isinstance(m, compat.FileTransferPartAck) for m in compat.broadcast_messages(app.server)
    )


def test_uploads_are_bounded_before_they_are_buffered(app: App) -> None:
    """Every attack of the probe, through the consumer's path: the server keeps < 50 MB."""
    app.panels.notices.clear()
    assert app.wait_idle(120)  # what is traced is the uploads', not a plan's computing
    app.device.wait_verdict(120)  # nor the Send verdict's (it plans what Send would send)
    before = set(app.server.get_clients())
    with raw_clients(app, 4) as clients:
        ids = client_ids(app, before)
        chunk = b" " * PART  # one object reused: the test itself holds 0.5 MB
        tracemalloc.start()
        try:
            base, _ = tracemalloc.get_traced_memory()
            # 1. A 300 MB file, declared as such: refused at its first message.
            key = start(app, ids[0], 300_000_000, 573, "big.json")
            for i in range(40):
                part(app, ids[0], key, i, chunk)
            assert app.guard.stats() == (0, 0)
            # 2. A 5 MB declaration followed by 300 MB of parts: dropped once past 5 MB.
            key = start(app, ids[0], MAX_SCENE_BYTES, 10, "liar.json")
            for i in range(600):
                part(app, ids[0], key, i % 10, chunk)
            assert app.guard.stats() == (0, 0)
            # 3. Three unfinished transfers near the bound, and a fourth refused.
            keys = [start(app, ids[k], MAX_SCENE_BYTES, 10, f"u{k}.json") for k in range(3)]
            for k, key in enumerate(keys):
                for i in range(9):
                    part(app, ids[k], key, i, chunk)
            assert app.guard.stats() == (MAX_UPLOADS, 3 * 9 * PART)
            start(app, ids[3], 1000, 1, "fourth.json")
            assert app.guard.stats()[0] == MAX_UPLOADS
            # 4. A 100 KB scene in 1-byte parts: refused at once (too many parts).
            start(app, ids[3], 100_000, 100_000, "crumbs.json")
            assert app.guard.stats()[0] == MAX_UPLOADS
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        print(f"upload attacks: traced peak {(peak - base) / 1e6:.1f} MB over the start")
        assert peak - base < 50e6
        for k in range(3):  # their browsers leave: the transfers go with them
            app.guard.client_gone(ids[k])
        assert app.guard.stats() == (0, 0)
        assert acks_kept(app) == 0
        for name in ("big.json", "liar.json", "fourth.json", "crumbs.json"):
            title = f"Cannot open {name}"
            assert wait_for(lambda t=title: t in [t for t, _ in list(app.panels.notices)], 20)
        # The refusals and the progress reached the uploading browsers only.
        assert wait_for(lambda: len(clients[0].received("FileTransferPartAck")) >= 10, 20)
        assert wait_for(lambda: len(clients[3].received("FileTransferPartAck")) >= 2, 20)
        assert all(c.closed is None for c in clients)


def test_an_upload_over_the_socket_opens_the_scene_and_leaves_no_acknowledgement(
    app: App,
) -> None:
    app.open_scene(Scene.load(app_scene_path()))  # nothing unsaved: no prompt before the upload
    assert app.wait_idle(120) and not app.unsaved()
    data = json.loads(app_scene_path().read_text())
    text = json.dumps(data, indent=1).encode() + b" " * (3 * PART)  # four parts
    before = set(app.server.get_clients())
    with raw_clients(app, 2) as (uploader, observer):
        key = uuid.uuid4().hex
        button = compat.handle_uuid(app.panels.upload)
        count = -(-len(text) // PART)
        held = len(compat.broadcast_messages(app.server))
        uploader.send(
            {
                "type": "FileTransferStartUpload",
                "source_component_uuid": button,
                "transfer_uuid": key,
                "filename": "sent_over.json",
                "mime_type": "application/json",
                "part_count": count,
                "size_bytes": len(text),
            }
        )
        for i in range(count):
            uploader.send(
                {
                    "type": "FileTransferPart",
                    "source_component_uuid": button,
                    "transfer_uuid": key,
                    "part_index": i,
                    "content": text[i * PART : (i + 1) * PART],
                }
            )
        assert wait_for(lambda: app.scene.name == "sent_over", 30)
        assert app.wait_idle(60)
        acks = uploader.received("FileTransferPartAck")
        assert [a["transferred_bytes"] for a in acks][-1] == len(text) and len(acks) == count
        assert not observer.received("FileTransferPartAck")
        assert acks_kept(app) == 0
        assert len(compat.broadcast_messages(app.server)) < held + 200  # a scene's worth
        assert client_ids(app, before)
    app.open_scene(Scene.load(app_scene_path()))
    assert app.wait_idle(60)


def test_a_socket_message_past_the_size_bound_closes_only_that_connection(app: App) -> None:
    before = set(app.server.get_clients())
    with raw_clients(app, 2) as (sender, observer):
        observer_id = client_ids(app, before)[1]
        sender.ws.send(b"\x00" * (MAX_MESSAGE_BYTES + 1))
        assert wait_for(lambda: sender.closed is not None, 20)
        assert sender.closed == 1009  # message too big
        assert observer.closed is None
        assert estop_answers(app, observer_id)


def test_an_unfinished_upload_is_dropped_after_the_timeout(app: App) -> None:
    """By the guard's clock (a fake one here): no wall-clock wait."""
    now = [1000.0]
    real = app.guard.clock
    app.guard.clock = lambda: now[0]
    before = set(app.server.get_clients())
    try:
        with raw_clients(app, 2) as _:
            a, b = client_ids(app, before)
            key = start(app, a, 2 * PART, 2, "stalled.json")
            part(app, a, key, 0, b" " * PART)
            assert app.guard.stats() == (1, PART)
            now[0] += UPLOAD_IDLE_S - 1.0
            start(app, b, 10, 1, "other.json")  # any upload message looks at the clocks
            assert app.guard.stats()[0] == 2
            now[0] += 1.0
            start(app, b, 10, 1, "again.json")  # replaces b's own; a's has waited 30 s
            assert app.guard.stats() == (1, 0)
            assert wait_for(
                lambda: any("no part arrived" in body for _, body in list(app.panels.notices)), 20
            )
            part(app, a, key, 1, b" " * PART)  # too late: nothing is kept
            assert app.guard.stats() == (1, 0)
            assert app.guard.stats()[0] <= MAX_UPLOADS and MAX_UPLOAD_PARTS * PART > MAX_SCENE_BYTES
    finally:
        app.guard.clock = real
        for cid in client_ids(app, set()):
            app.guard.client_gone(cid)


@pytest.mark.wallclock
def test_an_unfinished_upload_is_dropped_by_the_timer_with_no_further_message(app: App) -> None:
    """The event loop's timer drops it even when the browser sends nothing more (10 s margin)."""
    idle = app.guard.upload_idle
    app.guard.upload_idle = 0.3
    before = set(app.server.get_clients())
    try:
        with raw_clients(app, 1) as _:
            (cid,) = client_ids(app, before)
            key = start(app, cid, 2 * PART, 2, "abandoned.json")
            part(app, cid, key, 0, b" " * PART)
            assert app.guard.stats()[0] == 1
            assert wait_for(lambda: app.guard.stats() == (0, 0), 10.0)
    finally:
        app.guard.upload_idle = idle


# -- framing -----------------------------------------------------------------------------------


def test_every_http_response_refuses_framing(app: App) -> None:
    port = app.server.get_port()
    for path in ("/", "/index.html", "/no/such/file"):
        try:
            response = urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=30)
            headers = response.headers
        except urllib.error.HTTPError as exc:
            headers = exc.headers
        for name, value in FRAME_HEADERS.items():
            assert headers.get_all(name) == [value], (path, name)
    # A websocket handshake from a foreign page: refused by the Origin check, headers too.
    status, headers = websocket_handshake(port, "http://evil.example")
    assert status == 403
    assert headers.get("X-Frame-Options") == "DENY"
    assert headers.get("Content-Security-Policy") == "frame-ancestors 'none'"


# -- control over the socket: two raw clients --------------------------------------------------


def _press(handle: Any) -> dict[str, Any]:
    return gui_update(handle, True)  # what the browser sends for a button's click


def test_over_the_socket_a_watcher_changes_nothing_of_the_robot_it_watches() -> None:
    """Two raw websocket clients, as two browsers: every control of the robot is the holder's.

    The watcher tries each control (and the emergency hand-over last); nothing it sends
    reaches the robot, its settings, the path or the scene, until it takes over.
    """
    with serve(Scene.load(app_scene_path())) as app:
        device, panels = app.device, app.panels
        before = set(app.server.get_clients())
        with raw_clients(app, 2) as (holder, watcher):
            holder_id, watcher_id = client_ids(app, before)
            holder.send(gui_update(device.mode, "simulated"))
            holder.send(_press(device.connect))
            assert wait_for(lambda: device.robot.holder() == holder_id, 30)
            controller = device.robot.controller
            path, scene = app.editor.path.copy(), app.scene
            settings = dict(device.robot.settings)
            tries = [
                gui_update(device.mode, "serial"),
                gui_update(device.port, "/dev/ttyS9"),
                gui_update(device.baud, "9600"),
                gui_update(device.range, "to the Send target"),
                gui_update(device.send_target, 300.0),
                gui_update(device.live_speed, 1.0),
                gui_update(device.live, True),
                gui_update(panels.scene_picker, "feeder_cavity"),
                gui_update(panels.head, 700.0),
                _press(device.send),
                _press(device.reset),
                _press(device.take),
                _press(device.release),
                _press(panels.step_button),
                _press(panels.insert),
                _press(panels.delete),
                _press(panels.play),
                _press(device.connect),  # Disconnect
            ]
            for message in tries:
                watcher.send(message)
            assert wait_for(
                lambda: len([m for m in watcher.received("NotificationShowMessage")
                             if "watching" in str(m) or "holds control" in str(m)]) >= 12,
                30,
            )  # fmt: skip
            assert app.wait_idle(60)
            assert device.robot.controller is controller and device.robot.holder() == holder_id
            assert device.live_loop is None and controller.status().n_targets == 0
            assert device.robot.settings == settings
            assert app.scene is scene and np.array_equal(app.editor.path, path)
            assert not app.playing
            # The emergency hand-over: logged, and control is the watcher's from then on.
            watcher.send(_press(device.take_over_button))
            assert wait_for(lambda: device.robot.holder() == watcher_id, 30)
            taken = [e.body for e in panels.log.entries if e.title == "Control taken over"]
            assert taken == [
                f"Browser {watcher_id} took control of the robot from browser {holder_id}; "
                "the robot was stopped."
            ]
            holder.send(gui_update(device.live_speed, 0.3))  # refused: it watches now
            watcher.send(gui_update(device.live_speed, 0.8))
            assert wait_for(lambda: device.robot.settings["speed"] == 0.8, 30)
            assert device.live_speed.value == 0.8
            holder.send(_press(device.estop))  # the emergency stop stays everyone's
            assert wait_for(lambda: controller.status().state.startswith("estop"), 30)
            device.disconnect()


def _every_prop_hint() -> list[tuple[str, Any]]:
    """(name, hint) of every assignable prop of viser's scene and GUI messages."""
    import typing

    from viser import _messages

    hints: dict[tuple[str, str], Any] = {}
    for cls in vars(_messages).values():
        if isinstance(cls, type) and cls.__name__.endswith("Props"):
            for name, hint in typing.get_type_hints(cls).items():
                hints.setdefault((name, repr(hint)), hint)
    return [(name, hint) for (name, _), hint in sorted(hints.items())]


PROP_HINTS = _every_prop_hint()
cast_value = st.one_of(
    st.booleans(),
    st.integers(-300, 300),
    st.floats(allow_nan=False, width=32),
    st.text(max_size=3),
    st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)),
    st.tuples(st.integers(0, 400), st.integers(0, 400), st.integers(0, 400)),
    st.lists(st.floats(-2.0, 300.0), min_size=1, max_size=6).map(np.array),
    st.lists(st.integers(-5, 400), min_size=1, max_size=6).map(np.array),
    st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=1, max_size=3).map(tuple),
)


@given(prop=st.sampled_from(PROP_HINTS), value=cast_value)
def test_the_table_casts_every_prop_as_viser_does(prop: tuple[str, Any], value: Any) -> None:
    # The app replaces viser's cast of assigned props (a millisecond of a 100-link drag
    # frame) by a table: for every hint viser's messages have, it must cast as viser does.
    name, hint = prop
    assert len(PROP_HINTS) > 50
    probe = compat._ViserProbe()
    theirs = _outcome(compat._viser_cast, probe, hint, value, name)
    ours = _outcome(compat._table_cast, probe, hint, value, name)
    assert compat._same_cast(theirs, ours), (name, hint, value, theirs, ours)


def _outcome(cast: Any, *args: Any) -> Any:
    """What a cast returns, or the type of what it raises (a value viser cannot cast)."""
    try:
        with np.errstate(all="ignore"):
            return cast(*args)
    except Exception as exc:
        return f"raised {type(exc).__name__}"


def test_the_app_casts_props_by_the_table_and_viser_still_receives_them() -> None:
    with serve(Scene.load(app_scene_path()), origin_checked=False) as app:
        method = viser._assignable_props_api.AssignablePropsBase._cast_value_recursive
        assert method is compat._table_cast
        links = app.view.nodes["links"]
        n = len(links.batched_positions)
        links.batched_colors = np.full((n, 3), 0.5)  # floats in [0, 1] become uint8 colours
        assert links.batched_colors.dtype == np.uint8 and (links.batched_colors == 127).all()
        links.batched_positions = np.ones((n, 3))
        assert links.batched_positions.dtype == np.float32
