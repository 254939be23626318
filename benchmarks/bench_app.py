"""Web app latency: server time from a control-point update to the scene updates sent.

A drag is simulated at 20 Hz (one gizmo update every 50 ms, as viser's
client throttles them): each update moves the selected control point (the
middle one, and path[5] far behind the head for the slow case) a little,
and the time from the gizmo callback to the end of the ``server.atomic()``
block that queues the scene updates is recorded. Run on the demo scene and
on a 100-link, 500-point feeder scene built here.

Undo and redo (:func:`undo_redo_latencies`) are timed the same way, from
the request to the end of the last ``server.atomic()`` block it causes
(the snake, the path and the safety region all sent), after a series of
drags on points spread along the path, each left to settle (its region
built and its path analysed) before the next.

The update rate (:func:`drag_rate`) is measured as a browser drives it: a
gizmo update every 50 ms whether or not the last one is drawn (the app
drops what arrives while it computes); the rate is the frames drawn per
second of dragging.
"""

from __future__ import annotations

import collections
import time
from typing import Any

import numpy as np

from benchmarks.bench_scp import wandering_feeder
from scdm import Scene, demo_scene_path

UPDATES = 200
DRAG_PERIOD = 0.05
EDITS = 8
"""Drags made, then undone and redone one by one, for the undo/redo figure."""


def long_scene(
    *, n_links: int = 100, n_points: int = 500, link: float = 100.0, seed: int = 0
) -> Scene:
    """A straight feeder of ``n_links`` links 100 mm long and a gently wandering path.

    The feeder's N + 1 points lie on the X axis up to the origin; the path
    leaves along +X and turns by at most 6 degrees per control point, with
    control lines 60..100 mm long. A few spheres sit beside the path.
    """
    rng = np.random.default_rng(seed)
    base, path = wandering_feeder(
        n_links, n_points, link=link, max_turn_deg=6.0, height=500.0, rng=rng
    )
    picks = path[rng.choice(np.arange(20, n_points), size=12, replace=False)]
    offsets = rng.normal(size=(12, 3))
    offsets /= np.linalg.norm(offsets, axis=1, keepdims=True)
    spheres = [
        {"type": "sphere", "center": (p + 150.0 * o).tolist(), "radius": 60.0}
        for p, o in zip(picks, offsets, strict=True)
    ]
    return Scene.from_dict(
        {
            "robot": {
                "n_links": n_links,
                "link_length": link,
                "link_diameter": 30.0,
                "cables": {"radius": 12.0},  # the default 15 mm holes would be on the skin
                "joint_limit_deg": 30.0,
                "base": {"type": "points", "points": base.tolist(), "up": [0, 0, 1]},
            },
            "path": path.tolist(),
            "obstacles": spheres,
        },
        name=f"feeder_{n_links}x{n_points}",
    )


def drag_latencies(
    scene: Scene, *, updates: int = UPDATES, index: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Milliseconds from each simulated gizmo update to its scene updates being sent.

    Returns:
        ``(snake, region)``: until the snake, path and statuses are sent, and
        until the safety region is sent too (it follows in a second batch).
    """
    import viser

    from scdm_app._app import App
    from scdm_app._units import MM

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = App(server, scene)
    try:
        app.wait_idle(120.0)
        k = len(scene.path)
        index = k // 2 if index is None else index
        app.select(index)
        app.set_head(float(app.frame.path_length) * 0.5 if app.frame else 0.0)
        app.wait_idle(120.0)
        start = np.asarray(scene.path[index], dtype=float)
        app.frame_ms.clear()
        app.region_ms.clear()
        app.begin_drag()
        for i in range(updates):
            offset = 20.0 * np.array([np.sin(i / 9.0), np.cos(i / 7.0) - 1.0, np.sin(i / 5.0)])
            app.gizmo.position = tuple((start + offset) * MM)
            tick = time.perf_counter()
            app.handle_gizmo(_Event(app.gizmo))
            app.wait_frame(10.0)
            time.sleep(max(0.0, DRAG_PERIOD - (time.perf_counter() - tick)))
        app.end_drag()
        return np.array(app.frame_ms), np.array(app.region_ms)
    finally:
        app.close()
        server.stop()


def _short_drag(app: Any, start: np.ndarray, *, step: float, phase: int) -> None:
    """Begin a drag of the selected point and move it three times, each frame drawn."""
    from scdm_app._units import MM

    app.begin_drag()
    for i in range(1, 4):
        offset = step * i * np.array([np.sin(phase + i), np.cos(phase - i), 0.5])
        app.gizmo.position = tuple((start + offset) * MM)
        app.handle_gizmo(_Event(app.gizmo))
        app.wait_frame(60.0)


def settle_latencies(scene: Scene, *, drags: int = 6) -> np.ndarray:
    """Milliseconds from a drag's end to the region that holds the new body being sent.

    While a point is dragged the region only follows it (its blocks move);
    at the end the whole path is solved and the holding region rebuilt,
    reusing the shells and pieces the edit left alone. Each drag moves the
    middle point a few times and ends; the app settles before the next.
    """
    import viser

    from scdm_app._app import App

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = App(server, scene)
    try:
        app.wait_idle(300.0)
        index = len(scene.path) // 2
        app.select(index)
        app.set_head(float(app.frame.path_length) * 0.5 if app.frame else 0.0)
        app.wait_idle(300.0)
        start = np.asarray(scene.path[index], dtype=float)
        out = []
        for d in range(drags):
            _short_drag(app, start, step=3.0, phase=d)
            app.region_ms.clear()
            app.end_drag()
            app.wait_frame(300.0)
            out.append(app.region_ms[-1])
            app.wait_idle(300.0)
        return np.array(out)
    finally:
        app.close()
        server.stop()


def drag_rate(scene: Scene, *, seconds: float = 10.0, index: int | None = None) -> float:
    """Frames drawn per second while gizmo updates arrive every 50 ms, not waited for."""
    import viser

    from scdm_app._app import App
    from scdm_app._units import MM

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = App(server, scene)
    try:
        app.wait_idle(120.0)
        index = len(scene.path) // 2 if index is None else index
        app.select(index)
        app.set_head(float(app.frame.path_length) * 0.5 if app.frame else 0.0)
        app.wait_idle(120.0)
        start = np.asarray(scene.path[index], dtype=float)
        app.frame_ms = collections.deque()  # unbounded: one entry per frame drawn
        app.begin_drag()
        t0 = time.perf_counter()
        i = 0
        while time.perf_counter() - t0 < seconds:
            offset = 20.0 * np.array([np.sin(i / 9.0), np.cos(i / 7.0) - 1.0, np.sin(i / 5.0)])
            app.gizmo.position = tuple((start + offset) * MM)
            app.handle_gizmo(_Event(app.gizmo))
            i += 1
            time.sleep(max(0.0, t0 + i * DRAG_PERIOD - time.perf_counter()))
        app.wait_frame(10.0)
        elapsed = time.perf_counter() - t0
        app.end_drag()
        return len(app.frame_ms) / elapsed
    finally:
        app.close()
        server.stop()


def undo_redo_latencies(scene: Scene, *, edits: int = EDITS) -> tuple[np.ndarray, np.ndarray]:
    """Milliseconds from each undo (then each redo) to everything it changes being sent.

    ``edits`` drags (each a few gizmo updates on another point, left to
    settle) are made, then undone one by one and redone one by one; the app
    is left idle between requests, as a person clicking Undo would.

    Returns:
        ``(undo, redo)``, one entry per request.
    """
    import viser

    from scdm_app._app import App

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = App(server, scene)
    try:
        app.wait_idle(300.0)
        app.set_head(float(app.frame.path_length) * 0.5 if app.frame else 0.0)
        app.wait_idle(300.0)
        k = len(scene.path)
        for e, index in enumerate(np.linspace(1, k - 1, edits + 2).astype(int)[1:-1]):
            app.select(int(index))
            app.wait_idle(300.0)
            _short_drag(app, np.asarray(app.editor.path[index], dtype=float), step=4.0, phase=e)
            app.end_drag()
            app.wait_idle(300.0)
        out = []
        for request in (app.undo, app.redo):
            times = []
            for _ in range(edits):
                app.frame_ms.clear()
                app.region_ms.clear()
                request()
                app.wait_frame(60.0)
                # Everything is sent when the last batch is: the region's, when it was redone.
                last = app.region_ms or app.frame_ms
                times.append(last[-1])
                app.wait_idle(300.0)
            out.append(np.array(times))
        return out[0], out[1]
    finally:
        app.close()
        server.stop()


class _Event:
    """A gizmo update event as viser passes it (phase "update")."""

    phase = "update"

    def __init__(self, target: object) -> None:
        self.target = target


FAR_POINT = 5
"""The point dragged in the slow case: near the tail, far behind the head."""

SCENES = {
    "demo (12 links, 13 points, 80 spheres)": lambda: Scene.load(demo_scene_path()),
    "feeder (100 links, 500 points, 12 spheres)": long_scene,
}


def rows() -> list[tuple[str, str, float, float]]:
    """(scene, what was sent, median ms, p95 ms): drags, undo and redo, on both scenes."""
    out = []
    for label, make in SCENES.items():
        snake, region = drag_latencies(make())
        # A drag re-solves the windows from the dragged point to the head: a point near the
        # tail with the head mid-path is the slow case (the point mid-path is the first).
        far_snake, far_region = drag_latencies(make(), index=FAR_POINT)
        undo, redo = undo_redo_latencies(make())
        settle = settle_latencies(make())
        for what, ms in (
            ("snake, path, status", snake),
            ("+ safety region", region),
            (f"path[{FAR_POINT}] dragged, the head mid-path: snake", far_snake),
            (f"path[{FAR_POINT}] dragged, the head mid-path: + region", far_region),
            ("drag end: holding region", settle),
            ("undo (everything)", undo),
            ("redo (everything)", redo),
        ):
            out.append((label, what, float(np.median(ms)), float(np.percentile(ms, 95))))
    return out


def library_parts(*, moves: int = 6) -> dict[str, float]:
    """The library's share of the 100-link rows, without the app around it (medians).

    ``holding_ms``: the region that holds the body rebuilt from the last one after
    path[250] moved about 10 mm; ``pieces``, ``kept`` (pieces whose holder was
    kept) and ``moved_kept`` (those of them the trail's ripple moved) for the last
    move. ``windows_ms``: the windows from path[FAR_POINT] to the head mid-path
    recomputed after path[FAR_POINT] moved, as a far drag frame does.
    """
    import dataclasses

    from scdm import SlidingControlPoints
    from scdm.safety import ControlRegion
    from scdm.safety import holding as sweeps

    scene = long_scene()
    path = np.asarray(scene.path, dtype=float)

    def solver(points: np.ndarray) -> SlidingControlPoints:
        return SlidingControlPoints.from_scene(dataclasses.replace(scene, path=points))

    region = ControlRegion.holding(solver(path), diameter=scene.robot.link_diameter)
    times, counts = [], (0, 0, 0)
    for i in range(moves):
        edited = path.copy()
        edited[250] += 10.0 * np.array([0.6, -0.6, 0.5]) * (1 if i % 2 == 0 else -1)
        scp = solver(edited)
        scp.windows()  # the app's frame has solved them already
        last = region._sweep.sweep
        tick = time.perf_counter()
        region = ControlRegion.holding(scp, diameter=scene.robot.link_diameter, previous=region)
        times.append((time.perf_counter() - tick) * 1e3)
        sweep = region._sweep.sweep
        if sweep is not None and last is not None:
            kept, _, shift = sweeps._reusable(sweep.pieces, sweep.blocks, last)
            counts = (len(sweep.pieces), len(kept), int((shift > 0).sum()))
        path = edited
    base = solver(path)
    base.windows()
    head_line = len(path) // 2
    window_times = []
    for i in range(20):
        edited = path[: head_line + 3].copy()
        edited[FAR_POINT] += 0.2 * np.array([1.0, -1.0, 0.5]) * (i + 1)
        tick = time.perf_counter()
        base.with_path(edited).windows()
        window_times.append((time.perf_counter() - tick) * 1e3)
    return {
        "holding_ms": float(np.median(times)),
        "pieces": counts[0],
        "kept": counts[1],
        "moved_kept": counts[2],
        "windows_ms": float(np.median(window_times)),
    }


def main() -> None:
    parts = library_parts()
    print(
        "## Library share at 100 links: holding region after a 10 mm move of path[250] "
        f"{parts['holding_ms']:.0f} ms ({parts['kept']:,} of {parts['pieces']:,} pieces keep "
        f"their holder, {parts['moved_kept']:,} of them moved); windows from path[{FAR_POINT}] "
        f"to the head mid-path {parts['windows_ms']:.1f} ms"
    )
    print()
    print("## Web app: control-point update (20 Hz drag), undo or redo to scene updates sent")
    print("| scene | sent | median | p95 |")
    print("| --- | --- | --- | --- |")
    for label, what, median, p95 in rows():
        print(f"| {label} | {what} | {median:.1f} ms | {p95:.1f} ms |")
    print()
    print("| scene | frames drawn per second, updates arriving at 20 Hz for 10 s |")
    print("| --- | --- |")
    for label, make in SCENES.items():
        print(f"| {label} | {drag_rate(make()):.1f} |")


if __name__ == "__main__":
    main()
