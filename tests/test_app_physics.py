"""The app's physics controller (a real viser server, no browser): a Send runs the scene's body
in MuJoCo, and the robot drawn beside the plan is the physical one, not the encoders' echo."""

from __future__ import annotations

import numpy as np

from scdm import Scene
from scdm.hardware import SteppedClock
from scdm.physics import MM, PhysicsController
from scdm.scene import app_scene_path
from tests._helpers import pace_until, serve, wait_for


class Click:
    client = None
    client_id = None


def test_a_send_on_the_physics_controller_draws_the_physical_body() -> None:
    clock = SteppedClock()
    with serve(Scene.load(app_scene_path()), origin_checked=False) as app:
        device = app.device
        device.simulated_clock = clock
        device.mode.value = "physics"
        device._toggle_connect(None)
        controller = device.robot.controller
        assert isinstance(controller, PhysicsController)
        device.range.value = "to the Send target"
        device.send_target.value = 400.0
        device._send(Click())
        assert pace_until(clock, lambda: controller.status().state == "finished", timeout=60)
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
        assert 0.0 < np.linalg.norm(truth.joints - planned, axis=1).max() < 5.0
