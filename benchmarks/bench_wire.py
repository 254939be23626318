"""Serial line use per control period: computed per setting, and measured on a paced emulator.

Part 1 (no timing): the table of :func:`scdm.hardware.wire.wire_table`, the
share of a 20 ms period the exchanges take on the line in the worst period
(one with telemetry) and on average, for 12/50/85/100/200 links x
115200/460800/921600 baud x telemetry every 1/5/10 periods (85 links is the
protocol's most; beyond it "n/a"). The README's line-use figure comes from
this table.

Part 2 (measured, short): the demo robot's period with telemetry (SET_TARGETS
+ ACK, GET_TELEMETRY + TELEMETRY) exchanged over a real pty with the device
emulator enforcing its baud rate (``DeviceEmulator(enforce_baud=True)``),
timed over ``PERIODS`` periods back to back per baud rate, against the wire
time the budget computes; the difference is the pty, thread wake-up and
Python overhead a real adapter's latency replaces.

Part 3 (measured, about 2 min): a whole ``first_reach`` run at 50 Hz through
``scdm device-sim --scene first_reach.json`` in its own process (a device is
another machine), the line paced (``--enforce-baud``) at the default baud and
unpaced: wall time against the planned time, the run's overruns and what they
lost, and the host's work per period.

Run: ``python -m benchmarks.bench_wire`` from the repository root (about 2 min;
``--quick`` leaves out part 3).
"""

from __future__ import annotations

import dataclasses
import statistics
import subprocess
import sys
import time

import numpy as np

from benchmarks.processes import start_device_process
from scdm.hardware.cables import CableGeometry
from scdm.hardware.controller import ControllerStatus
from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.plans import plan_from_current
from scdm.hardware.protocol import GetTelemetry, Hello, SetTargets
from scdm.hardware.serial import SerialController, SerialLink
from scdm.hardware.timing import PeriodStats
from scdm.hardware.wire import MAX_LINE_USE, wire_budget, wire_table
from scdm.scene.bundled import bundled_scene_path
from scdm.scene.scene_file import Scene
from scdm.scp import SlidingControlPoints

N_LINKS = 12
PERIODS = 40
BAUDS = (115_200, 460_800, 921_600)
PERIOD = 0.02


def _measure(baud: int) -> dict[str, float]:
    """Time ``PERIODS`` periods with telemetry at ``baud`` on the paced emulator."""
    lengths = CableGeometry().straight_lengths(N_LINKS)
    wire = tuple(int(v) for v in np.rint(lengths * 1e3))
    with DeviceEmulator(
        n_links=N_LINKS, watchdog_timeout=5.0, baud=baud, enforce_baud=True
    ) as device:
        link = SerialLink(port=device.port, baudrate=baud, reply_timeout=0.5)
        try:
            link.transact(Hello())
            times = []
            for k in range(PERIODS):
                start = time.perf_counter()
                link.transact(SetTargets(k, 20_000, wire, 0))
                link.transact(GetTelemetry())
                times.append(time.perf_counter() - start)
            retries = link.stats.retries
        finally:
            link.close()
    times.sort()
    budget = wire_budget(n_links=N_LINKS, baud=baud, period=PERIOD, telemetry_every=1)
    return {
        "baud": baud,
        "wire_ms": 1e3 * budget.worst_seconds,
        "median_ms": 1e3 * statistics.median(times),
        "p95_ms": 1e3 * times[int(0.95 * (len(times) - 1))],
        "retries": retries,
    }


@dataclasses.dataclass(frozen=True)
class WholeRun:
    """A whole run played to ``scdm device-sim`` in its own process (see :func:`whole_run`)."""

    n_targets: int
    planned: float  # s: one period per target
    wall: float  # s: from start() to the run's end
    status: ControllerStatus
    stats: PeriodStats | None

    def describe(self, *, paced: bool) -> str:
        return (
            f"  {'paced' if paced else 'unpaced'}: {self.status.state}, {self.n_targets} targets, "
            f"planned {self.planned:.2f} s, took {self.wall:.2f} s "
            f"({100 * (self.wall / self.planned - 1):+.2f} %); {self.stats}"
        )


def whole_run(*, enforce_baud: bool, share: float = 1.0) -> WholeRun:
    """first_reach uncoiled at 50 Hz through ``scdm device-sim`` in its own process.

    The default settings (baud, telemetry rate, period), the line paced as a
    UART's or not; the device starts in the plan's first pose. ``share``: the
    run ends at rest with the head at this share of the path (1: its end).
    """
    path = bundled_scene_path("first_reach")
    scene = Scene.load(path)
    stop = None if share >= 1.0 else share * SlidingControlPoints.from_scene(scene).path_length
    traj = plan_from_current(scene, head_length=0.0, stop=stop)
    planned = traj.n_samples * traj.period
    pace = ["--enforce-baud"] if enforce_baud else []
    device, port = start_device_process(
        None, args=["--scene", str(path), *pace], stderr=subprocess.DEVNULL
    )
    try:
        with SerialController(port=port) as controller:
            controller.connect()
            controller.load(traj)
            start = time.monotonic()
            controller.start()
            status = controller.wait(3.0 * planned)
            wall = time.monotonic() - start
            stats = controller.period_stats()
    finally:
        device.terminate()
        device.wait(timeout=10)
    return WholeRun(traj.n_samples, planned, wall, status, stats)


def main(argv: list[str] | None = None) -> list[dict[str, float]]:
    """Print the table and the measured periods; return the measurements."""
    quick = "--quick" in (sys.argv[1:] if argv is None else argv)
    print(
        f"serial line use per {PERIOD * 1e3:g} ms control period: worst period (average); "
        f"bold fits with {100 - 100 * MAX_LINE_USE:.0f} % spare"
    )
    print(wire_table(period=PERIOD))
    print()
    print(
        f"demo robot ({N_LINKS} links), one period with telemetry over a pty, the emulator "
        f"enforcing its baud rate ({PERIODS} periods each)"
    )
    results = []
    for baud in BAUDS:
        r = _measure(baud)
        results.append(r)
        print(
            f"  {baud:>7} baud: wire {r['wire_ms']:.2f} ms, measured median "
            f"{r['median_ms']:.2f} ms, p95 {r['p95_ms']:.2f} ms; retries {r['retries']}"
        )
    if not quick:
        print()
        print("first_reach at 50 Hz through scdm device-sim in its own process, default baud")
        for paced in (True, False):
            print(whole_run(enforce_baud=paced).describe(paced=paced), flush=True)
    return results


if __name__ == "__main__":
    main()
