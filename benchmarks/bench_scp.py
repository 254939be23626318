"""SCP solver speed: per-head-length cost one at a time and in batches, and window builds.

Also the figures of issue 19: ``follow(float)`` one head length at a time
(median and p99 of single calls), batch ``follow`` per length, and ``solve()``
against ``follow()`` for the same 5,000 demo lengths (with and without
describing the violations, which ``solve()`` does on first use). Wall times;
the CPU time of the ratio is printed as well, being less disturbed by other
work on a shared machine.
"""

from __future__ import annotations

import time

import numpy as np

from scdm import Scene, SlidingControlPoints, demo_scene_path


def best_time(fn, repeat: int = 5) -> float:
    """Best wall time of ``fn()`` over ``repeat`` runs (seconds)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def wandering_feeder(
    n_links: int,
    n_points: int,
    *,
    link: float,
    max_turn_deg: float,
    height: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """A straight feeder along X at ``height`` and a path turning <= ``max_turn_deg`` per point.

    Returns the feeder's N + 1 points (ending at x = 0) and the path; control
    lines are 0.6..1 link long.
    """
    base = np.column_stack(
        [np.arange(-n_links, 1) * link, np.zeros(n_links + 1), np.full(n_links + 1, height)]
    )
    d = np.array([1.0, 0.0, 0.0])
    pts = [base[-1]]
    for _ in range(n_points - 1):
        v = rng.normal(size=3)
        v -= v @ d * d
        v /= np.linalg.norm(v)
        a = rng.uniform(0, np.radians(max_turn_deg))
        d = np.cos(a) * d + np.sin(a) * v
        pts.append(pts[-1] + d * link * rng.uniform(0.6, 1.0))
    return base, np.array(pts)


def long_feeder_problem(n_links: int = 100, n_points: int = 1000, seed: int = 0):
    """A straight feeder with ``n_links`` links and a wandering path of ``n_points`` points."""
    link = 100.0
    base, path = wandering_feeder(
        n_links,
        n_points,
        link=link,
        max_turn_deg=12.0,
        height=0.0,
        rng=np.random.default_rng(seed),
    )
    return base, path, link


def call_times(fn, count: int, *, timer=time.perf_counter) -> np.ndarray:
    """Seconds of each of ``count`` calls of ``fn()``."""
    out = np.empty(count)
    for i in range(count):
        t0 = timer()
        fn()
        out[i] = timer() - t0
    return out


def single_rows(scp: SlidingControlPoints, heads: np.ndarray) -> list[tuple[str, float, str]]:
    """follow(float) per call: median and p99 over calls at the lengths ``heads``."""
    out = []
    for raw in (False, True):
        label = "demo: follow(float)" + (" raw" if raw else "")
        times = np.concatenate(
            [call_times(lambda h=h, raw=raw: scp.follow(h, raw=raw), 20) for h in heads.tolist()]
        )
        out.append((f"{label}, median of {len(times):,} calls", np.median(times) * 1e6, "us"))
        out.append((f"{label}, p99", np.percentile(times, 99) * 1e6, "us"))
        t = np.median(call_times(lambda raw=raw: scp.follow(250.0, raw=raw), 20_000))
        out.append((f"{label} at L_H = 250, median", t * 1e6, "us"))
    return out


def solve_rows(scp: SlidingControlPoints, heads: np.ndarray) -> list[tuple[str, float, str]]:
    """solve() against follow() for the same lengths (medians of interleaved runs)."""
    runs = {
        "follow": lambda: scp.follow(heads),
        "solve": lambda: scp.solve(heads),
        "solve + violations": lambda: scp.solve(heads).violations,
    }
    wall: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(15):
        for name, fn in runs.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[name].append(time.perf_counter() - w0)
            cpu[name].append(time.process_time() - c0)
    out = []
    count = f"{len(heads):,} demo lengths"
    base_wall, base_cpu = np.median(wall["follow"]), np.median(cpu["follow"])
    for name in runs:
        out.append((f"{name}() of {count}", np.median(wall[name]) * 1e3, "ms"))
    n_viol = len(scp.solve(heads).violations)
    for name in ("solve", "solve + violations"):
        out.append(
            (
                f"{name} / follow ({n_viol:,} violations), wall",
                np.median(wall[name]) / base_wall,
                "x",
            )
        )
        out.append((f"{name} / follow, CPU", np.median(cpu[name]) / base_cpu, "x"))
    return out


def rows() -> list[tuple[str, float, str]]:
    out = []
    scene = Scene.load(demo_scene_path())
    scp = SlidingControlPoints.from_scene(scene)
    scp.follow(250.0)
    scp.follow(250.0, raw=True)
    out += single_rows(scp, np.random.default_rng(2).uniform(0, scp.path_length, 500))
    out += solve_rows(scp, np.random.default_rng(1).uniform(0, scp.path_length, 5000))
    rng = np.random.default_rng(1)
    heads = rng.uniform(0, scp.path_length, 10_000)
    for raw in (False, True):
        label = "demo (12 links, drum)" + (" raw" if raw else "")
        scp.follow(heads[:10], raw=raw)
        one = heads[:2000]
        t = best_time(lambda one=one, raw=raw: [scp.follow(float(h), raw=raw) for h in one], 3)
        out.append((f"{label}: one head length at a time", t / len(one) * 1e6, "us/length"))
        t = best_time(lambda raw=raw: scp.follow(heads, raw=raw))
        out.append((f"{label}: batch of 10,000", t / len(heads) * 1e6, "us/length"))
        t = best_time(lambda raw=raw: SlidingControlPoints.from_scene(scene).windows(raw=raw), 20)
        out.append((f"{label}: windows ({scp.n_windows} units)", t * 1e3, "ms"))
    for n_links, n_points in ((12, 1000), (100, 1000), (100, 500), (50, 1000)):
        base, path, link = long_feeder_problem(n_links, n_points)
        t = best_time(lambda b=base, p=path, k=link: SlidingControlPoints(b, p, k).windows(), 3)
        out.append((f"{n_links} links, {n_points} control points: windows", t * 1e3, "ms"))
        if (n_links, n_points) == (100, 1000):
            big = SlidingControlPoints(base, path, link)
            hb = rng.uniform(0, big.path_length, 10_000)
            big.follow(hb[:10])
            t = best_time(lambda big=big, hb=hb: big.follow(hb))
            out.append(
                (f"{n_links} links, {n_points} points: batch of 10,000", t / 1e4 * 1e6, "us/length")
            )
            one = hb[:500]
            t = best_time(lambda big=big, one=one: [big.follow(float(h)) for h in one], 3)
            out.append(
                (
                    f"{n_links} links, {n_points} points: one at a time",
                    t / len(one) * 1e6,
                    "us/length",
                )
            )
    return out


def main() -> None:
    print("## SCP (Algorithm 2)")
    for name, value, unit in rows():
        print(f"| {name} | {value:.3g} {unit} |")


if __name__ == "__main__":
    main()
