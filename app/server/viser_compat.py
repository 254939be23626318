"""Every use of viser's private API, in one place, each checked when it is installed.

viser 1.1.1 stores and rebroadcasts whatever a browser sends before any app
callback sees it: a GUI value is cast with ``type(current)(sent)`` and pushed
into the persistent broadcast buffer, so ``1e300`` sent to an int box becomes
an int that msgpack cannot encode, and every browser's broadcast producer
then dies (close code 1011) until the server restarts. Uploads are buffered
part by part with no bound, and every part's acknowledgement is a persistent
broadcast message that each later browser downloads. The public API has no
hook before any of this, so this module reaches in:

- :func:`install_serve_hook` replaces the name ``websockets`` inside
  ``viser.infra._infra`` by a proxy whose ``asyncio.server.serve`` lets a hook
  change the arguments viser starts its server with (the Origin check, the
  response headers and the message size bound of :mod:`.origin`).
- :func:`install_message_guard` wraps the incoming-message dispatch of one
  server (``WebsockServer._handle_incoming_message``) and of each of its
  connections, so that every message a browser sends passes the app's
  :class:`MessageGate` before viser handles (stores, broadcasts) it. It checks
  at once that viser still dispatches through these names and refuses (raises
  :class:`ViserCompatError`) otherwise, so the app never runs unguarded.
- :func:`install_fast_prop_casts` replaces ``AssignablePropsBase._cast_value_recursive``
  by the same casts read from a table: viser compares each assigned value's type
  hint with four freshly subscripted ``npt.NDArray[...]`` aliases (about 5 us
  each), so every prop assignment, unchanged ones too, cost about 30 us, a
  millisecond of a 100-link drag frame. It checks at install that the table
  casts as viser's own method does, and leaves viser's in place otherwise.
- The remaining helpers send one message to one browser (a refused box's
  value, a gizmo's pose, an upload's progress), hand a finished upload to its
  button's callbacks as viser would, and read the broadcast buffer (tests).

Nothing here decides what is acceptable: that is :mod:`.guard`.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import inspect
import threading
from collections.abc import Callable, Coroutine, Sequence
from typing import Any, Protocol

import msgspec
import numpy as np
import numpy.typing as npt
import viser
from viser import _assignable_props_api as _props_api
from viser import _messages

GuiUpdateMessage = _messages.GuiUpdateMessage
TransformControlsUpdateMessage = _messages.TransformControlsUpdateMessage
FileTransferStartUpload = _messages.FileTransferStartUpload
FileTransferPart = _messages.FileTransferPart
FileTransferPartAck = _messages.FileTransferPartAck
TransformControlsDragStartMessage = _messages.TransformControlsDragStartMessage
TransformControlsDragEndMessage = _messages.TransformControlsDragEndMessage
Message = _messages.Message

SUPPORTED_VIEWER = "1.1.1"
"""The viser version whose private names this module was written against."""


class ViserCompatError(RuntimeError):
    """viser's internals are not what this module expects: the guard cannot be installed."""


class MessageGate(Protocol):
    """What decides about incoming messages (:class:`scdm_app.server.guard.InputGuard`)."""

    def admit(self, server: viser.ViserServer, scope: Any, client_id: int, message: Any) -> bool:
        """Whether viser may handle ``message`` (False: it is dropped, or handled by the gate).

        Args:
            server: the server the message arrived at.
            scope: the GUI API whose handles the message may name (the server's
                ``server.gui`` or a connection's ``client.gui``).
            client_id: the browser that sent it.
            message: the decoded message.
        """
        ...

    def client_gone(self, client_id: int) -> None:
        """A browser disconnected (its unfinished uploads are dropped)."""
        ...


# -- the websockets serve hook (used by the Origin check) -----------------------------------

ServeHook = Callable[[Any, Any, dict[str, Any]], Callable[[Any], None]]
"""``hook(host, port, kwargs) -> after``: edits ``kwargs`` of ``serve``; ``after(server)``."""

_serve_lock = threading.Lock()
_serve_hooks: list[ServeHook] = []
_serve_installed = False


class _Forward:
    """A stand-in for a module: the given attributes, and the module's for everything else."""

    def __init__(self, module: Any, **overrides: Any) -> None:
        self._module = module
        self.__dict__.update(overrides)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._module, name)


def _hooked_serve(real_serve: Callable[..., Any]) -> Callable[..., Any]:
    def serve(handler: Any, host: Any = None, port: Any = None, *args: Any, **kwargs: Any) -> Any:
        with _serve_lock:
            hooks = list(_serve_hooks)
        afters = [hook(host, port, kwargs) for hook in hooks]
        server = real_serve(handler, host, port, *args, **kwargs)
        for after in afters:
            after(server)
        return server

    return serve


def install_serve_hook(hook: ServeHook) -> None:
    """Run ``hook`` on the arguments of every websockets server viser starts from now on.

    The name ``websockets`` inside ``viser.infra._infra`` (the module that
    calls ``websockets.asyncio.server.serve``) becomes a proxy whose ``serve``
    runs the hooks; every other attribute is the real package, and no other
    user of websockets in the process is affected. Installing the same hook
    twice keeps one.

    Raises:
        ViserCompatError: viser no longer starts its server through that name.
    """
    global _serve_installed
    from viser.infra import _infra

    with _serve_lock:
        if hook not in _serve_hooks:
            _serve_hooks.append(hook)
        if _serve_installed:
            return
        namespace: dict[str, Any] = _infra.__dict__  # the globals viser's code looks names up in
        real = namespace.get("websockets")
        serve = getattr(getattr(getattr(real, "asyncio", None), "server", None), "serve", None)
        if serve is None:
            raise ViserCompatError(
                f"viser {viser.__version__}: viser.infra._infra no longer calls "
                "websockets.asyncio.server.serve; the Origin check cannot be installed "
                f"(written for viser {SUPPORTED_VIEWER})"
            )
        assert real is not None
        server_module = _Forward(real.asyncio.server, serve=_hooked_serve(serve))
        namespace["websockets"] = _Forward(
            real, asyncio=_Forward(real.asyncio, server=server_module)
        )
        _serve_installed = True


# -- the incoming message guard -------------------------------------------------------------

_GUARD_ATTR = "_scdm_message_guard"


def _guarded_dispatch(
    handler: Any, server: viser.ViserServer, scope: Callable[[int], Any], gate: MessageGate
) -> Callable[[int, Any], Coroutine[Any, Any, None]]:
    real = handler._handle_incoming_message

    async def dispatch(client_id: int, message: Any) -> None:
        try:
            admitted = gate.admit(server, scope(int(client_id)), int(client_id), message)
        except Exception:  # a gate that fails refuses: nothing unchecked reaches viser
            import traceback

            traceback.print_exc()
            admitted = False
        if admitted:
            await real(client_id, message)

    dispatch.__dict__[_GUARD_ATTR] = gate
    return dispatch


def _client_scope(server: viser.ViserServer) -> Callable[[int], Any]:
    """The client-scoped GUI API of a connection (None before viser registers the browser,
    which is also before any client-scoped handle can exist)."""

    def scope(client_id: int) -> Any:
        client = server._connected_clients.get(client_id)
        return None if client is None else client.gui

    return scope


def install_message_guard(server: viser.ViserServer, gate: MessageGate) -> None:
    """Make every message a browser sends to ``server`` pass ``gate`` before viser handles it.

    Covers the server's handlers (its GUI, scene and uploads) and each
    connection's own (client-scoped GUI and scene): viser hands every decoded
    message to both, and each wrapper asks the gate with its own scope. A
    connection is wrapped when the websocket opens, before its first message
    is read. Checked before returning: the dispatch names are viser's and the
    wrapper is in place, else it raises.

    Raises:
        ViserCompatError: viser's dispatch is not what this module wraps.
    """
    ws: Any = getattr(server, "_websock_server", None)
    handlers = getattr(ws, "_incoming_handlers", None)
    gui_handler = getattr(server.gui, "_handle_gui_updates", None)
    problems = []
    if ws is None or not inspect.iscoroutinefunction(getattr(ws, "_handle_incoming_message", None)):
        problems.append("WebsockServer._handle_incoming_message is missing")
    if not isinstance(handlers, dict):
        problems.append("WebsockServer._incoming_handlers is missing")
    elif gui_handler not in handlers.get(GuiUpdateMessage, []):
        problems.append("GuiUpdateMessage is not dispatched to GuiApi._handle_gui_updates")
    elif FileTransferPart not in handlers or TransformControlsUpdateMessage not in handlers:
        problems.append("uploads or transform controls are not dispatched by the server")
    if not isinstance(getattr(server, "_connected_clients", None), dict):
        problems.append("ViserServer._connected_clients is missing")
    if not callable(getattr(ws, "on_client_connect", None)):
        problems.append("WebsockServer.on_client_connect is missing")
    if problems:
        raise ViserCompatError(
            f"viser {viser.__version__}: cannot guard incoming messages ("
            + "; ".join(problems)
            + f"); written for viser {SUPPORTED_VIEWER}. The app does not start unguarded."
        )
    assert ws is not None
    if getattr(ws._handle_incoming_message, _GUARD_ATTR, None) is gate:
        return
    ws._handle_incoming_message = _guarded_dispatch(ws, server, lambda _: server.gui, gate)
    client_scope = _client_scope(server)

    # Async, so that they run on the event loop inside viser's connection handler, before
    # it starts reading the connection's messages (a plain function would run later, on
    # a thread).
    async def opened(connection: Any) -> None:
        if getattr(connection._handle_incoming_message, _GUARD_ATTR, None) is not gate:
            connection._handle_incoming_message = _guarded_dispatch(
                connection, server, client_scope, gate
            )

    async def closed(connection: Any) -> None:
        gate.client_gone(int(connection.client_id))

    ws.on_client_connect(opened)
    ws.on_client_disconnect(closed)
    for client in list(server._connected_clients.values()):
        connection: Any = client._websock_connection
        connection._handle_incoming_message = _guarded_dispatch(
            connection, server, client_scope, gate
        )
    if getattr(ws._handle_incoming_message, _GUARD_ATTR, None) is not gate:
        raise ViserCompatError("the message guard did not install")


_ARRAY_HINTS: dict[Any, Any] = {
    npt.NDArray[np.float16]: np.float16,
    npt.NDArray[np.float32]: np.float32,
    npt.NDArray[np.float64]: np.float64,
}
_COLOR_HINT = npt.NDArray[np.uint8]


def _table_cast(self: Any, hint: Any, value: Any, prop_name: str) -> Any:
    """viser 1.1.1's ``_cast_value_recursive``, its hint comparisons read from a table."""
    try:
        dtype = _ARRAY_HINTS.get(hint)
        color = hint == _COLOR_HINT
    except TypeError:  # an unhashable hint: viser's own comparisons decide
        return _viser_cast(self, hint, value, prop_name)
    if dtype is not None:
        return np.asarray(value).astype(dtype)
    if color and "color" in prop_name:
        return _props_api.colors_to_uint8(value)
    if isinstance(value, np.ndarray):
        return value
    args = getattr(hint, "__args__", None)
    if (
        isinstance(value, tuple)
        and getattr(hint, "__origin__", None) is tuple
        and args is not None
        and len(args) == 2
        and args[1] is ...
    ):
        return tuple(_table_cast(self, args[0], item, prop_name) for item in value)
    return value


_viser_cast: Callable[..., Any] = _props_api.AssignablePropsBase._cast_value_recursive


def _casts_agree() -> bool:
    """Whether :func:`_table_cast` gives what viser's own method gives, on every kind of hint."""
    samples: list[tuple[Any, Any, str]] = [
        (npt.NDArray[np.float32], [[1.0, 2.5, 3.0]], "points"),
        (npt.NDArray[np.float16], (0.5, 1.5), "points"),
        (npt.NDArray[np.float64], np.arange(3, dtype=np.float32), "vertices"),
        (npt.NDArray[np.uint8], np.array([[0.5, 1.0, 0.0]]), "batched_colors"),
        (npt.NDArray[np.uint8], np.array([[300, 2, 7]]), "colors"),
        (npt.NDArray[np.uint8], np.array([[3, 2, 1]], dtype=np.uint8), "faces"),
        (npt.NDArray[np.int32], np.array([[3, 2, 1]]), "faces"),
        (tuple[float, float, float], (1.0, 2.0, 3.0), "position"),
        (tuple[npt.NDArray[np.float32], ...], ([1.0, 2.0], [3.0]), "points"),
        (tuple[int, int, int], (1, 2, 3), "color"),
        (bool, True, "visible"),
        (str, "x", "text"),
        (float, 2, "radius"),
    ]
    probe = _ViserProbe()
    for hint, value, name in samples:
        theirs, ours = _viser_cast(probe, hint, value, name), _table_cast(probe, hint, value, name)
        if not _same_cast(theirs, ours):
            return False
    return True


class _ViserProbe:
    """A ``self`` for viser's method, which recurses through its own attribute."""

    _cast_value_recursive = _viser_cast


def _same_cast(theirs: Any, ours: Any) -> bool:
    if type(theirs) is not type(ours):
        return False
    if isinstance(theirs, tuple):
        return len(theirs) == len(ours) and all(map(_same_cast, theirs, ours))
    if isinstance(theirs, np.ndarray):
        return theirs.dtype == ours.dtype and np.array_equal(theirs, ours)
    return repr(theirs) == repr(ours)


def install_fast_prop_casts() -> bool:
    """Cast assigned props from a table (see the module's docstring); False: viser's kept.

    Installed once per process, for every server; viser's own method stays when
    its name has moved or when the table casts any sample differently.
    """
    base = _props_api.AssignablePropsBase
    if base.__dict__.get("_cast_value_recursive") is _table_cast:
        return True
    if base.__dict__.get("_cast_value_recursive") is not _viser_cast or not _casts_agree():
        return False
    base._cast_value_recursive = _table_cast  # type: ignore[method-assign]
    return True


def guard_installed(server: viser.ViserServer) -> bool:
    """Whether :func:`install_message_guard` guards ``server`` (the app checks at start-up)."""
    ws = getattr(server, "_websock_server", None)
    return getattr(getattr(ws, "_handle_incoming_message", None), _GUARD_ATTR, None) is not None


def dispatch(
    server: viser.ViserServer, client_id: int, message: Any, timeout: float = 10.0
) -> None:
    """Hand ``message`` to the server's (guarded) dispatch on its event loop and wait (tests).

    This is the call viser's websocket consumer makes for every decoded
    message, so values that cannot be put on the wire (``10**300``) can be
    sent through the same path.
    """
    ws: Any = server._websock_server
    loop = ws._background_event_loop
    assert loop is not None
    future = asyncio.run_coroutine_threadsafe(ws._handle_incoming_message(client_id, message), loop)
    future.result(timeout)


# -- what the guard does with a message -------------------------------------------------------


def input_handles(scope: Any) -> dict[str, Any]:
    """The input handles of a GUI API (``server.gui`` or ``client.gui``) by uuid."""
    return dict(scope._gui_input_handle_from_uuid)


def handle_uuid(handle: Any) -> str:
    """The uuid viser's messages name a GUI handle by."""
    return str(handle._impl.uuid)


def handle_value(handle: Any) -> Any:
    """A GUI handle's stored value, without the copy ``.value`` may make."""
    return handle._impl.value


def is_button(handle: Any) -> bool:
    """Whether a GUI input is a button (an upload's too): it holds no value to restore."""
    return bool(handle._impl.is_button)


def _client(server: viser.ViserServer, client_id: int) -> Any | None:
    return server._connected_clients.get(client_id)


def send_to(server: viser.ViserServer, client_id: int, message: Any) -> bool:
    """Queue ``message`` for one browser only (its own buffer, kept nowhere else)."""
    client = _client(server, client_id)
    if client is None:
        return False
    client._websock_connection.queue_message(message)
    return True


def reset_input(server: viser.ViserServer, client_id: int, handle: Any) -> None:
    """Show ``client_id`` the value its box holds on the server again (the refused one goes)."""
    send_to(
        server, client_id, GuiUpdateMessage(handle_uuid(handle), {"value": handle_value(handle)})
    )


def reset_pose(server: viser.ViserServer, client_id: int, name: str) -> None:
    """Put the transform control ``name`` back where the server has it, for one browser."""
    handle = server.scene._handle_from_transform_controls_name.get(name)
    if handle is None:
        return
    x, y, z = (float(v) for v in handle._impl.position)
    w, qx, qy, qz = (float(v) for v in handle._impl.wxyz)
    position = _messages.SetPositionMessage(name=name, position=(x, y, z))
    wxyz = _messages.SetOrientationMessage(name=name, wxyz=(w, qx, qy, qz))
    for message in (position, wxyz):
        message.owner = server.scene._owner_id
        send_to(server, client_id, message)


def is_transform_control(server: viser.ViserServer, name: str) -> bool:
    """Whether the server's scene has a transform control (gizmo) called ``name``."""
    return name in server.scene._handle_from_transform_controls_name


def upload_progress(
    server: viser.ViserServer, client_id: int, message: Any, done: int, total: int
) -> None:
    """Tell the uploading browser how far its transfer got (only it; nothing is kept)."""
    send_to(
        server,
        client_id,
        FileTransferPartAck(
            source_component_uuid=message.source_component_uuid,
            transfer_uuid=message.transfer_uuid,
            transferred_bytes=done,
            total_bytes=total,
        ),
    )


def deliver_upload(
    server: viser.ViserServer, client_id: int, handle: Any, name: str, content: bytes
) -> None:
    """Store a finished upload in its button and run its callbacks, as viser 1.1.1 does."""
    from viser._gui_handles import GuiEvent, UploadedFile

    impl = handle._impl
    if impl.removed:
        return
    impl.value = UploadedFile(name=name, content=content)
    client = _client(server, client_id)
    if client is None:
        return
    for cb in list(impl.update_cb):
        event = GuiEvent(client, client_id, handle)
        if inspect.iscoroutinefunction(cb):
            server.gui._event_loop.create_task(cb(event))
        else:
            off_loop(server, cb, event)


def off_loop(server: viser.ViserServer, func: Callable[..., Any], *args: Any) -> None:
    """Run ``func(*args)`` on viser's callback threads, never on the loop serving browsers."""
    executor: concurrent.futures.ThreadPoolExecutor = server.gui._thread_executor
    future = executor.submit(func, *args)

    def report(done: concurrent.futures.Future[Any]) -> None:
        exc = done.exception()
        if exc is not None:
            import traceback

            traceback.print_exception(type(exc), exc, exc.__traceback__)

    future.add_done_callback(report)


def call_later(server: viser.ViserServer, delay: float, func: Callable[[], None]) -> None:
    """Run ``func`` on the server's event loop after ``delay`` seconds (from any thread)."""
    loop = server._websock_server._background_event_loop
    if loop is None or loop.is_closed():
        return
    loop.call_soon_threadsafe(loop.call_later, delay, func)


def queue_javascript(gui: Any, source: str) -> None:
    """Run ``source`` in every browser of ``gui``'s scope (viser has no public call for it)."""
    gui._websock_interface.queue_message(_messages.RunJavascriptMessage(source=source))


# -- the broadcast buffer (what every browser that connects later downloads) -----------------


def broadcast_messages(server: viser.ViserServer) -> list[Any]:
    """The messages the broadcast buffer holds now (each later browser receives them all)."""
    buffer = server._websock_server._broadcast_buffer
    with buffer.buffer_lock:
        return list(buffer.message_from_id.values())


def unencodable(messages: Sequence[Any]) -> list[str]:
    """The messages msgpack cannot encode, as viser's producer would, each as ``Type: error``."""
    failed = []
    for message in messages:
        try:
            msgspec.msgpack.encode(message.as_serializable_dict([]))
        except Exception as exc:
            failed.append(f"{type(message).__name__}: {exc}")
    return failed


__all__ = [
    "FileTransferPart",
    "FileTransferPartAck",
    "FileTransferStartUpload",
    "GuiUpdateMessage",
    "MessageGate",
    "SUPPORTED_VIEWER",
    "TransformControlsDragEndMessage",
    "TransformControlsDragStartMessage",
    "TransformControlsUpdateMessage",
    "ViserCompatError",
    "broadcast_messages",
    "call_later",
    "deliver_upload",
    "dispatch",
    "guard_installed",
    "handle_uuid",
    "handle_value",
    "input_handles",
    "is_button",
    "install_fast_prop_casts",
    "install_message_guard",
    "install_serve_hook",
    "is_transform_control",
    "off_loop",
    "queue_javascript",
    "reset_input",
    "reset_pose",
    "send_to",
    "unencodable",
]
