"""SCP solver speed: per-head-length cost one at a time and in batches, and window builds."""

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


def rows() -> list[tuple[str, float, str]]:
    out = []
    scene = Scene.load(demo_scene_path())
    scp = SlidingControlPoints.from_scene(scene)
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
