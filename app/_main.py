"""Command line of the web app: ``scdm-app [--scene FILE] [--host HOST] [--port PORT]``."""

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
    p.add_argument("--scene", help="scene JSON file (default: the built-in demo scene)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 picks a free one)")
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
    import viser

    try:
        server = viser.ViserServer(host=args.host, port=args.port, verbose=False)
    except OSError as exc:
        print(f"error: cannot listen on {args.host}:{args.port}: {exc.strerror}", file=sys.stderr)
        return 2
    app = App(server, scene)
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
