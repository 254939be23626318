"""Refuse websocket connections from other web pages: an Origin check viser does not make.

Any page a browser shows may open a websocket to ``ws://127.0.0.1:PORT``; the
browser then sends that page's origin in the ``Origin`` header, and a page
cannot forge it. viser 1.1.1 checks no Origin, so any site the operator
visits while the app runs could move control points, press Send or open a
serial port. The websockets library refuses a handshake whose Origin is not
in the ``origins`` list it is given (HTTP 403), but viser's call to
``websockets.asyncio.server.serve`` in ``viser.infra._infra`` passes none.

What this module patches, exactly: the name ``websockets`` *inside the module
viser.infra._infra* is replaced by a thin proxy whose
``asyncio.server.serve`` is :func:`_serve_with_origins` (every other attribute
is the real websockets package). That function calls the real ``serve`` with
the same arguments plus ``origins=`` an :class:`AppOrigins` for the host and
the port the server actually bound (also when the port was 0). Nothing else
of viser or websockets changes, and no other user of websockets in the
process is affected. Installed by :func:`make_server` before viser starts.

Admitted origins: ``http://127.0.0.1:PORT``, ``http://localhost:PORT``,
``http://[::1]:PORT``, ``http://HOST:PORT`` for the ``--host`` given (unless
it is a wildcard such as 0.0.0.0), every origin the operator adds with
``--allow-origin``, and no Origin at all (browsers always send one; a local
program such as a test client may send none, and could forge any anyway).
Plain HTTP requests (the page and its assets) are served as before: they
carry no state and cannot act.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import viser

WILDCARD_HOSTS = ("", "0.0.0.0", "::", "[::]")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")

_lock = threading.Lock()
_extra_origins: tuple[str, ...] = ()
_installed = False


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

    def _all(self) -> list[str | None]:
        ports: set[int] = set()
        sockets = getattr(self.server, "sockets", None) or ()
        for sock in sockets:
            ports.add(int(sock.getsockname()[1]))
        origins: list[str | None] = [None]
        for port in sorted(ports):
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


class _Forward:
    """A stand-in for a module: the given attributes, and the module's for everything else."""

    def __init__(self, module: Any, **overrides: Any) -> None:
        self._module = module
        self.__dict__.update(overrides)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._module, name)


def _serve_with_origins(real_serve: Callable[..., Any]) -> Callable[..., Any]:
    def serve(handler: Any, host: Any = None, port: Any = None, *args: Any, **kwargs: Any) -> Any:
        origins = AppOrigins(host, _extra_origins)
        kwargs["origins"] = origins
        server = real_serve(handler, host, port, *args, **kwargs)
        origins.server = server.server  # the asyncio server whose sockets are bound
        return server

    return serve


def install_origin_check(extra_origins: Sequence[str] = ()) -> None:
    """Make every viser server started from now on refuse foreign Origins (idempotent).

    Args:
        extra_origins: origins to admit besides the server's own (e.g.
            ``http://robot-pc:8080`` when serving on 0.0.0.0 and browsing by name).

    Raises:
        ValueError: an extra origin is not of the form ``scheme://host[:port]``.
    """
    global _extra_origins, _installed
    extra = tuple(normalize_origin(o) for o in extra_origins)
    from viser.infra import _infra

    with _lock:
        _extra_origins = extra
        if _installed:
            return
        namespace: dict[str, Any] = _infra.__dict__  # the globals viser's code looks names up in
        real = namespace["websockets"]
        server_module = _Forward(
            real.asyncio.server, serve=_serve_with_origins(real.asyncio.server.serve)
        )
        proxy = _Forward(real, asyncio=_Forward(real.asyncio, server=server_module))
        namespace["websockets"] = proxy
        _installed = True


def make_server(
    *, host: str = "127.0.0.1", port: int = 8080, allowed_origins: Sequence[str] = ()
) -> viser.ViserServer:
    """A viser server that admits websocket clients from its own origin only (see above)."""
    install_origin_check(allowed_origins)
    return viser.ViserServer(host=host, port=port, verbose=False)


__all__ = ["AppOrigins", "install_origin_check", "make_server", "normalize_origin"]
