"""The app's physics controller (a real viser server, no browser): a Send runs the scene's body
in MuJoCo, and the robot drawn beside the plan is the physical one, not the encoders' echo."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest

from scdm import Scene
from scdm.hardware import Recording, SteppedClock, plan_for_controller, read_recording
from scdm.physics import MM, PhysicsController
from scdm.scene import Sphere, app_scene_path
from scdm_app import App
from scdm_app.panels.device import contact_points, ground_truth_of
from scdm_app.panels.recordings import replay_of
from tests._helpers import pace_until, play_to_end, serve, wait_for


class Click:
    client = None
    client_id = None


def send_on_physics(app: App, clock: SteppedClock, head: float) -> PhysicsController:
    """Connect the app's physics controller on ``clock`` and Send to ``head``, to the end."""
    device = app.device
    device.simulated_clock = clock
    device.mode.value = "physics"
    device._toggle_connect(None)
    controller = device.robot.controller
    assert isinstance(controller, PhysicsController)
    device.range.value = "to the Send target"
    device.send_target.value = head
    device._send(Click())
    assert pace_until(clock, lambda: controller.status().state == "finished", timeout=60)
    return controller


def test_a_send_on_the_physics_controller_draws_the_physical_body() -> None:
    with serve(Scene.load(app_scene_path()), origin_checked=False) as app:
        device = app.device
        controller = send_on_physics(app, SteppedClock(), 400.0)
        assert wait_for(lambda: "physics: body error" in device.info.content, 10)
        body = controller.actual_shape()
        assert body is not None
        node = app.view.nodes["actual"]
        drawn = np.asarray(node.batched_positions)
        expected = (body[:-1] + body[1:]) / 2 * MM
        assert wait_for(lambda: np.allclose(np.asarray(node.batched_positions), expected), 10)
        assert drawn.shape == expected.shape
        # Under gravity the body hangs a little below the plan; the encoders cannot see it.
        truth, planned = controller.ground_truth()
        error = np.linalg.norm(truth.joints - planned, axis=1).max()
        assert 0.0 < error < 5.0
        plots = device.physics_plots  # the live plots end at this reading, once polled
        assert wait_for(lambda: plots.folder.visible and len(plots.body.data[0]) > 0, 10)
        assert wait_for(lambda: plots.body.data[1][-1] == pytest.approx(error), 10)
        assert plots.tension.data[1][-1] == pytest.approx(truth.tensions.max())
        device.disconnect()
        assert not plots.folder.visible


def test_recorded_runs_replay_in_the_app(tmp_path: pathlib.Path) -> None:
    """The Record switch writes the connection's run; Replay draws its recorded body over
    time; a name that is not of the folder's listing is never opened."""
    with serve(Scene.load(app_scene_path()), origin_checked=False, record_dir=tmp_path) as app:
        device, recordings = app.device, app.recordings
        recordings.record.value = True  # no robot yet: anyone may switch it
        assert recordings._wanted
        controller = send_on_physics(app, SteppedClock(), 300.0)
        truth, _ = controller.ground_truth()
        device.disconnect()  # closes the recording
        names = recordings.recordings()
        assert len(names) == 1 and names[0].endswith("-physics.mcap")
        run = read_recording(tmp_path / names[0])
        assert len(run.messages["/scdm/ground_truth"]) > 100
        recordings.list_recordings()
        assert names[0] in recordings.files.options
        recordings.files.value = names[0]
        assert wait_for(lambda: recordings.time.visible, 10)
        assert recordings.error_plot.visible and recordings.tension_plot.visible
        t, error, sag = (np.asarray(a) for a in recordings.error_plot.data)
        assert len(t) == len(run.messages["/scdm/ground_truth"]) and error.max() > 0
        assert sag.max() > 0  # under gravity the body hangs below its plan
        recordings.time.value = recordings.time.max  # scrub to the end
        node = app.view.nodes["replay"]
        expected = (truth.joints[:-1] + truth.joints[1:]) / 2 * MM
        assert wait_for(lambda: np.allclose(np.asarray(node.batched_positions), expected), 10)
        recordings.time.value = recordings.time.min  # and back to the start
        first = np.array(run.messages["/scdm/ground_truth"][0][1]["joints"])
        start = (first[:-1] + first[1:]) / 2 * MM
        assert wait_for(lambda: np.allclose(np.asarray(node.batched_positions), start), 10)
        (tmp_path.parent / "outside.mcap").write_bytes(b"")
        recordings.replay("../outside.mcap")
        assert "Not a recording of this folder" in recordings.replay_info.content
        assert not recordings.time.visible


def test_a_watcher_cannot_switch_recording_off() -> None:
    with serve(Scene.load(app_scene_path()), origin_checked=False) as app:
        app.recordings._wanted = True
        app.recordings.record.value = True
        app.device.mode.value = "simulated"
        app.device._toggle_connect(Watcher(7))  # browser 7 connected it and holds it
        handle = app.recordings.record
        handle._impl.value = False  # browser 8 unticks it: viser stored it, then calls back
        for callback in list(handle._impl.update_cb):
            callback(Watcher(8))
        assert handle.value is True and app.recordings._wanted


class Watcher:
    def __init__(self, client_id: int) -> None:
        self.client_id = client_id
        self.client = None


def test_contacts_of_the_physical_body_are_marked() -> None:
    """A ball placed 5 mm into the body's last pose: played on the physics controller, the
    body presses on it, and the app marks the contacts where the physics has them."""
    scene = Scene.load(app_scene_path())
    trajectory = plan_for_controller(scene, start=None, stop=400.0)
    head = trajectory.joints[-1, -1]
    radius = scene.robot.link_diameter / 2
    ball = Sphere(center=head + np.array([0.0, 0.0, 50.0 + radius - 5.0]), radius=50.0, name="ball")
    touching = dataclasses.replace(scene, obstacles=(*scene.obstacles, ball))
    with PhysicsController(scene=touching) as controller:
        play_to_end(controller, trajectory)
        truth, _ = controller.ground_truth()
    points = contact_points(truth)
    assert len(points) == len(truth.contacts) > 0
    assert {c.obstacle for c in truth.contacts} == {"ball"}
    with serve(touching, origin_checked=False) as app:
        app.show_contacts(points)
        node = app.view.nodes["contacts"]
        np.testing.assert_allclose(np.asarray(node.batched_positions), points * MM, rtol=1e-6)
        app.show_contacts(None)
        assert not node.visible
    assert ground_truth_of(None) is None  # no physics controller: no contacts to mark


def test_a_replay_takes_each_target_from_the_plan_loaded_before_it() -> None:
    """A connection records every Send: each target is a sample of the plan loaded last
    before it; approach targets (index -1) and streamed targets (their own joints) too."""
    first, second = np.zeros((3, 2, 3)), np.ones((3, 2, 3))
    second[:, 1] = 2.0
    streamed = np.full((2, 3), 7.0)
    run = Recording(
        metadata={},
        messages={
            "/scdm/plan": [(0.0, {"joints": first.tolist()}), (1.0, {"joints": second.tolist()})],
            "/scdm/target": [
                (0.02, {"index": 2, "positions": []}),
                (1.00, {"index": -1, "positions": []}),  # the approach to the second run
                (1.02, {"index": 1, "positions": []}),
                (2.00, {"index": 5, "positions": [], "joints": streamed.tolist()}),
            ],
        },
    )
    replay = replay_of(run)
    assert replay is not None and not replay.physical
    np.testing.assert_array_equal(replay.t, [0.02, 1.02, 2.00])
    np.testing.assert_array_equal(replay.joints, [first[2], second[1], streamed])
    np.testing.assert_array_equal(replay.at(1.5), second[1])  # the last body at or before
    assert replay_of(Recording(metadata={}, messages={})) is None
