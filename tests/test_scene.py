"""Scene files: loading, validation messages with locations, round trips."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scdm import DrumBase, PointsBase, Scene, SceneError, SlidingControlPoints
from scdm.scene import bundled_scene_path, geometry_problems
from scdm.scene.scene_file import file_degrees


def _demo_dict(demo_path) -> dict:
    return json.loads(demo_path.read_text())


def _problems(data) -> list[str]:
    with pytest.raises(SceneError) as info:
        Scene.from_dict(data)
    return [str(p) for p in info.value.problems]


def test_the_demo_scene_loads(demo_path):
    scene = Scene.load(demo_path)
    assert scene.robot.n_links == 12 and isinstance(scene.robot.base, DrumBase)
    assert scene.path.shape == (13, 3) and len(scene.obstacles) == 80
    assert scene.limits.v_max == 50.0 and scene.limits.period == 0.02


@pytest.mark.parametrize(
    "name", ["ccdhrm_demo", "feeder_cavity", "external_maintenance", "first_reach"]
)
def test_every_shipped_scene_is_followed_to_its_end(scenes_dir, name):
    scene = Scene.load(scenes_dir / f"{name}.json")
    scp = SlidingControlPoints.from_scene(scene)
    sol = scp.solve(np.linspace(0, scp.path_length, 400))
    assert sol.ok.all()
    assert not [v for v in sol.violations if v.kind == "control_angle"] or name == "ccdhrm_demo"


def test_round_trip_keeps_everything(demo_path):
    scene = Scene.load(demo_path)
    again = Scene.from_json(scene.to_json())
    assert np.array_equal(again.path, scene.path)
    assert again.robot == scene.robot
    assert len(again.obstacles) == len(scene.obstacles)
    assert again.extra == scene.extra


def test_malformed_json_says_where():
    with pytest.raises(SceneError, match="line 1 column"):
        Scene.from_json('{"robot": ')


def test_missing_and_wrong_typed_fields_are_all_reported(demo_path):
    data = _demo_dict(demo_path)
    del data["robot"]["link_length"]
    data["robot"]["n_links"] = "twelve"
    data["path"][3][1] = "x"
    data["limits"]["v_max"] = -1
    problems = "\n".join(_problems(data))
    assert "robot.link_length: is missing" in problems
    assert "robot.n_links" in problems
    assert "path[3][1]: must be a number" in problems
    assert "limits.v_max: must be positive" in problems


def test_non_finite_coordinates_are_refused(demo_path):
    data = _demo_dict(demo_path)
    data["path"][2][0] = float("nan")
    data["path"][4][2] = float("inf")
    problems = _problems(data)
    assert any(p.startswith("path[2][0]: must be finite") for p in problems)
    assert any(p.startswith("path[4][2]: must be finite") for p in problems)


def test_repeated_points_and_too_few_points(demo_path):
    data = _demo_dict(demo_path)
    data["path"][5] = list(data["path"][4])
    assert any(p.startswith("path[5]: repeats") for p in _problems(data))
    data = _demo_dict(demo_path)
    data["path"] = data["path"][:1]
    assert any(p.startswith("path: needs at least 2 points") for p in _problems(data))


def test_a_start_off_the_drum_is_refused(demo_path):
    data = _demo_dict(demo_path)
    data["path"][0][0] += 3.0
    assert any(p.startswith("path[0]: must lie on the drum circle") for p in _problems(data))


def test_feeder_points_are_checked(scenes_dir):
    data = json.loads((scenes_dir / "feeder_cavity.json").read_text())
    scene = Scene.from_dict(data)
    assert isinstance(scene.robot.base, PointsBase)
    data["robot"]["base"]["points"][4][0] += 10.0
    problems = _problems(data)
    assert any(p.startswith("robot.base.points[4]") for p in problems)
    data = json.loads((scenes_dir / "feeder_cavity.json").read_text())
    data["robot"]["base"]["points"] = data["robot"]["base"]["points"][:-1]
    assert any("n_links + 1" in p for p in _problems(data))


def test_not_an_object_and_unknown_base():
    assert _problems([1, 2]) == ["the scene must be a JSON object, got list"]
    problems = _problems(
        {
            "robot": {
                "n_links": 3,
                "link_length": 1.0,
                "link_diameter": 0.1,
                "base": {"type": "conveyor"},
            },
            "path": [[0, 0, 0], [1, 0, 0]],
        }
    )
    assert any(p.startswith("robot.base.type") for p in problems)


def test_a_missing_file_is_a_scene_error(tmp_path):
    with pytest.raises(SceneError, match="cannot be read"):
        Scene.load(tmp_path / "nope.json")


def test_a_start_within_rounding_of_the_drum_is_snapped_onto_it(demo_path):
    data = _demo_dict(demo_path)
    data["path"][0][0] += 9e-4
    scene = Scene.from_dict(data)
    assert scene.robot.base.circle_error(scene.path[0]) < 1e-9
    SlidingControlPoints.from_scene(scene).follow(np.linspace(0, 100, 5))


def test_steps_below_the_solvers_tolerance_are_repeats(demo_path):
    data = _demo_dict(demo_path)
    data["path"][5] = [c + 1e-8 for c in data["path"][4]]
    assert any(p.startswith("path[5]: repeats") for p in _problems(data))


def test_the_app_scene_is_clear_and_inside_every_limit(capsys) -> None:
    """The app's default scene: every flow works on it (check, plan, send, teleop)."""
    import io
    import math

    from scdm.cli.main import main
    from scdm.scene import app_scene_path

    path = str(app_scene_path())
    scene = Scene.load(path)
    scp = SlidingControlPoints.from_scene(scene)
    sol = scp.solve(np.linspace(0, scp.path_length, 400))
    assert sol.ok.all() and not sol.violations
    worst = float(np.max(np.abs(sol.joint_angles))) if sol.joint_angles.size else 0.0
    assert worst < math.radians(30.0)
    assert main(["check", path]) == 0
    assert main(["plan", path]) == 0 and "limits: all hold" in capsys.readouterr().out
    assert main(["send", path, "--controller", "sim"]) == 0
    script = io.StringIO("speed 1\nwait 2\nstop\n")
    import argparse

    from scdm.cli.teleop import cmd_teleop

    args = argparse.Namespace(
        scene=path, controller="sim", port=None, baud=115200, start=0.0, fast=True
    )
    assert cmd_teleop(args, stdin=script) == 0


@given(st.decimals(min_value=-89, max_value=89, places=6, allow_nan=False, allow_infinity=False))
def test_an_angle_is_written_as_it_was_read(deg: Any) -> None:
    value = float(deg)
    assert file_degrees(math.radians(value)) == value


@given(st.floats(-1.5, 1.5, allow_nan=False))
def test_a_written_angle_reads_back_as_the_same_angle(radians: float) -> None:
    back = math.radians(file_degrees(radians))
    assert abs(back - radians) <= 2 * math.ulp(radians)  # exact whenever a degree value is
    read = math.radians(math.degrees(radians))  # an angle as a file gives it: exact
    assert math.radians(file_degrees(read)) == read


def test_a_saved_scene_says_the_angles_its_file_said() -> None:
    from scdm import demo_scene_path

    data = json.loads(Scene.load(demo_scene_path()).to_json())
    assert data["robot"]["joint_limit_deg"] == 30.0  # not 29.999999999999996
    for deg in (12.5, 29.9, 45.0, 17.123456):
        data["robot"]["joint_limit_deg"] = data["robot"]["planning_limit_deg"] = deg
        again = json.loads(Scene.from_dict(data).to_json())["robot"]
        assert again["joint_limit_deg"] == deg and again["planning_limit_deg"] == deg


def _first_reach() -> dict:
    return json.loads(bundled_scene_path("first_reach").read_text())


def test_the_cables_are_checked_against_the_robots_joint_limit() -> None:
    data = _first_reach()
    data["robot"]["joint_limit_deg"], data["robot"]["planning_limit_deg"] = 60.0, 30.0
    data["robot"]["cables"] = {"radius": 15.0}  # 15 * tan(60 deg) = 26 mm >= 10 + 10 mm
    (problem,) = _problems(data)
    assert problem.startswith("robot.cables: holes at radius 15 mm meet across a joint bent")
    assert "60 deg" in problem and "robot.joint_limit_deg" in problem
    data["robot"]["cables"] = {"radius": 15.0, "h_before": 14.0, "h_after": 14.0}  # 28 > 26 mm
    scene = Scene.from_dict(data)
    assert scene.robot.cables.joint_limit_deg == 60.0
    assert geometry_problems(scene.robot.cable_geometry()) == []
    # Left out, the radius follows the joint limit: its holes never meet across the joint.
    del data["robot"]["cables"]
    scene = Scene.from_dict(data)
    assert scene.robot.cables.radius < 20.0 / math.tan(math.radians(60.0))
    assert geometry_problems(scene.robot.cable_geometry()) == []


def test_a_joint_limit_in_the_cables_section_is_refused() -> None:
    data = _first_reach()
    for value in (10.0, 30.0):  # another limit, or the robot's own: either would be dropped
        data["robot"]["cables"] = {"joint_limit_deg": value}
        (problem,) = _problems(data)
        assert problem.startswith("robot.cables.joint_limit_deg: the joint limit is ")
        assert "robot.joint_limit_deg" in problem.split(":", 1)[1]


def test_cables_outside_the_body_or_longer_than_a_link_are_refused() -> None:
    data = _first_reach()
    data["robot"]["link_diameter"] = 10.0
    data["robot"]["cables"] = {"radius": 15.0}  # outside it
    (problem,) = _problems(data)
    assert problem.startswith("robot.cables.radius: the cable holes at radius 15 mm are not")
    assert "link_diameter / 2 = 5 mm" in problem
    del data["robot"]["cables"]  # left out, the holes follow the body: 3/8 of its diameter
    assert Scene.from_dict(data).robot.cables.radius == 3.75
    data["robot"]["cables"] = {"radius": 5.0}  # on the surface: still not inside
    assert [p.split(":")[0] for p in _problems(data)] == ["robot.cables.radius"]
    data["robot"]["cables"] = {"radius": 4.0}
    assert Scene.from_dict(data).robot.cables.radius == 4.0
    data["robot"]["link_diameter"] = 40.0
    data["robot"]["cables"] = {"h_before": 150.0, "h_after": 150.0}
    (problem,) = _problems(data)
    assert problem.startswith("robot.cables.h_before: h_before + h_after (150 mm + 150 mm)")
    assert "link_length 200 mm" in problem
    data["robot"]["cables"] = {"h_before": 190.0}
    assert "(190 mm + 10 mm (the default))" in _problems(data)[0]


POSITIVE = st.floats(0.5, 400.0)


@given(
    joint_limit=st.floats(1.0, 89.0),
    radius=POSITIVE,
    h_before=POSITIVE,
    h_after=POSITIVE,
    diameter=st.floats(5.0, 100.0),
)
def test_a_scene_loads_exactly_when_its_cables_fit_its_robot(
    joint_limit: float, radius: float, h_before: float, h_after: float, diameter: float
) -> None:
    """Loaded cables are usable by the controller with the robot's own joint limit; refused
    ones are refused for a reason that holds, each at the field to change."""
    data = _first_reach()
    robot = data["robot"]
    robot.update(joint_limit_deg=joint_limit, planning_limit_deg=min(joint_limit, 30.0))
    robot.update(link_diameter=diameter)
    robot["cables"] = {"radius": radius, "h_before": h_before, "h_after": h_after}
    inside = radius < diameter / 2.0
    short = h_before + h_after < robot["link_length"]
    apart = radius * math.tan(math.radians(joint_limit)) < h_before + h_after
    if inside and short and apart:
        scene = Scene.from_dict(data)
        geometry = scene.robot.cable_geometry()
        assert geometry == scene.robot.cables  # the limit checked is the one driven
        assert geometry.joint_limit == pytest.approx(math.radians(joint_limit), abs=1e-15)
        assert geometry_problems(geometry) == []
        assert Scene.from_json(scene.to_json()).robot == scene.robot
        return
    where = sorted(p.split(":")[0] for p in _problems(data))
    expected = [("robot.cables", not apart), ("robot.cables.h_before", not short)]
    expected.append(("robot.cables.radius", not inside))
    assert where == sorted(name for name, broken in expected if broken)
