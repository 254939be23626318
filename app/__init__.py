"""scdm-app: a web app for editing paths and following them with a snake-like manipulator.

``scdm-app [--scene FILE] [--host 127.0.0.1] [--port 8080]`` (or
``python -m app``) serves it with viser: drag control points, scrub the
head along the path, play the uncoiling, watch limits and collisions, and
drive a simulated or serial controller. All planning is done by
:mod:`scdm`; this package only keeps the editing state and draws it.
"""

from __future__ import annotations

from ._app import App, load_scene
from ._main import main
from .server.origin import make_server

__all__ = ["App", "load_scene", "main", "make_server"]
