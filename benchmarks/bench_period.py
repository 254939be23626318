"""Per-period host cost of the streaming loop (Live and ``scdm teleop``) at 12 to 200 links.

Each control period the loop takes the latest command, steps the online
follower, builds the one-sample target and streams it
(:meth:`scdm.hardware.StreamingController.stream`: guard, send, measure
against the last target, wait for the next period). The controller's own
:class:`~scdm.hardware.timing.PeriodMeter` measures each period's work from
the wake-up to the next sleep, so this is the figure a user's run reports.

The simulated controller runs on its virtual clock here, so that the
drives' simulation (which a real robot does in its own hardware) is not
counted and the figure is the host's alone. The head is sent back and forth
between two targets, so that every period moves. Reported per robot: the
loop's work per period (median, p99, max, in wall time with nothing else
running) and, apart, what one telemetry conversion costs (measured cables
to joint points; the app's view and ``scdm teleop`` pay it off the loop or
every few periods). A played plan (``scdm send``: the same loop without the
follower, from ``scdm.hardware.plan_for_controller``) is measured too.

Robots: the app's scene ``first_reach`` (12 links on a drum), then feeders
of 50, 100 and 200 links of 100 mm (:func:`benchmarks.bench_app.long_scene`).

Run: ``python -m benchmarks.bench_period`` from the repository root (about 1 min).
"""

from __future__ import annotations

import gc
import time

import numpy as np

from benchmarks.bench_app import long_scene
from scdm import Scene
from scdm.hardware import SimController, plan_for_controller, sample_for_controller
from scdm.motion import FollowerModel, OnlineFollower, Target
from scdm.scene import app_scene_path

PERIODS = 1500
"""Periods measured per robot (30 s of control time)."""
TELEMETRY_REPEATS = 50


def _scenes() -> list[Scene]:
    return [Scene.load(app_scene_path())] + [
        long_scene(n_links=n, n_points=max(60, n // 2 + 40)) for n in (50, 100, 200)
    ]


def measure(scene: Scene, *, periods: int = PERIODS) -> dict[str, float]:
    """The loop's per-period work and one telemetry conversion on ``scene`` (ms)."""
    model = FollowerModel.from_scene(scene)
    low, high = 0.1 * model.path_length, 0.6 * model.path_length
    follower = OnlineFollower(model, head_length=low)
    goal = high
    with SimController(realtime=False) as controller:
        controller.connect()
        gc.collect()
        gc.freeze()
        try:
            for _ in range(periods):
                sample = follower.step(Target(goal))
                if sample.state == "at_target":
                    goal = low if goal == high else high
                controller.stream(sample_for_controller(sample, scene, model))
            stats = controller.period_stats()
            costs = []
            for _ in range(TELEMETRY_REPEATS):
                controller._telemetry_cache = None  # measure the conversion, not the cache
                tick = time.perf_counter()
                controller.telemetry()
                costs.append(time.perf_counter() - tick)
        finally:
            gc.unfreeze()
    played = plan_for_controller(scene, start=low, stop=high)
    with SimController(realtime=False) as controller:
        controller.connect()
        controller.run(played, timeout=600.0)
        send = controller.period_stats()
    assert stats is not None and send is not None
    return {
        "send_median": send.work_median * 1e3,
        "send_p99": send.work_p99 * 1e3,
        "send_overruns": send.overruns,
        "links": scene.robot.n_links,
        "periods": stats.periods,
        "median": stats.work_median * 1e3,
        "p99": stats.work_p99 * 1e3,
        "max": stats.work_max * 1e3,
        "cpu_p99": stats.cpu_p99 * 1e3,
        "overruns": stats.overruns,
        "telemetry": float(np.median(costs)) * 1e3,
    }


def main() -> None:
    print(
        "| links | periods | work median (ms) | p99 (ms) | max (ms) | CPU p99 (ms) "
        "| telemetry, one conversion (ms) | send: work median / p99 (ms) |"
    )
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for scene in _scenes():
        r = measure(scene)
        print(
            f"| {r['links']} | {r['periods']} | {r['median']:.2f} | {r['p99']:.2f} "
            f"| {r['max']:.2f} | {r['cpu_p99']:.2f} | {r['telemetry']:.2f} "
            f"| {r['send_median']:.2f} / {r['send_p99']:.2f} |"
        )


if __name__ == "__main__":
    main()
