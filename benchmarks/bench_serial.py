"""Serial link throughput and latency for the demo robot (12 links: 36 cables and the drum).

The host (pyserial) sends SET_TARGETS frames one exchange at a time to the
device emulator over a real pseudo-terminal and times each send-to-ack. A pty
does not enforce the baud rate, so the measured rate is what the software
stack sustains; the wire-limited rate is computed from the frame sizes at 10
bits per byte (8N1): a serial line gives the smaller of the two.

Run: ``python -m benchmarks.bench_serial`` from the repository root.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from scdm.hardware.cables import CableGeometry
from scdm.hardware.emulator import DeviceEmulator
from scdm.hardware.protocol import ACK_FRAME_SIZE, Hello, SetTargets, set_targets_frame_size
from scdm.hardware.serial import SerialLink

N_LINKS = 12
FRAMES = 1000
BAUDS = (115_200, 1_000_000)


def _measure(baud: int, frames: int) -> dict[str, float]:
    """Send ``frames`` targets at ``baud`` and time every exchange."""
    lengths = CableGeometry().straight_lengths(N_LINKS)
    with DeviceEmulator(n_links=N_LINKS, watchdog_timeout=5.0) as device:
        link = SerialLink(port=device.port, baudrate=baud, reply_timeout=0.5)
        try:
            link.transact(Hello())
            latencies = []
            start = time.perf_counter()
            for k in range(frames):
                wiggle = 0.001 * (k % 7)
                message = SetTargets(
                    target_id=k,
                    duration_us=20_000,
                    lengths_um=tuple(int(v) for v in np.rint((lengths + wiggle) * 1e3)),
                    drum_urad=0,
                )
                sent = time.perf_counter()
                link.transact(message)
                latencies.append(time.perf_counter() - sent)
            elapsed = time.perf_counter() - start
            retries = link.stats.retries
        finally:
            link.close()
    latencies.sort()
    frame = set_targets_frame_size(3 * N_LINKS)
    exchange = frame + ACK_FRAME_SIZE
    return {
        "baud": baud,
        "frame_bytes": frame,
        "exchange_bytes": exchange,
        "measured_fps": frames / elapsed,
        "latency_median_ms": 1e3 * statistics.median(latencies),
        "latency_p95_ms": 1e3 * latencies[int(0.95 * (len(latencies) - 1))],
        "wire_fps_stop_and_wait": baud / 10 / exchange,
        "wire_fps_streaming": baud / 10 / frame,
        "wire_latency_ms": 1e3 * exchange * 10 / baud,
        "retries": retries,
    }


def main() -> list[dict[str, float]]:
    """Print and return the figures for each baud rate."""
    print(
        f"serial link, demo robot ({N_LINKS} links: {3 * N_LINKS} cables + drum), "
        f"{FRAMES} SET_TARGETS exchanges per baud rate over a pty"
    )
    print("note: a pty does not enforce the baud rate; 'wire' figures assume 8N1 at that rate")
    results = []
    for baud in BAUDS:
        r = _measure(baud, FRAMES)
        results.append(r)
        print(
            f"  {baud:>9} baud: frame {r['frame_bytes']} B (+{ACK_FRAME_SIZE} B ack); "
            f"pty measured {r['measured_fps']:.0f} frames/s, send-to-ack median "
            f"{r['latency_median_ms']:.3f} ms, p95 {r['latency_p95_ms']:.3f} ms; "
            f"wire-limited {r['wire_fps_stop_and_wait']:.0f} frames/s stop-and-wait "
            f"({r['wire_latency_ms']:.2f} ms per exchange), {r['wire_fps_streaming']:.0f} "
            f"frames/s one-way; retries {r['retries']}"
        )
        achievable = min(r["measured_fps"], r["wire_fps_stop_and_wait"])
        print(f"             -> a real line sustains about {achievable:.0f} targets/s")
    return results


if __name__ == "__main__":
    main()
