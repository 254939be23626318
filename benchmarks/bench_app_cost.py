"""The app on the largest scenes the bounds admit: time to show them, and whether it stays live.

Run ``python -m benchmarks.bench_app_cost [NAME ...]`` (default ``edge``,
``realistic`` and ``demo``, scenes of :mod:`benchmarks.bench_cost`). Each
scene is opened in the app on a viser server with no browser, in a fresh
child process, and the child prints: the time to the first drawn frame, the
time until every background job (whole-path analysis, region, R-SCP) is done,
how long a head move then takes to be drawn (the app stays responsive while
it computes: the GUI only records requests), the peak resident memory, and
what R-SCP answered (a plan, or the bound that refused it). The target
(issue 22, item 5) is 60 s and 2 GB per scene.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time

DEFAULT = ("edge", "realistic", "demo")
IDLE_TIMEOUT = 300.0
"""Seconds a child waits for the app to finish its background work."""


def _child(name: str) -> None:
    import viser

    from benchmarks.bench_cost import scenes
    from scdm import Scene
    from scdm_app import App

    scene = Scene.from_json(json.dumps(scenes()[name][0]()), name=name)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    start = time.monotonic()
    app = App(server, scene)
    first = None
    while time.monotonic() - start < IDLE_TIMEOUT:
        if first is None and app.frame is not None:
            first = time.monotonic() - start
        if app.wait_idle(0.5):
            break
    idle = time.monotonic() - start
    moved = time.monotonic()
    app.set_head(app.path_length() * 0.3)
    drawn = app.wait_frame()
    move_s = time.monotonic() - moved
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rscp = app.rscp[2] if app.rscp and app.rscp[2] else "planned"
    print(
        f"{name:10s} first frame {first or float('nan'):5.1f} s, all done {idle:5.1f} s, "
        f"head move drawn in {move_s:.2f} s ({'ok' if drawn else 'NOT DRAWN'}), "
        f"peak {peak:6.0f} MB; R-SCP: {str(rscp)[:160]}",
        flush=True,
    )
    app.close()
    server.stop()


def main(names: list[str]) -> None:
    for name in names or DEFAULT:
        subprocess.run([sys.executable, "-m", "benchmarks.bench_app_cost", "--child", name])


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        _child(sys.argv[2])
    else:
        main(sys.argv[1:])
