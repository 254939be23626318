"""The app's Live mode: time to rest after the operator's browser disconnects.

The app's Live loop (:class:`scdm_app.robot.live.LiveLoop`) streams to the
simulated controller in real time on the app's default scene
(``first_reach``). Each trial drives the head forward at full speed for a
while (the speed command repeated faster than the dead man), then the
holder disconnects (the server's disconnect hook). Reported over the
trials: the head speed at the disconnect, the time from the disconnect to
the first commanded sample at rest (control time, and wall time on the
loop's thread), the head travel while braking, and the largest joint
acceleration over a_max while braking (finite differences of the commanded
joint points; at most 1 means within a_max).

Run: ``python -m benchmarks.bench_live`` from the repository root (about 15 s).
"""

from __future__ import annotations

import time

import numpy as np

from scdm import Scene
from scdm.hardware import SimController
from scdm.motion import Speed
from scdm.scene import app_scene_path
from scdm_app.robot.live import LiveLoop

TRIALS = 8
OWNER = 1


def _wait(predicate, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError("the Live loop did not get there in time")
        time.sleep(0.002)


def main() -> None:
    scene = Scene.load(app_scene_path())
    period, a_max = scene.limits.period, scene.limits.a_max
    controller = SimController(realtime=True)
    controller.connect()
    loop = LiveLoop(controller, scene, head_length=0.0, owner=OWNER)
    rows = []
    try:
        _wait(lambda: loop.view().sample is not None, 30.0)
        for trial in range(TRIALS):
            loop.take_control(OWNER)
            drive = 0.3 + 0.1 * trial  # s of full-speed drive: different speeds at the cut
            end = time.monotonic() + drive
            while time.monotonic() < end:
                loop.command(Speed(1.0), client=OWNER)
                time.sleep(0.1)
            cut = loop.view().sample
            assert cut is not None
            wall = time.monotonic()
            loop.client_gone(OWNER)
            _wait(lambda: (s := loop.view().sample) is not None and s.state != "moving")
            wall = time.monotonic() - wall
            samples = [s for s in list(loop.samples) if s.t >= cut.t - 2 * period]
            rest = next(s for s in samples if s.t > cut.t and s.state != "moving")
            joints = np.stack([s.joints for s in samples if s.t <= rest.t])
            accel = np.linalg.norm(np.diff(joints, 2, axis=0), axis=-1) / period**2
            rows.append(
                (
                    abs(cut.head_speed),
                    rest.t - cut.t,
                    wall,
                    abs(rest.head_length - cut.head_length),
                    float(accel.max()) / a_max,
                )
            )
    finally:
        loop.finish()
        loop.join(10.0)
        controller.close()
    data = np.array(rows)
    print("| Live mode: disconnect to rest (first_reach, sim, real time) | value |")
    print("| --- | --- |")
    print(f"| trials | {len(rows)} |")
    print(
        f"| head speed at the disconnect (mm/s) | "
        f"{data[:, 0].min():.1f} to {data[:, 0].max():.1f} |"
    )
    print(
        f"| time to rest, control time (s): median, max | "
        f"{np.median(data[:, 1]):.3f}, {data[:, 1].max():.3f} |"
    )
    print(
        f"| time to rest, wall (s): median, max | "
        f"{np.median(data[:, 2]):.3f}, {data[:, 2].max():.3f} |"
    )
    print(f"| head travel while braking (mm): max | {data[:, 3].max():.2f} |")
    print(f"| largest joint acceleration / a_max while braking | {data[:, 4].max():.3f} |")


if __name__ == "__main__":
    main()
