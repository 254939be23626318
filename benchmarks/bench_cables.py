"""Per-pose time of the cable model's inverse and of forward kinematics: the host's telemetry.

Every control period the host turns measured cable lengths into joint angles
(:func:`~scdm.model.cables.cable_lengths_to_joint_angles`) and those into joint
points (:func:`~scdm.model.kinematics.forward_kinematics`). This measures both,
per pose, at 12, 50, 100 and 200 links, with and without hole stagger, for one
pose at a time (the per-period case) and for a batch of 1000 poses (a run's
telemetry history), as median and p99 over repeats after one warm-up call.

The poses are random within the joint limit. Lengths are either exact (the
model's own) or rounded to 1 um as the wire reports them (inconsistent: each
joint's least-squares bend); "cold" has no warm start, "warm" starts from the
commanded angles, taken as the true ones plus 1 mrad of tracking error.

Run: ``python -m benchmarks.bench_cables`` from the repository root
(``--quick`` for fewer repeats). The 2 ms (12 links) and 10 ms (200 links)
per-period host budgets are what the single-pose rows must fit in.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import numpy as np

from scdm.model.cables import cable_lengths_to_joint_angles, joint_angles_to_cable_lengths
from scdm.model.kinematics import forward_kinematics
from scdm.scene.cable_geometry import CableGeometry

LINKS = (12, 50, 100, 200)
STAGGERS = (0.0, 10.0)
BATCH = 1000
TRACKING_ERROR = 1e-3
"""Commanded minus actual joint angle (rad) of the warm start."""


def _per_pose_ms(fn: Callable[[], object], *, repeat: int, poses: int) -> tuple[float, float]:
    """Median and p99 wall time of ``fn`` per pose (ms), after one warm-up call."""
    fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    times.sort()
    p99 = times[min(len(times) - 1, math.ceil(0.99 * len(times)) - 1)]
    return 1e3 * float(np.median(times)) / poses, 1e3 * p99 / poses


def _case(n: int, stagger: float, poses: int, seed: int) -> dict[str, np.ndarray]:
    geometry = CableGeometry(stagger_deg=stagger)
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-geometry.joint_limit, geometry.joint_limit, (poses, n, 2))
    exact = joint_angles_to_cable_lengths(angles, geometry=geometry)
    return {
        "angles": angles,
        "exact": exact,
        "measured": np.rint(exact * 1e3) / 1e3,
        "commanded": angles + rng.normal(0.0, TRACKING_ERROR, angles.shape),
    }


def _figures(
    geometry: CableGeometry, case: dict[str, np.ndarray]
) -> dict[str, Callable[[], object]]:
    """The timed calls of one case, by name."""

    def inverse(kind: str, initial: np.ndarray | None) -> Callable[[], object]:
        return lambda: cable_lengths_to_joint_angles(
            case[kind], geometry=geometry, max_residual=math.inf, initial=initial
        )

    return {
        "inverse cold, exact": inverse("exact", None),
        "inverse cold, 1 um": inverse("measured", None),
        "inverse warm, 1 um": inverse("measured", case["commanded"]),
        "forward kinematics": lambda: forward_kinematics(
            case["angles"], base_position=np.zeros(3), base_rotation=np.eye(3), link_length=200.0
        ),
    }


def measure(*, quick: bool = False) -> list[dict[str, object]]:
    """Every figure, as rows of (links, stagger, poses, quantity -> (median, p99) ms)."""
    rows: list[dict[str, object]] = []
    for n in LINKS:
        for stagger in STAGGERS:
            geometry = CableGeometry(stagger_deg=stagger)
            for poses in (1, BATCH):
                case = _case(n, stagger, poses, seed=n)
                if poses == 1:  # one pose as the controller passes it: no batch axis
                    case = {k: v[0] for k, v in case.items()}
                repeat = (20 if quick else 200) if poses == 1 else (1 if quick else 5)
                row: dict[str, object] = {"links": n, "stagger": stagger, "poses": poses}
                for name, fn in _figures(geometry, case).items():
                    row[name] = _per_pose_ms(fn, repeat=repeat, poses=poses)
                rows.append(row)
    return rows


def main() -> list[dict[str, object]]:
    """Print the figures as a Markdown table and return them."""
    quick = "--quick" in sys.argv[1:]
    rows = measure(quick=quick)
    names = [k for k in rows[0] if k not in ("links", "stagger", "poses")]
    print("cable model inverse and forward kinematics, ms per pose: median (p99)")
    print("| links | stagger | poses | " + " | ".join(names) + " |")
    print("|---:|---:|---:|" + "---:|" * len(names))
    for row in rows:
        cells = []
        for name in names:
            median, p99 = row[name]  # type: ignore[misc]
            cells.append(f"{median:.3f} ({p99:.3f})")
        print(
            f"| {row['links']} | {row['stagger']:g} deg | {row['poses']} | "
            + " | ".join(cells)
            + " |"
        )
    return rows


if __name__ == "__main__":
    main()
