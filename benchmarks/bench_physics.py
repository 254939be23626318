"""The physical robot's figures: tip error, sag, slack cables and speed on every bundled plan.

Run: ``python -m benchmarks.bench_physics``. Every bundled scene's whole R-SCP plan goes
through ``scdm.physics.simulate_plan`` with gravity, once with inextensible and once with
elastic cables (the defaults of ``PhysicsParams``); then a 12-link and a 100-link robot hold
a bent pose under gravity for the real-time factor (simulated seconds per CPU second).
"""

from __future__ import annotations

import math
import time

import numpy as np

from scdm import Scene
from scdm.hardware import plan_for_controller
from scdm.physics import PhysicsParams, RobotSimulation, build_model, simulate_plan
from scdm.rotations import frame_from_direction
from scdm.scene import DrumBase, Robot, bundled_scene_names
from scdm.scene.bundled import bundled_scene_path


def plan_rows() -> None:
    print("scene                  cables        tip max  sag max  slack  contacts  x real time")
    for name in bundled_scene_names():
        scene = Scene.load(bundled_scene_path(name))
        trajectory = plan_for_controller(scene, start=None, stop=None)
        for mode in ("inextensible", "elastic"):
            robot = build_model(scene, PhysicsParams(cables=mode))
            report = simulate_plan(robot, trajectory, sample_every=5)
            fault = f"  fault: {report.fault}" if report.fault else ""
            print(
                f"{name:22s} {mode:12s} {report.tip_error.max():7.2f}  {report.sag.max():7.2f}"
                f"  {int(report.slack.sum(axis=1).max()):5d}  {len(report.contacts):8d}"
                f"  {report.real_time_factor:11.1f}{fault}"
            )


def drum_robot(n_links: int) -> Scene:
    """A drum robot of the demo's links (200 mm, 40 mm), ``n_links`` long."""
    axis = np.array([0.0, 1.0, 0.0])
    radius = max(420.0, n_links * 200.0 / (2 * math.pi) * 1.1)  # the body fits on the drum
    base = DrumBase(center=np.array([0.0, 0.0, radius + 100.0]), radius=radius, axis=axis)
    exit_point = base.center + radius * frame_from_direction(axis, np.array([1.0, 0, 0]))[:, 1]
    robot = Robot(n_links=n_links, link_length=200.0, link_diameter=40.0, base=base)
    path = exit_point + np.arange(3)[:, None] * np.array([200.0, 0.0, 0.0])
    return Scene(robot=robot, path=path, name=f"drum{n_links}")


def held_pose_speed(n_links: int, seconds: float) -> float:
    """Simulated seconds per CPU second of a bent robot holding its pose under gravity."""
    scene = drum_robot(n_links)
    sim = RobotSimulation(build_model(scene, PhysicsParams()))
    angles = np.random.default_rng(1).uniform(-0.2, 0.2, (n_links, 2))
    sim.set_pose(angles)
    started = time.process_time()
    sim.step(seconds)
    return seconds / (time.process_time() - started)


def main() -> None:
    plan_rows()
    for n, seconds in ((12, 10.0), (100, 0.5)):
        print(f"{n:3d} links holding a pose: {held_pose_speed(n, seconds):6.2f} x real time")


if __name__ == "__main__":
    main()
