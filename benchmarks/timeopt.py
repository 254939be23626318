"""Offline plan, online follower and an independent time-optimal bound, rest to rest.

``python -m benchmarks.timeopt`` prints, for every bundled scene
(``scdm/scene/scenes/*.json``, uncoiling the whole path) and for generated
feeder scenes with v_max^2 / a_max = 1, 10, 30 and 100 mm: the online
follower's time to a held target (:func:`scdm.motion.follow_to`), the
offline plan's (:func:`scdm.motion.plan`, method ``optimal``), the bound
(:func:`time_optimal_bound`) and the ratios offline / online and offline /
bound. Options: ``--quick`` (fewer, shorter moves), ``--slow-cables MM_S``
(give every scene cable drives this slow, acceleration ten times that),
``--scan V2_A`` (instead, moves of 150 to 393 mm every 9 mm on one feeder).

The bound is computed here, independently of the library's passes
(:mod:`scdm.motion.timescaling`): the same limits (joint points, head
speed, cables and drum when the scene's limits carry them) on a grid eight
times finer, with no planning margins (A_MARGIN, V_MARGIN), the exact
continuous-time constraints |Y'| sdot <= v and |Y' sddot + Y'' sdot^2| <= a
(a Euclidean norm for a joint point, not a polytope) collocated at the
nodes, central-difference derivatives within each smooth piece of Y(s),
and at a kink (a window boundary or a release from the drum, where Y'
jumps by Delta Y') the whole acceleration limit for the samples that
straddle it: sdot <= a T / |Delta Y'| (the library gives a kink KINK_SHARE
of it, or the speed at which it can cruise through the kink and the bend
beside it, whichever is faster).
The phase plane is integrated sequentially node by node (a backward pass
of braking curves and a forward pass), the classic numerical-integration
TOPP, not the library's closed-form running minima. Its time is not rounded
up to whole control periods. It is sounder than toppra's reference of
Table I (:func:`benchmarks.reproduction.table1.toppra_reference`) as a
yardstick for R-SCP: toppra sees J(s) through a spline, which rounds every
kink over a spacing (so its optimum moves with the spacing and R-SCP may
beat it), and gets the ball |J''| <= a as a polytope; here the kinks are
where the samples see them and the norm is exact. It is still a model
bound, not a proof: the samples' finite differences differ from
derivatives by O(T).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from scdm import Scene
from scdm.motion import FollowerModel, MotionLimits, OnlineFollower, follow_to, plan
from scdm.motion.limits import actuator_positions, breakpoints
from scdm.scp.solver import SlidingControlPoints

SCENES = pathlib.Path(__file__).resolve().parents[1] / "scdm" / "scene" / "scenes"
FINE = 8
"""The bound's grid is this many times finer than the library's (half a cycle's travel)."""
RATIOS_V2_A = (1.0, 10.0, 30.0, 100.0)
SHARES = (0.7, 0.85, 0.95, 1.0)
"""Shares of a limit the bound lets a kink take (the smallest time over them is the bound)."""


# ============================================================================ the bound


@dataclasses.dataclass(frozen=True)
class _Quantity:
    d1: np.ndarray  # (G, C, D) dY/ds at the nodes
    d2: np.ndarray  # (G, C, D) d2Y/ds2 at the nodes
    kink: np.ndarray  # (G, C) |jump of dY/ds| at kink nodes
    v: float
    a: float | None


def time_optimal_bound(
    solver: SlidingControlPoints, limits: MotionLimits, *, start: float, stop: float
) -> float:
    """The time-optimal rest-to-rest time (s) from ``start`` to ``stop`` (see the module)."""
    lo, hi = min(start, stop), max(start, stop)
    step = min(0.5 * limits.v_max * limits.period, solver.link_length / 16.0) / FINE
    kinks = breakpoints(solver, lo, hi)
    # Breakpoints closer than a micrometre share one kink (their pieces would have nodes
    # that round to the same s).
    edges = [lo]
    for k in kinks.tolist():
        if k - edges[-1] > 1e-3 and hi - k > 1e-3:
            edges.append(k)
    edges = np.array([*edges, hi])
    pieces = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        n = max(4, math.ceil((b - a) / step))
        pieces.append(np.linspace(a, b, n + 1))
    # Every piece keeps its own end nodes: a kink is two nodes at the same s (left, right).
    s = np.concatenate(pieces)
    piece = np.concatenate([np.full(p.size, i) for i, p in enumerate(pieces)])
    answer = solver.query().batch(s)
    values: list[tuple[np.ndarray, float, float | None]] = [
        (answer.joints, limits.v_max, limits.a_max),
    ]
    if limits.head_speed is not None:
        values.append((s[:, None, None], limits.head_speed, None))
    act = limits.actuators
    if act is not None:
        pos = actuator_positions(solver, answer, act)
        values.append((pos[:, :-1, None], act.max_cable_speed, act.max_cable_acceleration))
        if solver.drum is not None:
            values.append((pos[:, -1:, None], act.max_drum_speed, act.max_drum_acceleration))
    quantities = [_derivatives(y, s, piece, v, a) for y, v, a in values]
    # Merge each kink's two nodes into one (the left one carries the kink).
    keep = np.concatenate([[True], np.diff(s) > 0.0])
    left = np.flatnonzero(~keep) - 1
    out = min(_integrate(s, keep, left, quantities, limits.period, share=share) for share in SHARES)
    if not math.isfinite(out):
        raise ArithmeticError(f"no finite bound from {start} to {stop}")
    return out


def _derivatives(
    y: np.ndarray, s: np.ndarray, piece: np.ndarray, v: float, a: float | None
) -> _Quantity:
    d1 = np.empty(y.shape)
    d2 = np.empty(y.shape)
    for i in np.unique(piece):
        sel = np.flatnonzero(piece == i)
        ss, yy = s[sel], y[sel]
        d1[sel] = np.gradient(yy, ss, axis=0, edge_order=2)
        d2[sel] = np.gradient(d1[sel], ss, axis=0, edge_order=2)
    kink = np.zeros(y.shape[:2])
    same = np.flatnonzero(np.diff(s) == 0.0)
    kink[same] = np.linalg.norm(d1[same + 1] - d1[same], axis=-1)
    return _Quantity(d1, d2, kink, v, a)


def _integrate(
    s_all: np.ndarray,
    keep: np.ndarray,
    left: np.ndarray,
    quantities: list[_Quantity],
    period: float,
    *,
    share: float,
) -> float:
    """Sequential backward and forward passes over the merged nodes; the profile's time.

    A kink takes ``share`` of a limit (x <= (share a T / |Delta Y'|)^2) and the
    samples within one cycle's travel of it keep a - |Delta Y'| sdot_kink / T
    for the smooth part: their second differences see both.
    """
    idx = np.flatnonzero(keep)
    right = np.full(s_all.size, -1)
    right[left] = left + 1  # the right-hand node of every kink
    s = s_all[idx]
    g = s.size
    # Caps: speed (both sides of a kink) and kinks, with the full acceleration limit.
    cap = np.full(g, np.inf)
    for q in quantities:
        speed = np.linalg.norm(q.d1, axis=-1).max(axis=1)
        both = speed[idx]
        has = right[idx] >= 0
        both[has] = np.maximum(both[has], speed[right[idx][has]])
        with np.errstate(divide="ignore"):
            cap = np.minimum(cap, (q.v / both) ** 2)
        if q.a is not None:
            jump = q.kink[idx].max(axis=1)
            with np.errstate(divide="ignore"):
                cap = np.minimum(cap, (share * q.a * period / jump) ** 2)
    cap[[0, -1]] = 0.0
    # Per quantity and node: the acceleration the smooth part may use.
    budget = []
    kinks = np.flatnonzero(right[idx] >= 0)
    for q in quantities:
        if q.a is None:
            budget.append(None)
            continue
        b = np.full(g, float(q.a))
        for k in kinks:
            speed = math.sqrt(cap[k])
            reach = period * speed
            near = np.abs(s - s[k]) < reach
            left_over = max(q.a - float(q.kink[idx[k]].max()) * speed / period, 0.0)
            b[near] = np.minimum(b[near], left_over)
        budget.append(b)
    # The constraint at every node: the right-hand side of a kink for what follows it.
    node = np.where(right[idx] >= 0, right[idx], idx)
    m = [q.d1[node] for q in quantities]
    c = [q.d2[node] for q in quantities]

    def u_range(i: int, x: float) -> tuple[float, float]:
        lo, hi = -math.inf, math.inf
        for mi, ci, b in zip(m, c, budget, strict=True):
            if b is None:
                continue
            lo_i, hi_i = _u_interval(mi[i], ci[i], x, float(b[i]))
            lo, hi = max(lo, lo_i), min(hi, hi_i)
        return lo, hi

    ds = np.diff(s)
    back = cap.copy()
    for i in range(g - 2, -1, -1):
        # Braking into node i + 1: the deceleration allowed there, collocated at i + 1.
        lo, hi = u_range(i + 1, back[i + 1])
        if lo > hi:
            back[i + 1] = _shrink(u_range, i + 1, back[i + 1])
            lo, _ = u_range(i + 1, back[i + 1])
        back[i] = min(cap[i], back[i + 1] - 2.0 * ds[i] * min(lo, 0.0))
    x = np.zeros(g)
    for i in range(g - 1):
        lo, hi = u_range(i, x[i])
        if lo > hi:
            x[i] = _shrink(u_range, i, x[i])
            _, hi = u_range(i, x[i])
        x[i + 1] = min(back[i + 1], x[i] + 2.0 * ds[i] * max(hi, 0.0))
    v = np.sqrt(np.maximum(x, 0.0))
    both = v[:-1] + v[1:]
    return float(np.sum(np.where(both > 0.0, 2.0 * ds / np.maximum(both, 1e-300), 0.0)))


def _shrink(u_range: Callable[[int, float], tuple[float, float]], i: int, x: float) -> float:
    """The largest x' <= x at node i with a non-empty range of sddot (bisection)."""
    lo, hi = 0.0, x
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        a, b = u_range(i, mid)
        lo, hi = (mid, hi) if a <= b else (lo, mid)
    return lo


def _u_interval(m: np.ndarray, c: np.ndarray, x: float, a: float) -> tuple[float, float]:
    """[lo, hi] of u with |m u + c x| <= a for every row of m, c (C, D); empty as lo > hi."""
    aa = np.einsum("cd,cd->c", m, m)
    bb = np.einsum("cd,cd->c", m, c) * x
    cc = np.einsum("cd,cd->c", c, c) * x * x - a * a
    disc = bb * bb - aa * cc
    moving = aa > 0.0
    if np.any(disc[moving] < 0.0) or np.any(cc[~moving] > 0.0):
        return 1.0, -1.0
    root = np.sqrt(np.maximum(disc[moving], 0.0))
    lo = (-bb[moving] - root) / aa[moving]
    hi = (-bb[moving] + root) / aa[moving]
    return float(lo.max(initial=-math.inf)), float(hi.min(initial=math.inf))


# ============================================================================ the figures


@dataclasses.dataclass(frozen=True)
class Row:
    scene: str
    length: float
    online: float
    offline: float
    bound: float

    @property
    def offline_online(self) -> float:
        return self.offline / self.online

    @property
    def offline_bound(self) -> float:
        return self.offline / self.bound


def measure(name: str, scene: Scene, *, stop: float | None = None) -> Row:
    """Rest-to-rest from L_H = 0 to ``stop`` (default the path's end) by all three."""
    solver = SlidingControlPoints.from_scene(scene)
    limits = MotionLimits.from_scene(scene)
    stop = solver.path_length if stop is None else stop
    offline = plan(solver, start=0.0, stop=stop, limits=limits)
    lim = dataclasses.replace(limits, head_speed=limits.head_speed or limits.v_max)
    follower = OnlineFollower(FollowerModel(solver, lim), head_length=0.0)
    online = len(follow_to(follower, stop)) * lim.period
    bound = time_optimal_bound(solver, lim, start=0.0, stop=stop)
    return Row(name, stop, online, offline.duration, bound)


def generated_scene(v2_a: float, *, v_max: float = 300.0, seed: int = 0) -> Scene:
    """A 12-link feeder on a wandering path, with v_max and a_max = v_max^2 / ``v2_a``."""
    from benchmarks.bench_scp import wandering_feeder

    rng = np.random.default_rng(seed)
    base, path = wandering_feeder(12, 40, link=100.0, max_turn_deg=8.0, height=300.0, rng=rng)
    data = {
        "name": f"feeder v2/a={v2_a:g}",
        "robot": {
            "n_links": 12,
            "link_length": 100.0,
            "link_diameter": 40.0,
            "joint_limit_deg": 30.0,
            "base": {"type": "points", "points": base.tolist()},
        },
        "path": path.tolist(),
        "obstacles": [],
        "limits": {"v_max": v_max, "a_max": v_max * v_max / v2_a, "period": 0.02},
    }
    return Scene.from_dict(data)


def slow_cables(scene: Scene, speed: float) -> Scene:
    """``scene`` with cable drives of ``speed`` mm/s and 10 ``speed`` mm/s^2."""
    data = json.loads(scene.to_json()) if hasattr(scene, "to_json") else scene.to_dict()
    cables = dict(data["robot"].get("cables") or {})
    cables.update({"max_cable_speed": speed, "max_cable_acceleration": 10.0 * speed})
    data["robot"]["cables"] = cables
    return Scene.from_dict(data)


def rows(*, quick: bool, cables: float | None, progress: bool = False) -> list[Row]:
    """Every row of the table (see the module); ``progress``: each row to stderr as it comes."""
    out: list[Row] = []
    for path in sorted(SCENES.glob("*.json")):
        scene = Scene.load(path)
        if cables is not None:
            scene = slow_cables(scene, cables)
        stop = 300.0 if quick else None
        out.append(measure(path.stem, scene, stop=stop))
        if progress:
            print(markdown(out[-1:]).splitlines()[-1], file=sys.stderr, flush=True)
    for v2_a in RATIOS_V2_A:
        scene = generated_scene(v2_a)
        if cables is not None:
            scene = slow_cables(scene, cables)
        out.append(measure(f"feeder v^2/a={v2_a:g} mm", scene, stop=700.0 if quick else None))
        if progress:
            print(markdown(out[-1:]).splitlines()[-1], file=sys.stderr, flush=True)
    return out


def markdown(table: Sequence[Row]) -> str:
    lines = [
        "| scene | move (mm) | online (s) | offline (s) | bound (s) | offline/online "
        "| offline/bound |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in table:
        lines.append(
            f"| {r.scene} | {r.length:.0f} | {r.online:.3f} | {r.offline:.3f} | {r.bound:.3f} "
            f"| {r.offline_online:.3f} | {r.offline_bound:.3f} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter moves")
    parser.add_argument("--slow-cables", type=float, default=None, metavar="MM_S")
    parser.add_argument(
        "--scan",
        type=float,
        default=None,
        metavar="V2_A",
        help="instead: moves from 0 to 150, 159, ..., 393 mm on the feeder with this v^2/a",
    )
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    if args.scan is not None:
        scene = generated_scene(args.scan)
        stops = np.arange(150.0, 401.0, 9.0)
        table = [measure(f"feeder v^2/a={args.scan:g} mm", scene, stop=s) for s in stops]
    else:
        table = rows(quick=args.quick, cables=args.slow_cables, progress=True)
    print(markdown(table))
    print(f"\n({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
