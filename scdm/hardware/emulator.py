"""Device emulator: the scdm protocol served on a real pseudo-terminal, driving simulated actuators.

``scdm device-sim`` (or ``python -m scdm.hardware.emulator``) creates a pty, prints
the path of its terminal side (``/dev/pts/N``) as the first line of stdout,
and serves until SIGINT or SIGTERM. A host opens that path with pyserial as
if it were a USB serial adapter. Fault injection (corrupted or dropped
replies, stuck actuators) exercises the host's retries and fault handling.

Device behaviour (docs/protocol.md): a watchdog stops the motors when no
valid frame arrived for ``watchdog_timeout`` after a hello, and refuses
targets until a reset or a new hello; an e-stop stops the motors at once and
stays latched until a reset; a repeated sequence number is answered from the
reply cache without acting again.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import select
import signal
import sys
import threading
import time
import tty
from collections.abc import Sequence

import numpy as np

from scdm.hardware.cables import CableGeometry
from scdm.hardware.protocol import (
    PROTOCOL_VERSION,
    Ack,
    BadFrame,
    DeviceState,
    DeviceTelemetry,
    ErrorCode,
    EStop,
    Frame,
    FrameDecoder,
    GetTelemetry,
    Heartbeat,
    Hello,
    HelloReply,
    Message,
    Nak,
    Pause,
    ProtocolError,
    Reset,
    Resume,
    SetTargets,
    decode_message,
    encode_message,
)
from scdm.hardware.sim import SimulatedActuators


@dataclasses.dataclass(frozen=True)
class EmulatorStats:
    """What the emulator saw and did.

    Attributes:
        frames: valid frames received.
        bad_frames: frames or bytes thrown away (bad CRC, noise).
        repeats: frames answered from the reply cache (a host retry).
        targets: SetTargets accepted.
        replies_dropped: replies not sent (fault injection).
        replies_corrupted: replies sent with a flipped bit (fault injection).
        watchdog_trips: times the watchdog stopped the motors.
    """

    frames: int = 0
    bad_frames: int = 0
    repeats: int = 0
    targets: int = 0
    replies_dropped: int = 0
    replies_corrupted: int = 0
    watchdog_trips: int = 0


class DeviceEmulator:
    """A protocol device on a pty, in a thread (start/stop) or in the foreground (serve).

    Args:
        n_links: N; the device has 3N cables and a drum.
        geometry: actuator limits.
        watchdog_timeout: stop the motors after this long without a valid frame (s).
        corrupt_fraction: fraction of replies sent with one bit flipped.
        drop_fraction: fraction of replies not sent at all.
        stuck: actuators that do not move.
        seed: random seed for fault injection.
        initial: starting actuator positions (3N + 1,); straight and drum at 0 if None.
    """

    def __init__(
        self,
        *,
        n_links: int = 12,
        geometry: CableGeometry | None = None,
        watchdog_timeout: float = 0.5,
        corrupt_fraction: float = 0.0,
        drop_fraction: float = 0.0,
        stuck: Sequence[int] = (),
        seed: int | None = None,
        initial: np.ndarray | None = None,
    ) -> None:
        self.n_links = n_links
        self.actuators = SimulatedActuators(
            n_segments=n_links,
            geometry=CableGeometry() if geometry is None else geometry,
            initial=initial,
            stuck=stuck,
        )
        self.watchdog_timeout = watchdog_timeout
        self.corrupt_fraction = corrupt_fraction
        self.drop_fraction = drop_fraction
        self._rng = np.random.default_rng(seed)
        self._decoder = FrameDecoder()
        self._state = DeviceState.IDLE
        self._fault = 0
        self._armed = False
        self._last_frame = time.monotonic()
        self._last_target = 0
        self._cache: tuple[int, int, bytes, Message] | None = None
        self._tx = bytearray()
        self._stats = EmulatorStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._t0 = time.monotonic()

    @property
    def state(self) -> DeviceState:
        """The device state."""
        with self._lock:
            return self._state

    @property
    def stats(self) -> EmulatorStats:
        """Counters so far."""
        with self._lock:
            return self._stats

    def start(self) -> DeviceEmulator:
        """Serve in a background thread; returns self (the path is ``port``)."""
        self._thread = threading.Thread(target=self.serve, daemon=True)
        self._thread.start()
        return self

    def request_stop(self) -> None:
        """Ask serve() to return (safe from a signal handler)."""
        self._stop.set()

    def stop(self) -> None:
        """Stop serving and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> DeviceEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def serve(self) -> None:
        """Serve until stop() (or the stop event) is set."""
        last = time.monotonic()
        while not self._stop.is_set():
            writers = [self._master] if self._tx else []
            readable, writable, _ = select.select([self._master], writers, [], 0.002)
            if readable:
                self._receive()
            if writable or self._tx:
                self._flush()
            now = time.monotonic()
            self.actuators.advance(now - last)
            last = now
            self._check_watchdog(now)

    def _receive(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # the terminal side went away for good
            self._stop.set()
            return
        for event in self._decoder.feed(data):
            if isinstance(event, BadFrame):
                self._count(bad_frames=1)
                if event.seq is not None:
                    self._reply(event.seq, Nak(ErrorCode.BAD_CRC, self.state))
                continue
            self._handle(event)

    def _handle(self, frame: Frame) -> None:
        with self._lock:
            self._last_frame = time.monotonic()
            self._stats = _bump(self._stats, frames=1)
            cached = self._cache
        if (
            cached is not None
            and cached[:3] == (frame.seq, frame.command, frame.payload)
            and frame.command != Hello.COMMAND
        ):
            self._count(repeats=1)
            self._reply(frame.seq, cached[3])
            return
        try:
            message = decode_message(frame)
        except ProtocolError as exc:
            reply: Message = Nak(exc.code, self.state)
        else:
            reply = self._act(message)
        with self._lock:
            self._cache = (frame.seq, frame.command, frame.payload, reply)
        self._reply(frame.seq, reply)

    def _act(self, message: Message) -> Message:
        with self._lock:
            if self._state == DeviceState.MOVING and not self.actuators.moving:
                self._state = DeviceState.IDLE
            if isinstance(message, Hello):
                return self._hello(message)
            if isinstance(message, SetTargets):
                return self._set_targets(message)
            if isinstance(message, GetTelemetry):
                return self._telemetry()
            if isinstance(message, EStop):
                self.actuators.emergency_stop()
                self._state, self._fault = DeviceState.ESTOP, ErrorCode.ESTOP_LATCHED
                return Ack(self._state)
            if isinstance(message, Reset):
                self.actuators.enable()
                self.actuators.hold()
                self._state, self._fault = DeviceState.IDLE, 0
                return Ack(self._state)
            if isinstance(message, Heartbeat):
                return Ack(self._state)
            return self._pause_resume(message)

    def _hello(self, message: Hello) -> Message:
        if message.version != PROTOCOL_VERSION:
            return Nak(ErrorCode.BAD_VERSION, self._state)
        self._armed = True
        if self._state == DeviceState.WATCHDOG:  # a new host session clears a watchdog trip
            self.actuators.enable()
            self._state, self._fault = DeviceState.IDLE, 0
        return HelloReply(PROTOCOL_VERSION, 3 * self.n_links, 1)

    def _refusal(self) -> ErrorCode | None:
        if self._state == DeviceState.ESTOP:
            return ErrorCode.ESTOP_LATCHED
        if self._state == DeviceState.WATCHDOG:
            return ErrorCode.WATCHDOG_TRIPPED
        return None

    def _set_targets(self, message: SetTargets) -> Message:
        refusal = self._refusal()
        if refusal is None and self._state == DeviceState.PAUSED:
            refusal = ErrorCode.PAUSED
        if refusal is None and len(message.lengths_um) != 3 * self.n_links:
            refusal = ErrorCode.WRONG_COUNT
        if refusal is not None:
            return Nak(refusal, self._state)
        positions = np.append(
            np.asarray(message.lengths_um, float) * 1e-3, message.drum_urad * 1e-6
        )
        self.actuators.set_targets(positions, message.duration_us * 1e-6)
        self._state, self._last_target = DeviceState.MOVING, message.target_id
        self._stats = _bump(self._stats, targets=1)
        return Ack(self._state)

    def _pause_resume(self, message: Message) -> Message:
        refusal = self._refusal()
        if refusal is not None:
            return Nak(refusal, self._state)
        if isinstance(message, Pause):
            self.actuators.hold()
            self._state = DeviceState.PAUSED
        elif isinstance(message, Resume):
            self._state = DeviceState.IDLE
        else:
            return Nak(ErrorCode.UNKNOWN_COMMAND, self._state)
        return Ack(self._state)

    def _telemetry(self) -> DeviceTelemetry:
        measured = self.actuators.measured()
        return DeviceTelemetry(
            state=self._state,
            fault=self._fault,
            last_target_id=self._last_target,
            time_ms=int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF,
            lengths_um=tuple(int(v) for v in np.rint(measured[:-1] * 1e3)),
            drum_urad=int(np.rint(measured[-1] * 1e6)),
        )

    def _check_watchdog(self, now: float) -> None:
        with self._lock:
            quiet = now - self._last_frame
            if not self._armed or quiet <= self.watchdog_timeout:
                return
            if self._state in (DeviceState.ESTOP, DeviceState.WATCHDOG):
                return
            self.actuators.emergency_stop()
            self._state, self._fault = DeviceState.WATCHDOG, ErrorCode.WATCHDOG_TRIPPED
            self._armed = False
            self._stats = _bump(self._stats, watchdog_trips=1)

    def _reply(self, seq: int, message: Message) -> None:
        if self.drop_fraction and self._rng.random() < self.drop_fraction:
            self._count(replies_dropped=1)
            return
        data = bytearray(encode_message(message, seq=seq))
        if self.corrupt_fraction and self._rng.random() < self.corrupt_fraction:
            data[int(self._rng.integers(len(data)))] ^= 1 << int(self._rng.integers(8))
            self._count(replies_corrupted=1)
        self._tx += data
        self._flush()

    def _flush(self) -> None:
        try:
            written = os.write(self._master, self._tx)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._tx.clear()
            return
        del self._tx[:written]

    def _count(self, **deltas: int) -> None:
        with self._lock:
            self._stats = _bump(self._stats, **deltas)


def _bump(stats: EmulatorStats, **deltas: int) -> EmulatorStats:
    return dataclasses.replace(stats, **{k: getattr(stats, k) + v for k, v in deltas.items()})


def build_parser() -> argparse.ArgumentParser:
    """Options of ``scdm device-sim``."""
    parser = argparse.ArgumentParser(
        prog="scdm device-sim",
        description="Serve the scdm serial protocol on a pseudo-terminal, driving simulated "
        "actuators. Prints the terminal path (/dev/pts/N) as the first line.",
    )
    add_device_sim_arguments(parser)
    return parser


def add_device_sim_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scdm device-sim`` on the main parser's sub-commands."""
    p = subparsers.add_parser(
        "device-sim",
        help="serve the serial protocol on a pty with simulated actuators",
        description=build_parser().description,
    )
    add_device_sim_arguments(p)
    p.set_defaults(func=run_device_sim)


def add_device_sim_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the emulator's options to ``parser`` (for the ``scdm device-sim`` sub-command)."""
    parser.add_argument("--links", type=int, default=12, help="number of links N (3N cables)")
    parser.add_argument(
        "--watchdog", type=float, default=0.5, help="watchdog timeout in seconds (default 0.5)"
    )
    parser.add_argument(
        "--corrupt", type=float, default=0.0, help="fraction of replies with a flipped bit"
    )
    parser.add_argument("--drop", type=float, default=0.0, help="fraction of replies not sent")
    parser.add_argument(
        "--stuck", type=int, action="append", default=[], help="actuator that does not move"
    )
    parser.add_argument("--seed", type=int, default=None, help="random seed for fault injection")


def _check_options(args: argparse.Namespace) -> str | None:
    if args.links < 1 or 3 * args.links > 255:
        return f"--links must be 1..85, got {args.links}"
    if not args.watchdog > 0:
        return f"--watchdog must be positive, got {args.watchdog}"
    for name in ("corrupt", "drop"):
        value = getattr(args, name)
        if not 0 <= value < 1:
            return f"--{name} must be in [0, 1), got {value}"
    bad = [i for i in args.stuck if not 0 <= i <= 3 * args.links]
    if bad:
        return f"--stuck {bad}: actuators are 0 .. {3 * args.links}"
    return None


def run_device_sim(args: argparse.Namespace) -> int:
    """Serve in the foreground until SIGINT or SIGTERM; exit status 0 (2 for bad options)."""
    problem = _check_options(args)
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    emulator = DeviceEmulator(
        n_links=args.links,
        watchdog_timeout=args.watchdog,
        corrupt_fraction=args.corrupt,
        drop_fraction=args.drop,
        stuck=args.stuck,
        seed=args.seed,
    )
    previous = {
        sig: signal.signal(sig, lambda *_: emulator.request_stop())
        for sig in (signal.SIGINT, signal.SIGTERM)
    }
    print(emulator.port, flush=True)
    try:
        emulator.serve()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        emulator.stop()
        stats = emulator.stats
        print(
            f"served {stats.frames} frames, {stats.targets} targets, "
            f"{stats.bad_frames} bad, {stats.watchdog_trips} watchdog trips",
            file=sys.stderr,
        )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``scdm device-sim`` entry point."""
    return run_device_sim(build_parser().parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
