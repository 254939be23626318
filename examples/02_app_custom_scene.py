"""Build a scene in code and edit it in the web app.

A straight feeder of 30 links pushes the body along +X, then the path
climbs over a box and turns around a sphere. The scene is made with
:meth:`scdm.Scene.from_dict` (the same fields as a scene file) and served
with the app on http://127.0.0.1:8080 (``--port`` to change it); open it in
a browser, drag the control points, scrub the head, play the motion, save
the edited scene from the Files tab. Ctrl-C stops it.

Run it with ``python examples/02_app_custom_scene.py [--port 8080]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import scdm
from scdm_app import App, make_server

LINK = 150.0
N_LINKS = 30


def feeder_scene() -> scdm.Scene:
    """The feeder, a climbing path and two obstacles, as a validated scene."""
    base = np.column_stack(
        [np.arange(-N_LINKS, 1) * LINK, np.zeros(N_LINKS + 1), np.full(N_LINKS + 1, 400.0)]
    )
    path = [
        [0.0, 0.0, 400.0],
        [300.0, 0.0, 450.0],
        [600.0, 0.0, 600.0],
        [900.0, 50.0, 700.0],
        [1200.0, 150.0, 650.0],
        [1450.0, 350.0, 550.0],
        [1600.0, 600.0, 500.0],
    ]
    return scdm.Scene.from_dict(
        {
            "robot": {
                "n_links": N_LINKS,
                "link_length": LINK,
                "link_diameter": 50.0,
                "joint_limit_deg": 30.0,
                "base": {"type": "points", "points": base.tolist(), "up": [0, 0, 1]},
            },
            "path": path,
            "obstacles": [
                {"type": "box", "center": [700, 0, 250], "size": [300, 400, 500], "name": "crate"},
                {"type": "sphere", "center": [1250, 450, 550], "radius": 120, "name": "tank"},
            ],
            "limits": {"v_max": 60.0, "a_max": 400.0, "period": 0.02},
        },
        name="custom_feeder",
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, default=8080)
    args = parser.parse_args()
    # The app's own server: it refuses websocket clients from other web pages.
    server = make_server(host="127.0.0.1", port=args.port)
    app = App(server, feeder_scene())
    print(f"open http://127.0.0.1:{server.get_port()} (Ctrl-C stops)")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
        server.stop()


if __name__ == "__main__":
    main()
