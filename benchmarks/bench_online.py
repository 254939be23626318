"""Online following figures: per-period cost, time to a held target, command-to-wire latency.

1. Per-period cost of :meth:`OnlineFollower.step` on the demo scene under a
   command mix (speeds both ways, targets, stops, a new command every few
   periods), angles and drum rotation included: median and 99th percentile.
2. Time to a held target from rest against the offline time-optimal plan
   (``scdm.plan``, method ``optimal``) for the same move: the ratio.
3. Over a real pty at 1 Mbaud (the emulated device, 12 links, the
   ``external_maintenance`` scene, whose start holds the joint limits): an
   operator thread sets a new target at random moments; the control loop
   takes it at the next period, steps the follower and streams the sample.
   Reported: command to the first frame of the new target on the wire, and
   to the device's acknowledgement of it (median, p95).

Run: ``python -m benchmarks.bench_online`` from the repository root (about 10 s).
"""

from __future__ import annotations

import gc
import random
import threading
import time

import numpy as np

from scdm import MotionLimits, Scene, SlidingControlPoints, plan
from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.locate import planned_positions
from scdm.hardware.plans import sample_for_controller
from scdm.hardware.serial import SerialController
from scdm.motion import FollowerModel, OnlineFollower, Speed, Stop, Target, follow_to
from scdm.scene.bundled import bundled_scene_path

MOVES = [(0.0, 1200.0), (500.0, 100.0), (1300.0, 1250.0), (2000.0, 2399.0), (800.0, 820.0)]
COMMANDS = 40


def per_period_cost(model: FollowerModel, steps: int = 4000) -> tuple[float, float]:
    gc.collect()
    gc.freeze()  # as scdm teleop does: setup objects leave the collector's generations
    rng = random.Random(3)
    follower = OnlineFollower(model, head_length=600.0)
    times = []
    command: Speed | Target | Stop = Speed(1.0)
    for k in range(steps):
        if k % 7 == 0:
            pick = rng.random()
            if pick < 0.4:
                command = Speed(rng.uniform(-1.0, 1.0))
            elif pick < 0.9:
                command = Target(rng.uniform(300.0, 1800.0))
            else:
                command = Stop()
        start = time.perf_counter()
        follower.step(command)
        times.append(time.perf_counter() - start)
    ms = 1e3 * np.array(times)
    return float(np.median(ms)), float(np.percentile(ms, 99))


def held_target_ratios(scene: Scene, model: FollowerModel) -> list[tuple[float, float, float]]:
    out = []
    for start, stop in MOVES:
        follower = OnlineFollower(model, head_length=start)
        online = len(follow_to(follower, stop)) * model.limits.period
        offline = plan(scene, start=min(start, stop), stop=max(start, stop)).duration
        out.append((start, stop, online / offline))
    return out


class _TimedSerial(SerialController):
    """Records when each target frame leaves and when its acknowledgement arrives."""

    sends: list[tuple[float, float]]

    def _send(self, index: int, positions: np.ndarray, duration: float) -> str | None:
        begin = time.monotonic()
        out = super()._send(index, positions, duration)
        self.sends.append((begin, time.monotonic()))
        return out


def wire_latency() -> tuple[list[float], list[float]]:
    scene = Scene.load(bundled_scene_path("external_maintenance"))
    model = FollowerModel.from_scene(scene)
    follower = OnlineFollower(model, head_length=100.0)
    latest: list[tuple[float, Target]] = []
    lock = threading.Lock()
    done = threading.Event()

    def operator() -> None:
        rng = random.Random(5)
        for i in range(COMMANDS):
            time.sleep(rng.uniform(0.05, 0.15))
            with lock:
                latest.append((time.monotonic(), Target(100.0 + 40.0 * (i % 2))))
        done.set()

    wire, ack = [], []
    # The device where the follower starts: a straight one is beyond the start tolerance.
    initial = planned_positions(scene, 100.0)
    with DeviceEmulator(n_links=12, initial=initial) as device:
        controller = _TimedSerial(port=device.port, baudrate=1_000_000)
        controller.sends = []
        with controller:
            controller.connect()
            command: Target | Stop = Stop()
            for _ in range(10):  # through the approach from the device's pose, at rest
                controller.stream(sample_for_controller(follower.step(command), scene, model))
            thread = threading.Thread(target=operator, daemon=True)
            thread.start()
            pending: float | None = None
            while not done.is_set() or pending is not None:
                with lock:
                    if latest:
                        arrived, command = latest[-1]
                        latest.clear()
                        pending = arrived
                sample = follower.step(command)
                before = len(controller.sends)
                controller.stream(sample_for_controller(sample, scene, model))
                if pending is not None and len(controller.sends) > before:
                    begin, end = controller.sends[before]
                    wire.append(1e3 * (begin - pending))
                    ack.append(1e3 * (end - pending))
                    pending = None
            controller.stop()
    return wire, ack


def main() -> None:
    scene = Scene.load(bundled_scene_path())
    start = time.perf_counter()
    model = FollowerModel(SlidingControlPoints.from_scene(scene), MotionLimits.from_scene(scene))
    build = 1e3 * (time.perf_counter() - start)
    median, p99 = per_period_cost(model)
    print("| online follower (demo) | value |")
    print("|---|---|")
    print(f"| model build (once per control-point set) | {build:.0f} ms |")
    print(f"| per-period cost, median | {median:.3f} ms |")
    print(f"| per-period cost, p99 | {p99:.3f} ms |")
    for a, b, ratio in held_target_ratios(scene, model):
        print(f"| time to held target {a:g} -> {b:g} mm / offline optimum | {ratio:.3f} |")
    wire, ack = wire_latency()
    print(
        f"| command -> first frame on the wire (pty, 1 Mbaud), median / p95 "
        f"| {np.median(wire):.1f} / {np.percentile(wire, 95):.1f} ms |"
    )
    print(
        f"| command -> device acknowledgement (pty, 1 Mbaud), median / p95 "
        f"| {np.median(ack):.1f} / {np.percentile(ack, 95):.1f} ms |"
    )


if __name__ == "__main__":
    main()
