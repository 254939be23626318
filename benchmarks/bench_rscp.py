"""R-SCP speed on the demo: plan time of both modes, and the limits checked on its samples.

Motion time against the toppra reference is Table I's comparison, on all 21
scenes: ``python -m benchmarks.reproduction.table1``.
"""

from __future__ import annotations

from benchmarks.bench_scp import best_time
from scdm import Scene, SlidingControlPoints, demo_scene_path
from scdm.motion import rscp
from scdm.motion.sequences import HeadSequence, uncoil_sequence
from scdm.motion.trajectory import MotionLimits, finite_differences


def _uncoil(scene: Scene) -> tuple[SlidingControlPoints, HeadSequence, MotionLimits]:
    solver = SlidingControlPoints.from_scene(scene)
    lim = MotionLimits.from_scene(scene)
    request = uncoil_sequence(path_length=solver.path_length, speed=lim.v_max, period=lim.period)
    return solver, request, lim


def rows() -> list[tuple[str, float, str]]:
    out: list[tuple[str, float, str]] = []
    demo = Scene.load(demo_scene_path())
    solver, request, lim = _uncoil(demo)
    traj = rscp(solver, request, limits=lim)
    label = f"demo uncoil, {traj.n_samples} samples at T = {lim.period} s"
    t = best_time(lambda: rscp(solver, request, limits=lim), 7)
    out.append((f"R-SCP optimal, {label}", t * 1e3, "ms"))
    t = best_time(lambda: rscp(solver, request, limits=lim, method="paper"), 3)
    out.append((f"R-SCP paper, {label}", t * 1e3, "ms"))
    t = best_time(lambda: SlidingControlPoints.from_scene(demo).windows(), 5)
    out.append(("SCP windows of the demo (once per control-point set)", t * 1e3, "ms"))
    v, a = finite_differences(traj.joints, lim.period)
    out.append(("demo: max joint speed / v_max (finite differences)", v.max() / lim.v_max, ""))
    fixable = sum(1 for i in traj.issues if i.fixable)
    out.append(("demo: speed/acceleration violations left", fixable, ""))
    return out


def main() -> None:
    print("## R-SCP (Algorithms 1 and 3)")
    for name, value, unit in rows():
        text = f"{value:.3g}" if isinstance(value, float) else str(value)
        print(f"| {name} | {text}{' ' + unit if unit else ''} |")


if __name__ == "__main__":
    main()
