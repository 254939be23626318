"""The app against hostile clients, without a browser: two gizmo drags, uploads, port names.

The browser-side checks (a page from another origin is refused, a hostile
file name cannot cover the EMERGENCY STOP button) are in test_app_e2e.py.
"""

from __future__ import annotations

import json
import types
from collections.abc import Iterator

import numpy as np
import pytest
import trimesh
import viser

from scdm import Scene, demo_scene_path
from scdm.scene.bounds import MAX_SCENE_BYTES
from scdm_app import App
from scdm_app._markup import md_text
from scdm_app._units import MM
from tests._helpers import call_back, sent_pose, serve


class Event:
    """What viser passes to a callback: the handle, the phase, the client."""

    def __init__(self, target: object, phase: str = "update", client_id: int | None = None) -> None:
        self.target, self.phase, self.client_id, self.client = target, phase, client_id, None


def gizmo(app: App, phase: str, client_id: int, point_mm: np.ndarray | None = None) -> None:
    handle = app.gizmo
    target = handle if point_mm is None else sent_pose(handle, point_mm)
    for cb in list(handle._impl_aux.update_cb):
        call_back(cb, Event(target, phase, client_id))


def upload(app: App, name: str, content: bytes) -> None:
    button = app.panels.upload
    button._impl.value = types.SimpleNamespace(name=name, content=content)  # what viser sets
    for cb in list(button._impl.update_cb):
        cb(Event(button))


@pytest.fixture(scope="module")
def app() -> Iterator[App]:
    with serve(Scene.load(demo_scene_path())) as a:  # as scdm-app serves: Origin checked
        yield a


def reopen(app: App) -> None:
    app.open_scene(Scene.load(demo_scene_path()))
    assert app.wait_idle(60)


def test_a_drag_moves_the_point_it_started_on_whatever_others_select(app: App) -> None:
    reopen(app)
    path = app.editor.path.copy()
    app.select(6)
    gizmo(app, "start", client_id=1)  # browser A grabs point 6
    target = path[6] + np.array([0.0, 40.0, 0.0])
    gizmo(app, "update", client_id=1, point_mm=target)
    app.select(2)  # browser B selects point 2 and inserts after it: A's point is now 7
    app.insert_after_selected()
    moved = path[6] + np.array([0.0, 80.0, 10.0])
    gizmo(app, "update", client_id=1, point_mm=moved)
    gizmo(app, "end", client_id=1)
    assert app.wait_idle(60)
    now = app.editor.path
    assert len(now) == len(path) + 1
    np.testing.assert_allclose(now[7], moved)
    np.testing.assert_allclose(now[3], (path[2] + path[3]) / 2)  # the new point stayed put
    np.testing.assert_allclose(np.delete(now, [3, 7], axis=0), np.delete(path, 6, axis=0))


def test_two_browsers_drag_two_points_at_once(app: App) -> None:
    reopen(app)
    path = app.editor.path.copy()
    app.select(4)
    gizmo(app, "start", client_id=1)
    app.select(9)
    gizmo(app, "start", client_id=2)
    a, b = path[4] + 25.0, path[9] - 25.0
    gizmo(app, "update", client_id=1, point_mm=a)
    gizmo(app, "update", client_id=2, point_mm=b)
    app.select(1)
    app.delete_selected()  # shifts both dragged points down by one
    gizmo(app, "update", client_id=1, point_mm=a + 1.0)
    gizmo(app, "update", client_id=2, point_mm=b + 1.0)
    gizmo(app, "end", client_id=1)
    gizmo(app, "end", client_id=2)
    assert app.wait_idle(60)
    np.testing.assert_allclose(app.editor.path[3], a + 1.0)
    np.testing.assert_allclose(app.editor.path[8], b + 1.0)
    assert not app.editor.in_gesture


def test_a_shift_by_another_browser_leaves_the_held_gizmo_where_the_hand_put_it(app: App) -> None:
    # The server writes the shared gizmo's pose; were it to write the dragged point's
    # last applied position whenever that point's index shifts, a pose the browser has
    # just sent could be overwritten before its update is read, and the move lost.
    reopen(app)
    app.select(6)
    gizmo(app, "start", client_id=1)
    assert app.wait_idle(60)
    held = tuple(float(v) for v in (app.editor.path[6] + np.array([30.0, -20.0, 5.0])) * MM)
    app.gizmo.position = held  # the browser's pose, its update not handled yet
    app.select(2)
    app.delete_selected()  # browser B: A's point is now 5
    assert app.wait_idle(60)
    np.testing.assert_array_equal(app.gizmo.position, held)
    gizmo(app, "update", client_id=1)
    gizmo(app, "end", client_id=1)
    assert app.wait_idle(60)
    np.testing.assert_allclose(app.editor.path[5] * MM, held)
    app.select(3)  # a new selection once the drag is over: the gizmo goes to it
    assert app.wait_idle(60)
    np.testing.assert_allclose(app.gizmo.position, app.editor.path[3] * MM)


def test_a_dragged_point_deleted_by_another_browser_moves_nothing_more(app: App) -> None:
    reopen(app)
    app.select(5)
    gizmo(app, "start", client_id=1)
    app.delete_selected()
    before = app.editor.path.copy()
    gizmo(app, "update", client_id=1, point_mm=before[5] + 50.0)
    gizmo(app, "end", client_id=1)
    assert app.wait_idle(60)
    np.testing.assert_array_equal(app.editor.path, before)


HOSTILE = (
    '<span style="position:fixed;top:0;left:0;width:100vw;height:100vh;z-index:99999;'
    'background:red">x</span>'
)


def test_a_hostile_file_name_is_shown_as_text(app: App) -> None:
    reopen(app)
    scene = demo_scene_path().read_bytes()
    upload(app, f"{HOSTILE}.json", scene)
    assert app.wait_idle(60)
    status = app.panels.status.content
    assert '<span style="position' not in status and "&#60;span" in status
    assert md_text(app.scene.name) in status


def test_markup_escaping_leaves_no_tag_link_or_table() -> None:
    text = md_text("<img src=x onerror=alert(1)> [a](javascript:x) | *b* \n# h \udcff")
    assert "<" not in text and ">" not in text and "](" not in text
    assert "|" not in text and "&#124;" in text and "\n" not in text and "\\" not in text
    text.encode("utf-8")


def test_uploads_past_the_size_limit_are_refused_unparsed(app: App) -> None:
    reopen(app)
    name = app.scene.name
    upload(app, "big.json", b" " * (MAX_SCENE_BYTES + 1))
    title, body = app.panels.notices[-1]
    assert title == "Cannot open big.json" and f"at most {MAX_SCENE_BYTES}" in body
    upload(app, "bad.json", b"\xff\xfe{}")
    assert "not UTF-8" in app.panels.notices[-1][1]
    assert app.scene.name == name


def test_an_uploaded_scene_cannot_read_server_files(app: App, tmp_path) -> None:
    reopen(app)
    stl = tmp_path / "private.stl"
    stl.write_bytes(trimesh.creation.box(extents=(10, 10, 10)).export(file_type="stl"))
    data = json.loads(demo_scene_path().read_text())
    for name in (str(stl), "../../../../" + str(stl), str(tmp_path / "missing.stl")):
        data["obstacles"] = [{"type": "mesh", "name": "m", "file": name}]
        upload(app, "mesh.json", json.dumps(data).encode())
        title, body = app.panels.notices[-1]
        assert title == "Cannot open mesh" and "mesh files are not read" in body
        assert str(tmp_path) not in body
    assert app.scene.name == "ccdhrm_demo"


def test_the_port_box_refuses_pyserial_urls(app: App) -> None:
    panel = app.device
    panel.mode.value = "serial"
    for port in ("socket://127.0.0.1:9", "spy:///dev/null?file=/tmp/x", "rfc2217://h:1"):
        panel.port.value = port
        for cb in list(panel.connect._impl.update_cb):
            cb(Event(panel.connect))
        title, body = app.panels.notices[-1]
        assert title == "Cannot connect" and "refused" in body
        assert panel.robot.controller is None
    panel.mode.value = "off"


def test_the_app_listens_on_loopback_by_default() -> None:
    from scdm_app._main import build_parser

    assert build_parser().parse_args([]).host == "127.0.0.1"


def test_a_plain_viser_server_is_unchanged_for_local_programs() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        assert server.get_port() > 0
    finally:
        server.stop()


def test_the_app_server_refuses_to_serve_when_the_origin_check_did_not_take(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """If viser started its websocket server by another name than the one hooked, the check
    would silently vanish: the factory sees that the bound server is unchecked and stops it."""
    import socket

    import websockets
    from viser.infra import _infra

    from scdm_app.server.origin import make_server, origin_checked
    from scdm_app.server.viser_compat import ViserCompatError

    checked = make_server(host="127.0.0.1", port=0)  # the hook is installed and takes
    try:
        assert origin_checked(checked.get_port())
    finally:
        checked.stop()
    monkeypatch.setattr(_infra, "websockets", websockets)  # viser reaches serve another way
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(ViserCompatError, match="without the Origin check"):
        make_server(host="127.0.0.1", port=port)
    with socket.socket() as again:  # stopped: nothing listens there
        assert again.connect_ex(("127.0.0.1", port)) != 0
