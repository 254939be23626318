"""Refuse websocket connections from other web pages: an Origin check viser does not make.

Any page a browser shows may open a websocket to ``ws://127.0.0.1:PORT``; the
browser then sends that page's origin in the ``Origin`` header, and a page
cannot forge it. viser 1.1.1 checks no Origin, so any site the operator
visits while the app runs could move control points, press Send or open a
serial port. The websockets library refuses a handshake whose Origin is not
in the ``origins`` list it is given (HTTP 403), but viser's call to
``websockets.asyncio.server.serve`` in ``viser.infra._infra`` passes none.

What this module changes, exactly: through the serve hook of
:mod:`.viser_compat` (which holds every use of viser's private API), viser's
call to ``serve`` gets ``origins=`` an :class:`AppOrigins` for the host and
the port the server actually bound (also when the port was 0), a
``process_response`` that adds :data:`FRAME_HEADERS` to every HTTP response
(the page, its assets and refused handshakes alike: no page may frame the
app), and a :data:`MAX_MESSAGE_BYTES` bound on incoming messages in place of
viser's 50 MB. Nothing else of viser or websockets changes, and no other user
of websockets in the process is affected. Installed by :func:`make_server`
before viser starts.

Admitted origins: ``http://127.0.0.1:PORT``, ``http://localhost:PORT``,
``http://[::1]:PORT``, ``http://HOST:PORT`` for the ``--host`` given (unless
it is a wildcard such as 0.0.0.0), every origin the operator adds with
``--allow-origin``, and no Origin at all (browsers always send one; a local
program such as a test client may send none, and could forge any anyway).
Plain HTTP requests (the page and its assets) are served as before: they
carry no state and cannot act.
"""

from __future__ import annotations

import inspect
import threading
import weakref
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import viser

from .viser_compat import SUPPORTED_VIEWER, ViserCompatError, install_serve_hook

WILDCARD_HOSTS = ("", "0.0.0.0", "::", "[::]")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")

_lock = threading.Lock()
_extra_origins: tuple[str, ...] = ()
_checked: weakref.WeakSet[AppOrigins] = weakref.WeakSet()  # every server the hook started


def normalize_origin(origin: str) -> str:
    """An origin as browsers send it: ``scheme://host[:port]``, lower case, no slash or path."""
    text = origin.strip().rstrip("/")
    scheme, sep, rest = text.partition("://")
    if not sep or not scheme or not rest or "/" in rest or any(c in rest for c in " \t\n"):
        raise ValueError(f"not an origin (scheme://host[:port]): {origin[:80]!r}")
    return f"{scheme.lower()}://{rest.lower()}"


def _host_in_url(host: str) -> str:
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


class AppOrigins(Sequence[str | None]):
    """The origins admitted for one websocket server, worked out when a client connects.

    websockets iterates over ``origins`` for every handshake, so the bound
    port (unknown before the server starts when port 0 was asked for) is read
    from the server's sockets at that moment.
    """

    def __init__(self, host: str | Sequence[str] | None, extra: Sequence[str]) -> None:
        hosts = [host] if isinstance(host, str) or host is None else list(host)
        self.hosts = [h for h in hosts if h is not None and h not in WILDCARD_HOSTS]
        self.extra = tuple(extra)
        self.server: Any = None

    def ports(self) -> set[int]:
        """The ports the server's sockets are bound to (empty before it is listening)."""
        sockets = getattr(self.server, "sockets", None) or ()
        return {int(sock.getsockname()[1]) for sock in sockets}

    def _all(self) -> list[str | None]:
        origins: list[str | None] = [None]
        for port in sorted(self.ports()):
            for host in (*LOOPBACK_HOSTS, *self.hosts):
                origins.append(f"http://{_host_in_url(host).lower()}:{port}")
        origins.extend(self.extra)
        return origins

    def __iter__(self) -> Iterator[str | None]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())

    def __getitem__(self, index: Any) -> Any:
        return self._all()[index]


MAX_MESSAGE_BYTES = 1 << 20
"""Largest websocket message a browser may send (bytes). viser allows 50 MB; its browser
sends nothing larger than a 512 KiB upload part, and websockets reads a whole message into
memory before anything can look at it."""
MAX_QUEUED_MESSAGES = 4
"""Messages websockets reads ahead per connection before it stops reading the socket."""
FRAME_HEADERS = {
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": "frame-ancestors 'none'",
}
"""Sent with every HTTP response: no page may show the app in a frame (clickjacking: a
framed app at opacity 0 under decoy buttons passes the Origin check, being itself)."""


def _refuse_framing(
    inner: Callable[..., Any] | None,
) -> Callable[[Any, Any, Any], Any]:
    async def process_response(connection: Any, request: Any, response: Any) -> Any:
        if inner is not None:
            result = inner(connection, request, response)
            if inspect.isawaitable(result):
                result = await result
            response = result if result is not None else response
        for name, value in FRAME_HEADERS.items():
            if name in response.headers:  # Headers holds repeated names: keep one of each
                del response.headers[name]
            response.headers[name] = value
        return response

    return process_response


def _serve_options(host: Any, port: Any, kwargs: dict[str, Any]) -> Callable[[Any], None]:
    """The serve hook (:func:`scdm_app.server.viser_compat.install_serve_hook`) of the app."""
    origins = AppOrigins(host, _extra_origins)
    with _lock:
        _checked.add(origins)
    kwargs["origins"] = origins
    kwargs["max_size"] = MAX_MESSAGE_BYTES
    kwargs["max_queue"] = MAX_QUEUED_MESSAGES
    kwargs["process_response"] = _refuse_framing(kwargs.get("process_response"))

    def after(server: Any) -> None:
        origins.server = server.server  # the asyncio server whose sockets are bound

    return after


def install_origin_check(extra_origins: Sequence[str] = ()) -> None:
    """Make every viser server started from now on refuse foreign Origins (idempotent).

    Also refuses framing and bounds incoming messages (see the module docstring).

    Args:
        extra_origins: origins to admit besides the server's own (e.g.
            ``http://robot-pc:8080`` when serving on 0.0.0.0 and browsing by name).

    Raises:
        ValueError: an extra origin is not of the form ``scheme://host[:port]``.
        ViserCompatError: viser does not start its server the way the hook expects.
    """
    global _extra_origins
    extra = tuple(normalize_origin(o) for o in extra_origins)
    with _lock:
        _extra_origins = extra
    install_serve_hook(_serve_options)


def origin_checked(port: int) -> bool:
    """Whether the websocket server listening on ``port`` was started with the Origin check."""
    with _lock:
        checks = list(_checked)
    return any(port in check.ports() for check in checks)


def make_server(
    *, host: str = "127.0.0.1", port: int = 8080, allowed_origins: Sequence[str] = ()
) -> viser.ViserServer:
    """A viser server that admits websocket clients from its own origin only (see above).

    Raises:
        ViserCompatError: the server started without the Origin check (viser
            started its websocket server some other way): it is stopped, never served.
    """
    install_origin_check(allowed_origins)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    bound = server.get_port()
    if not origin_checked(bound):
        server.stop()
        raise ViserCompatError(
            f"viser {viser.__version__} started its websocket server on port {bound} without "
            f"the Origin check (written for viser {SUPPORTED_VIEWER}); not serving"
        )
    return server


__all__ = [
    "FRAME_HEADERS",
    "MAX_MESSAGE_BYTES",
    "AppOrigins",
    "install_origin_check",
    "make_server",
    "normalize_origin",
    "origin_checked",
]
