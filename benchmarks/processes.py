"""The host and the device as processes of their own: what the watchdog figures kill.

The watchdog and serial tests (tests/test_watchdog.py, tests/test_serial_link.py) and the
e-stop benchmark (bench_estop.py) SIGKILL a host streaming a motion and time how long the
device takes to stop on its own, or hang (SIGSTOP) or kill the emulated device and time
how long the host takes to report a fault. Each side runs as its own interpreter so that
killing it leaves the other with nobody talking to it, as when a real host or device fails.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence

HOST = """
import sys, time
import numpy as np
from scdm.hardware.trajectory import trajectory_from_angles
from scdm.hardware.serial import SerialController

links = int(sys.argv[2])
t = np.arange(1500) * 0.02
angles = np.zeros((1500, links, 2))
angles[:, :, 0] = np.radians(12.0) * (np.sin(np.pi * t / t[-1]) ** 2)[:, None]
traj = trajectory_from_angles(
    angles, period=0.02, link_length=200.0, base_position=np.zeros(3), base_rotation=np.eye(3)
)
controller = SerialController(port=sys.argv[1])
controller.connect()
controller.load(traj)
controller.start()
print("started", flush=True)
time.sleep(60)
"""
"""The host's script: 30 s of a smooth bend (every link to 12 deg and back), then it idles."""


def start_device_process(
    n_links: int | None = None, *, args: Sequence[str] = (), stderr: int | None = None
) -> tuple[subprocess.Popen[str], str]:
    """Start ``python -m scdm.hardware.emulator`` (what ``scdm device-sim`` runs).

    Args:
        n_links: The emulated device's number of links (None: leave ``--links`` out, e.g.
            when ``args`` give a ``--scene``).
        args: More options of ``scdm device-sim`` (``--scene F``, ``--enforce-baud``, ...).
        stderr: Where its log goes (``subprocess.PIPE``, ``DEVNULL``; None: this process's).

    Returns:
        The process and the pty it serves; the caller kills the process.

    Raises:
        RuntimeError: The process ended before it named its port.
    """
    links = [] if n_links is None else ["--links", str(n_links)]
    device = subprocess.Popen(
        [sys.executable, "-m", "scdm.hardware.emulator", *links, *args],
        stdout=subprocess.PIPE,
        stderr=stderr,
        text=True,
    )
    port = device.stdout.readline().strip() if device.stdout is not None else ""
    if not port:
        device.kill()
        device.wait()
        raise RuntimeError("the device emulator ended before it named its port")
    return device, port


def start_streaming_host(port: str, n_links: int) -> subprocess.Popen[str]:
    """Start a host process on ``port`` and return once it has started the motion.

    Args:
        port: The device's serial port (e.g. a :class:`scdm.hardware.DeviceEmulator`'s pty).
        n_links: The device's number of links.

    Returns:
        The running process; the caller kills it.

    Raises:
        RuntimeError: The process ended or said something else before it started.
    """
    host = subprocess.Popen(
        [sys.executable, "-c", HOST, port, str(n_links)], stdout=subprocess.PIPE, text=True
    )
    said = host.stdout.readline().strip() if host.stdout is not None else ""
    if said != "started":
        host.kill()
        host.wait()
        raise RuntimeError(f"the host process did not start the motion (it said {said!r})")
    return host
