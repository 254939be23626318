"""Run every benchmark and print Markdown rows: ``python -m benchmarks.run``."""

from __future__ import annotations

import importlib
import platform

MODULES = [
    "benchmarks.bench_scp",
    "benchmarks.bench_safety",
    "benchmarks.bench_rscp",
    "benchmarks.bench_app",
    "benchmarks.bench_plots",
    "benchmarks.bench_serial",
    "benchmarks.bench_wire",
    "benchmarks.bench_estop",
    "benchmarks.bench_online",
    "benchmarks.bench_live",
    "benchmarks.bench_period",
    "benchmarks.bench_cables",
]


def main() -> None:
    print(
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}"
    )
    for name in MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.main()
        print()


if __name__ == "__main__":
    main()
