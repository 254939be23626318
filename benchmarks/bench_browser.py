"""CPU an idle app page costs a browser that renders without a GPU, by lighting.

Headless Chromium (Debian's ``chromium``, as the end-to-end tests use it) draws
WebGL in software, as a browser on a remote desktop or in a virtual machine
without a GPU does. For each ``scdm-app --lighting`` choice the demo is served,
one page opened (half a device pixel per CSS pixel, as the tests open theirs)
and the CPU time of every Chromium process read from ``/proc``: over the first
``FIRST`` seconds after the page is opened (where the full lighting's
environment map is prefiltered) and, after that, as cores used over
``SECONDS`` of doing nothing.

Run: ``python -m benchmarks.bench_browser`` from the repository root, with the
test extras installed (about two minutes). Linux only (``/proc``).
"""

from __future__ import annotations

import os
import pathlib
import statistics
import sys
import time

FIRST = 15.0
SECONDS = 10.0
ROUNDS = 2


def chromium_cpu_seconds() -> float:
    """User and system CPU seconds of every Chromium process so far."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for proc in pathlib.Path("/proc").glob("[0-9]*"):
        try:
            if "chrom" not in (proc / "comm").read_text():
                continue
            fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # gone meanwhile
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def idle_page(lighting: str) -> tuple[float, float]:
    """(CPU seconds in the page's first FIRST seconds, cores used idle after), one lighting."""
    from scdm import Scene, demo_scene_path
    from scdm_app import App
    from scdm_app.server.origin import make_server
    from scdm_app.view.lighting import configure_lighting
    from tests._helpers import launched_browser, open_page

    server = make_server(host="127.0.0.1", port=0)
    configure_lighting(server, lighting)  # type: ignore[arg-type]
    app = App(server, Scene.load(demo_scene_path()))
    try:
        assert app.wait_idle(120.0)
        with launched_browser() as browser:
            start = chromium_cpu_seconds()
            opened = time.perf_counter()
            page = open_page(browser, app)
            time.sleep(max(0.0, opened + FIRST - time.perf_counter()))
            first = chromium_cpu_seconds() - start
            cpu, tick = chromium_cpu_seconds(), time.perf_counter()
            time.sleep(SECONDS)
            cores = (chromium_cpu_seconds() - cpu) / (time.perf_counter() - tick)
            page.close()
        return first, cores
    finally:
        app.close()
        server.stop()


def main() -> None:
    load = os.getloadavg()[0]
    print(f"## Browser without a GPU: an idle app page (demo; load {load:.1f} before)")
    print(f"| lighting | Chromium CPU, first {FIRST:.0f} s of a page | then idle (cores) |")
    print("| --- | --- | --- |")
    for lighting in ("full", "plain"):
        runs = [idle_page(lighting) for _ in range(ROUNDS)]
        first = statistics.median(f for f, _ in runs)
        cores = statistics.median(c for _, c in runs)
        print(f"| {lighting} | {first:.1f} s | {cores:.2f} |")


if __name__ == "__main__":
    if not sys.platform.startswith("linux"):
        raise SystemExit("bench_browser reads /proc: Linux only")
    main()
