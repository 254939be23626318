"""Play first_reach's plan through the physics, record it, and read the recording back.

Plans the first 1.2 m of the bundled scene ``first_reach`` with R-SCP and plays
its cable lengths and drum angle through the MuJoCo robot
(``scdm.physics.simulate_plan``), once with inextensible and once with elastic
cables, printing the head's worst error against the plan, the sag, the slack
cables and the speed. The inextensible run is recorded to an MCAP file (which
Foxglove opens) and read back. Needs the physics extra
(``pip install -e '.[physics]'``); run it with
``python examples/04_physics_and_recording.py`` (a few seconds). ``scdm simulate``
does the same from the command line.
"""

from __future__ import annotations

import pathlib
import tempfile

from scdm import Scene
from scdm.hardware import RunRecorder, plan_for_controller, read_recording
from scdm.physics import PhysicsParams, build_model, simulate_plan
from scdm.scene.bundled import bundled_scene_path


def main() -> None:
    scene = Scene.load(bundled_scene_path("first_reach"))
    trajectory = plan_for_controller(scene, start=None, stop=1200.0)
    path = pathlib.Path(tempfile.mkdtemp()) / "first_reach.mcap"
    for cables in ("inextensible", "elastic"):
        robot = build_model(scene, PhysicsParams(cables=cables))
        recorder = (
            RunRecorder(path, metadata={"scene": scene.name}) if cables == "inextensible" else None
        )
        report = simulate_plan(robot, trajectory, sample_every=5, recorder=recorder)
        if recorder is not None:
            recorder.close()
        print(
            f"{cables:12s} head error up to {report.tip_error.max():6.2f} mm, sag "
            f"{report.sag.max():6.2f} mm, up to {int(report.slack.sum(axis=1).max())} slack "
            f"cables, {report.real_time_factor:.1f} x real time"
        )
    run = read_recording(path)
    counts = ", ".join(f"{topic} {len(items)}" for topic, items in run.messages.items())
    print(f"recorded to {path}: {counts}")


if __name__ == "__main__":
    main()
