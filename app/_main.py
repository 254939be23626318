"""Command line of the web app: ``scdm-app [--scene FILE] [--host HOST] [--port PORT] ...``.

Who may act through the app is decided here, at start-up: it listens on
127.0.0.1 unless ``--host`` says otherwise, admits websocket clients only
from its own origin and the ``--allow-origin`` ones (:mod:`.server.origin`), reads
mesh files of uploaded scenes only from ``--mesh-dir``, and opens only
serial device paths and ``--allow-port`` patterns.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``scdm-app``."""
    p = argparse.ArgumentParser(
        prog="scdm-app",
        description="Serve the scdm web app: edit a path, follow it with the snake, "
        "play the uncoiling and drive a controller. Open the printed URL in a browser.",
    )
    p.add_argument(
        "--scene",
        help="scene JSON file (default: the bundled scene first_reach; the Files tab lists "
        "every bundled scene)",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 picks a free one)")
    p.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="also admit browsers showing pages from ORIGIN (scheme://host:port; repeatable), "
        "e.g. http://robot-pc:8080 with --host 0.0.0.0",
    )
    p.add_argument(
        "--mesh-dir",
        help="folder that uploaded scenes may take mesh files from (by plain relative name); "
        "without it, uploaded scenes must embed their meshes",
    )
    p.add_argument(
        "--allow-port",
        action="append",
        default=[],
        metavar="PATTERN",
        help="also allow serial port names matching this shell-style pattern (repeatable), "
        "besides device paths",
    )
    p.add_argument(
        "--lighting",
        choices=("full", "plain"),
        default="full",
        help="full (default): viser's environment map and shadows; plain: default lights "
        "without shadows, for browsers that render without a GPU (remote desktops, virtual "
        "machines), where the full lighting costs seconds per page and most of each frame",
    )
    p.add_argument(
        "--record-dir",
        help="folder the Record runs switch writes MCAP files to, and Replay lists; without "
        "it, the app records nothing",
    )
    return p


def main(argv: Sequence[str] | None = None, *, stop: threading.Event | None = None) -> int:
    """Run the app until interrupted (or until ``stop`` is set); returns the exit status.

    Exit status 2 when the scene cannot be loaded (its problems are printed)
    or the port cannot be opened.
    """
    args = build_parser().parse_args(argv)
    from scdm import ScdmError

    from ._app import App, load_scene

    try:
        scene = load_scene(args.scene)
    except ScdmError as exc:
        for problem in exc.problems:
            print(f"error: {problem}", file=sys.stderr)
        return 2
    import pathlib

    from .server.origin import make_server, normalize_origin
    from .server.viser_compat import ViserCompatError

    try:
        origins = [normalize_origin(o) for o in args.allow_origin]
    except ValueError as exc:
        print(f"error: --allow-origin: {exc}", file=sys.stderr)
        return 2
    folders: dict[str, pathlib.Path | None] = {}
    for flag, value in (("--mesh-dir", args.mesh_dir), ("--record-dir", args.record_dir)):
        folders[flag] = None if value is None else pathlib.Path(value)
        if value is not None and not pathlib.Path(value).is_dir():
            print(f"error: {flag}: {value!r} is not a folder", file=sys.stderr)
            return 2
    mesh_dir, record_dir = folders["--mesh-dir"], folders["--record-dir"]
    try:
        server = make_server(host=args.host, port=args.port, allowed_origins=origins)
    except ViserCompatError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: cannot listen on {args.host}:{args.port}: {exc.strerror}", file=sys.stderr)
        return 2
    from .view.lighting import configure_lighting

    configure_lighting(server, args.lighting)
    try:
        app = App(
            server,
            scene,
            mesh_dir=mesh_dir,
            allowed_ports=tuple(args.allow_port),
            record_dir=record_dir,
        )
    except ViserCompatError as exc:
        print(f"error: {exc}", file=sys.stderr)
        server.stop()
        return 2
    host = "localhost" if args.host in ("0.0.0.0", "::") else args.host
    print(f"scdm-app: {scene.name} at http://{host}:{server.get_port()}", flush=True)
    stop = stop or threading.Event()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        print("scdm-app: stopping", flush=True)
    finally:
        app.close()
        server.stop()
    return 0
