"""Every run recorded: an MCAP file reads back to what the run did, and ``scdm simulate``'s
verdicts and errors."""

from __future__ import annotations

import io
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from scdm import Scene
from scdm.cli import main
from scdm.cli.main import build_parser as main_parser
from scdm.cli.teleop import cmd_teleop
from scdm.errors import InputError
from scdm.hardware import SimController, SteppedClock, plan_for_controller
from scdm.hardware.recording import RunRecorder, read_recording
from scdm.hardware.trajectory import trajectory_targets
from scdm.physics import PhysicsController, PhysicsParams, build_model, simulate_plan
from scdm.scene.bundled import bundled_scene_path
from tests._helpers import play_to_end, run_until, wait_for

FIRST_REACH = bundled_scene_path("first_reach")


def test_a_physics_run_reads_back_to_its_targets_and_ground_truth(tmp_path: pathlib.Path) -> None:
    scene = Scene.load(FIRST_REACH)
    trajectory = plan_for_controller(scene, start=None, stop=300.0)
    path = tmp_path / "run.mcap"
    recorder = RunRecorder(path, metadata={"scene": scene.name, "controller": "mujoco"})
    with PhysicsController(scene=scene) as controller:
        play_to_end(controller, trajectory, recorder=recorder)
        truth = controller.ground_truth()
        recorder.close()
    assert truth is not None
    run = read_recording(path)
    assert run.metadata == {"scene": "first_reach", "controller": "mujoco"}
    played = [m for _, m in run.messages["/scdm/target"] if m["index"] >= 0]  # no approach
    sent = np.array([m["positions"] for m in played])
    np.testing.assert_array_equal(sent, trajectory_targets(trajectory).positions)  # bit for bit
    plan = run.messages["/scdm/plan"][0][1]
    np.testing.assert_array_equal(plan["joints"], trajectory.joints)
    measured = run.messages["/scdm/measured"]
    physical = run.messages["/scdm/ground_truth"]
    assert len(physical) == len(measured) == trajectory.n_samples
    assert [m["index"] for _, m in physical] == [m["index"] for _, m in measured]
    np.testing.assert_array_equal(physical[-1][1]["joints"], truth[0].joints)
    assert np.all(np.diff(run.times("/scdm/target")) > 0)  # the controller's clock


def test_a_simulation_reads_back_to_its_report(tmp_path: pathlib.Path) -> None:
    scene = Scene.load(FIRST_REACH)
    trajectory = plan_for_controller(scene, start=None, stop=200.0)
    path = tmp_path / "sim.mcap"
    recorder = RunRecorder(path, metadata={})
    report = simulate_plan(build_model(scene, PhysicsParams()), trajectory, recorder=recorder)
    recorder.close()
    run = read_recording(path)
    np.testing.assert_array_equal(run.field("/scdm/ground_truth", "joints"), report.joints)
    np.testing.assert_array_equal(run.field("/scdm/ground_truth", "tensions"), report.tensions)
    np.testing.assert_allclose(run.times("/scdm/ground_truth"), report.t, rtol=0, atol=1e-9)  # ns


def test_the_telemetry_is_the_controllers_own(tmp_path: pathlib.Path) -> None:
    """Written when the recording closes, in batches: the body the encoders imply at every
    measurement, as the controller's telemetry gives it."""
    scene = Scene.load(FIRST_REACH)
    trajectory = plan_for_controller(scene, start=None, stop=300.0)
    path = tmp_path / "run.mcap"
    recorder = RunRecorder(path, metadata={})
    with SimController(slack=0.5, noise=0.01, seed=3) as controller:  # lagging, noisy drives
        play_to_end(controller, trajectory, recorder=recorder)
        history = controller.telemetry_history()
        recorder.close()
    run = read_recording(path)
    telemetry = [m for _, m in run.messages["/scdm/telemetry"]]
    assert len(telemetry) == len(run.messages["/scdm/measured"]) == len(history)
    np.testing.assert_allclose(
        [m["joints"] for m in telemetry], [t.joints for t in history], rtol=0, atol=1e-9
    )
    assert max(m["tracking_error"] for m in telemetry) > 0.1  # the drives' slack shows


def test_a_kinematic_send_is_recorded_too(tmp_path: pathlib.Path, capsys) -> None:
    path = tmp_path / "send.mcap"
    code = main(["send", str(FIRST_REACH), "--to", "200", "--record", str(path), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0, report
    run = read_recording(path)
    assert len(run.messages["/scdm/target"]) == report["targets"]["acked"]
    assert "/scdm/ground_truth" not in run.messages  # no physics, no ground truth
    assert run.metadata["controller"] == "sim" and run.metadata["command"] == "send"


def test_an_unwritable_record_file_is_refused_before_anything_moves(
    tmp_path: pathlib.Path, capsys
) -> None:
    for target in (tmp_path / "missing" / "run.mcap", tmp_path):  # no folder; a folder
        code = main(["send", str(FIRST_REACH), "--to", "200", "--record", str(target), "--json"])
        out = json.loads(capsys.readouterr().out)
        assert code == 2 and "--record" in out["errors"][0]
        assert "targets" not in out  # refused before a controller was connected
    with pytest.raises(InputError, match="not a readable scdm recording"):
        read_recording(FIRST_REACH)  # a JSON file is not a recording


def test_a_recording_closed_mid_run_keeps_what_came_before(tmp_path: pathlib.Path) -> None:
    scene = Scene.load(FIRST_REACH)
    trajectory = plan_for_controller(scene, start=None, stop=300.0)
    recorder = RunRecorder(tmp_path / "r.mcap", metadata={})
    clock = SteppedClock()
    with SimController(clock=clock) as controller:
        controller.record_to(recorder)
        controller.connect()
        controller.load(trajectory)
        controller.start()
        assert wait_for(lambda: clock.waiting() > 0, 20.0)
        clock.advance(1.0)
        recorder.close()  # the caller closed it mid-run: the run goes on regardless
        sent = controller.status().next_index
        assert run_until(clock, lambda: controller.status().state == "finished", limit=60.0)
    run = read_recording(tmp_path / "r.mcap")
    indices = [m["index"] for _, m in run.messages["/scdm/target"] if m["index"] >= 0]
    assert indices == list(range(len(indices))) and 0 < len(indices) <= sent
    assert sent < trajectory.n_samples  # it was closed while targets were still to come


def test_a_recording_cut_short_reads_up_to_its_last_whole_chunk(tmp_path: pathlib.Path) -> None:
    scene = Scene.load(FIRST_REACH)
    trajectory = plan_for_controller(scene, start=None, stop=600.0)
    path = tmp_path / "whole.mcap"
    recorder = RunRecorder(path, metadata={"scene": "first_reach"})
    simulate_plan(build_model(scene, PhysicsParams()), trajectory, recorder=recorder)
    recorder.close()
    whole = read_recording(path)
    data = path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) * 2 // 3])  # a killed run
    cut = read_recording(tmp_path / "cut.mcap")
    kept = cut.messages["/scdm/ground_truth"]
    assert 0 < len(kept) < len(whole.messages["/scdm/ground_truth"])
    assert kept == whole.messages["/scdm/ground_truth"][: len(kept)]
    assert cut.metadata == {"scene": "first_reach"}


def test_simulate_keeps_budgets_and_says_why_not(capsys) -> None:
    feeder = bundled_scene_path("feeder_cavity")
    code = main(["simulate", str(feeder), "--to", "600", "--region-margin", "1", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0, out["reasons"]
    assert out["ok"] and out["fault"] is None and not out["contacts"]
    code = main(["simulate", str(FIRST_REACH), "--to", "300", "--max-tip-error", "0", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and any("tip error" in r for r in out["reasons"])


def test_simulate_reports_contacts_with_their_obstacle(capsys) -> None:
    demo = bundled_scene_path("ccdhrm_demo")
    code = main(["simulate", str(demo), "--to", "1500", "--every", "5", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1
    assert out["contacts"] and out["contacts"][0]["obstacle"].startswith("obstacle[")
    assert any("met obstacle[" in r for r in out["reasons"])


@pytest.mark.parametrize(
    ("flags", "field"),
    [
        (["--max-sag", "-1"], "--max-sag"),
        (["--every", "0"], "--every"),
        (["--region-margin", "nan"], "--region-margin"),
    ],
)
def test_simulate_refuses_bad_options(flags: list[str], field: str, capsys) -> None:
    assert main(["simulate", str(FIRST_REACH), *flags]) == 2
    assert field in capsys.readouterr().err


def test_teleop_on_the_physics_controller_is_recorded(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "teleop.mcap"
    lines = io.StringIO("target 120\n")
    args = main_parser().parse_args(
        ["teleop", str(FIRST_REACH), "--controller", "mujoco", "--fast", "--record", str(path)]
    )
    assert cmd_teleop(args, stdin=lines) == 0
    run = read_recording(path)
    truth = run.messages["/scdm/ground_truth"]
    assert truth and run.metadata["controller"] == "mujoco"
    assert [m for _, m in run.messages["/scdm/command"]] == [
        {"command": "target 120", "source": "line 1"}
    ]
    head = np.array(truth[-1][1]["joints"])[-1]
    planned = np.array(truth[-1][1]["planned_joints"])[-1]
    assert np.linalg.norm(head - planned) < 2.0  # the body follows, sagging a little


def test_without_mujoco_the_physics_commands_say_how_to_install_it() -> None:
    """A plain install has no MuJoCo: the commands that need it say so, exit 2, no traceback."""
    script = (
        "import sys; sys.modules['mujoco'] = None\n"  # as if it were not installed
        "from scdm.cli import main\n"
        f"codes = [main(['simulate', {str(FIRST_REACH)!r}]),\n"
        f"         main(['send', {str(FIRST_REACH)!r}, '--controller', 'mujoco', '--to', '50'])]\n"
        "print(codes)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert done.stdout.strip() == "[2, 2]", done.stderr
    assert done.stderr.count("pip install 'scdm[physics]'") == 2
    assert "scdm simulate: needs MuJoCo" in done.stderr and "Traceback" not in done.stderr
