"""What the test suite's apps cost to build and to close: a pytest plugin, and its summary.

Run the app's tests with the plugin, then summarise what it wrote::

    SCDM_APP_COSTS=/tmp/app_costs.jsonl \
        python -m pytest -p benchmarks.app_fixture_costs tests/test_app_*.py
    python -m benchmarks.app_fixture_costs /tmp/app_costs.jsonl

Every ``App`` a test builds is timed from its construction to its first idle
(what a test waits for before it starts) and through its ``close()``; every
reset of a module's shared app (``tests._helpers.SharedApp``) is timed too.
Each pytest process (xdist's workers too) appends one JSON line per app and
per reset to the file.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from typing import Any

import pytest

_LOCK = threading.Lock()


def pytest_configure(config: pytest.Config) -> None:
    """Wrap ``App`` so that each one's build and close are written down."""
    from scdm_app._app import App

    target = os.environ.get("SCDM_APP_COSTS", "app_costs.jsonl")
    build, wait_idle, close = App.__init__, App.wait_idle, App.close

    def timed_build(self: Any, *args: Any, **kwargs: Any) -> None:
        self._cost_started = time.perf_counter()
        self._cost_idle = None
        build(self, *args, **kwargs)

    def timed_wait_idle(self: Any, *args: Any, **kwargs: Any) -> bool:
        idle = wait_idle(self, *args, **kwargs)
        if idle and self._cost_idle is None:
            self._cost_idle = time.perf_counter() - self._cost_started
        return idle

    def timed_close(self: Any) -> None:
        started = time.perf_counter()
        close(self)
        row = {
            "test": os.environ.get("PYTEST_CURRENT_TEST", ""),
            "to_first_idle_s": self._cost_idle,
            "close_s": time.perf_counter() - started,
        }
        with _LOCK, open(target, "a") as out:
            out.write(json.dumps(row) + "\n")

    App.__init__, App.wait_idle, App.close = timed_build, timed_wait_idle, timed_close  # type: ignore[method-assign]
    _time_resets(target)


def _time_resets(target: str) -> None:
    """Write each shared app's reset (its time) to ``target``."""
    from tests._helpers import SharedApp

    reset = SharedApp._reset

    def timed_reset(self: Any) -> None:
        started = time.perf_counter()
        reset(self)
        row = {
            "test": os.environ.get("PYTEST_CURRENT_TEST", ""),
            "reset_s": time.perf_counter() - started,
        }
        with _LOCK, open(target, "a") as out:
            out.write(json.dumps(row) + "\n")

    SharedApp._reset = timed_reset  # type: ignore[method-assign]


def summary(rows: list[dict[str, Any]]) -> str:
    """Apps built, their time to a first idle and to close, in total and each (median).

    Then the shared apps' resets, when there were any.
    """
    resets = sorted(r["reset_s"] for r in rows if "reset_s" in r)
    rows = [r for r in rows if "close_s" in r]
    idle = sorted(r["to_first_idle_s"] for r in rows if r["to_first_idle_s"] is not None)
    close = sorted(r["close_s"] for r in rows)
    if not close:
        return "no apps were closed"
    shared = (
        f"; {len(resets)} resets of shared apps: {sum(resets):.1f} s in total "
        f"(median {resets[len(resets) // 2]:.2f} s, slowest {resets[-1]:.2f} s)"
        if resets
        else ""
    )
    return (
        f"{len(rows)} apps: to their first idle {sum(idle):.1f} s in total "
        f"({sum(idle) / max(len(idle), 1):.2f} s each, median {idle[len(idle) // 2]:.2f} s); "
        f"closing {sum(close):.1f} s in total ({sum(close) / len(close):.2f} s each, "
        f"median {close[len(close) // 2]:.2f} s, slowest {close[-1]:.2f} s)" + shared
    )


def main() -> None:
    path = sys.argv[1] if len(sys.argv) > 1 else "app_costs.jsonl"
    with open(path) as lines:
        print(summary([json.loads(line) for line in lines if line.strip()]))


if __name__ == "__main__":
    main()
