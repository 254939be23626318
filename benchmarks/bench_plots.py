"""Web app plots: what the time cursor costs a head move (server time and bytes on the wire).

On the long feeder scene of :mod:`benchmarks.bench_app` (100 links, 500
control points), once the whole-path motion is plotted, the head is moved
to spread positions as the head slider moves it, and for each move:

- the server time of :meth:`Plots.show_cursor` (it runs on the worker's
  frame, inside its ``server.atomic()``);
- the frame time from the request to the scene updates sent, with the
  cursor drawn and with it switched off (the difference is what the cursor
  adds to the drag path);
- the bytes the cursor's messages take on the wire (msgpack, as viser sends
  them, before compression), against the bytes of resending the plot data.
"""

from __future__ import annotations

import time
from typing import Any

import msgspec
import numpy as np

from benchmarks.bench_app import long_scene

MOVES = 240


def _message_bytes(messages: list[Any]) -> int:
    buffers: list[memoryview] = []
    dicts = [m.as_serializable_dict(buffers) for m in messages]
    return len(msgspec.msgpack.encode(dicts)) + sum(b.nbytes for b in buffers)


def cursor_costs(*, moves: int = MOVES) -> dict[str, float]:
    """Medians and 95th percentiles (ms, bytes) over ``moves`` head moves."""
    import viser

    from scdm_app._app import App

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = App(server, long_scene())
    sent: list[Any] = []
    interface = server._websock_server
    queue = interface.queue_message

    def capture(message: Any) -> None:
        sent.append(message)
        queue(message)

    try:
        assert app.wait_idle(600.0), "the long scene's motion was not planned"
        plots = app.panels.plots
        assert plots.motion is not None
        length = app.path_length()
        heads = np.linspace(0.05, 0.95, moves) * length
        show = plots.show_cursor
        cursor_ms: list[float] = []

        def timed(head: float) -> None:
            t0 = time.perf_counter()
            show(head)
            cursor_ms.append((time.perf_counter() - t0) * 1e3)

        # Moves with the cursor on and off alternate, so that the load of the machine
        # weighs on both alike.
        frame_ms: dict[bool, list[float]] = {True: [], False: []}
        for i, head in enumerate(heads):
            cursor = i % 2 == 0
            plots.show_cursor = timed if cursor else (lambda head: None)  # type: ignore[method-assign]
            app.frame_ms.clear()
            app.set_head(float(head))
            app.wait_frame(30.0)
            frame_ms[cursor].extend(app.frame_ms)
        with_cursor, without = np.array(frame_ms[True]), np.array(frame_ms[False])
        plots.show_cursor = show  # type: ignore[method-assign]
        interface.queue_message = capture  # type: ignore[method-assign]
        per_move: list[int] = []
        for head in heads[: moves // 4]:
            sent.clear()
            show(float(head) + 1.0)
            per_move.append(_message_bytes(sent))
        sent.clear()
        motion = plots.motion
        plots.show_motion(motion, app.scene, app.head)
        data_bytes = _message_bytes([m for m in sent if "data" in getattr(m, "updates", {})])
        interface.queue_message = queue  # type: ignore[method-assign]
        return {
            "cursor_ms_median": float(np.median(cursor_ms)),
            "cursor_ms_p95": float(np.percentile(cursor_ms, 95)),
            "frame_ms_median": float(np.median(with_cursor)),
            "frame_ms_median_off": float(np.median(without)),
            "cursor_bytes": float(np.median(per_move)),
            "data_bytes": float(data_bytes),
            "plot_samples": float(len(plots.speed_plot.data[0])),
        }
    finally:
        app.close()
        server.stop()


def main() -> None:
    c = cursor_costs()
    print("## Web app plots: the time cursor on a head move (feeder, 100 links, 500 points)")
    print("| measure | value |")
    print("| --- | --- |")
    print(
        f"| cursor update, server (median / p95) | {c['cursor_ms_median']:.2f} / "
        f"{c['cursor_ms_p95']:.2f} ms |"
    )
    print(
        f"| head move to scene sent, cursor on / off (median) | {c['frame_ms_median']:.1f} / "
        f"{c['frame_ms_median_off']:.1f} ms |"
    )
    print(f"| bytes per cursor update (3 charts and the time slider) | {c['cursor_bytes']:.0f} |")
    print(
        f"| bytes to resend the plot data ({c['plot_samples']:.0f} samples) | "
        f"{c['data_bytes']:.0f} |"
    )


if __name__ == "__main__":
    main()
