"""Cable defaults that follow the body: a scene without ``robot.cables`` fits any robot.

The defaults of :class:`CableGeometry` are those of a 200 mm link of 40 mm diameter and are
kept exactly there; for another body the holes and discs scale with the link's diameter and
length, the cable drives' limits with the hole radius, and the drum's stay. A thin robot
(20 mm x 100 mm links) whose scene never mentions its cables loads, checks, plans and
streams.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import pathlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scdm.cli.main import main
from scdm.cli.teleop import cmd_teleop
from scdm.hardware.plans import plan_for_controller
from scdm.hardware.trajectory import check_trajectory
from scdm.scene import (
    CableGeometry,
    PointsBase,
    Robot,
    Scene,
    default_cable_geometry,
    geometry_problems,
    parse_robot_cables,
)
from scdm.scene.bundled import bundled_scene_path


def thin_scene_data() -> dict:
    """first_reach with 8 thin links (20 mm x 100 mm) and no ``robot.cables`` section."""
    data = json.loads(bundled_scene_path("first_reach").read_text())
    data["robot"].update(n_links=8, link_length=100.0, link_diameter=20.0)
    assert "cables" not in data["robot"]
    return data


@pytest.fixture
def thin_scene(tmp_path: pathlib.Path) -> pathlib.Path:
    file = tmp_path / "thin.json"
    file.write_text(json.dumps(thin_scene_data()))
    return file


def test_the_defaults_of_a_200_mm_link_of_40_mm_are_todays_exactly() -> None:
    assert default_cable_geometry(link_length=200.0, link_diameter=40.0) == CableGeometry()
    data = json.loads(bundled_scene_path("first_reach").read_text())
    assert "cables" not in data["robot"]
    assert Scene.from_dict(data).robot.cable_geometry() == CableGeometry()


def test_a_thin_robot_gets_holes_discs_and_cable_limits_of_its_size() -> None:
    geometry = Scene.from_dict(thin_scene_data()).robot.cables
    assert (geometry.radius, geometry.h_before, geometry.h_after) == (7.5, 5.0, 5.0)
    assert (geometry.max_cable_speed, geometry.max_cable_acceleration) == (25.0, 250.0)
    # The drum's limits are its motor's: the same for every body.
    assert (geometry.max_drum_speed, geometry.max_drum_acceleration) == (0.5, 2.0)


def test_given_fields_are_kept_and_the_defaults_follow_them() -> None:
    robot = {"link_length": 100.0, "link_diameter": 20.0}
    geometry, problems = parse_robot_cables(
        {"radius": 6.0, "max_drum_speed": 1.5}, joint_limit_deg=30.0, **robot
    )
    assert problems == []
    assert (geometry.radius, geometry.max_drum_speed) == (6.0, 1.5)
    assert geometry.max_cable_speed == pytest.approx(20.0)  # 50 x 6 / 15
    assert geometry.max_cable_acceleration == pytest.approx(200.0)
    # Given disc distances bound the default radius: holes apart across a bent joint.
    geometry, problems = parse_robot_cables(
        {"h_before": 1.0, "h_after": 1.0}, joint_limit_deg=45.0, **robot
    )
    assert problems == [] and geometry.radius == pytest.approx(0.75 * 2.0)
    # Explicit values that do not fit are refused, as ever.
    _, problems = parse_robot_cables({"radius": 15.0}, joint_limit_deg=30.0, **robot)
    assert [p.location for p in problems] == ["robot.cables.radius"]
    assert "radius 15 mm are not inside the body" in problems[0].message


def test_a_robot_built_in_code_follows_its_body_unless_given_cables() -> None:
    base = PointsBase(np.zeros((4, 3)))
    thin = Robot(3, 100.0, 20.0, base)
    assert thin.cables.radius == 7.5 and thin.cables.h_before == 5.0
    assert geometry_problems(thin.cable_geometry()) == []
    given = CableGeometry()
    assert Robot(3, 200.0, 40.0, base, cables=given).cables is given


@given(
    link_length=st.floats(0.5, 5000.0),
    link_diameter=st.floats(0.5, 2000.0),
    joint_limit_deg=st.floats(0.5, 89.9),
)
def test_the_defaults_always_fit_the_body(
    link_length: float, link_diameter: float, joint_limit_deg: float
) -> None:
    """Holes inside the body, discs within a link, holes apart at the joint limit."""
    geometry, problems = parse_robot_cables(
        None,
        joint_limit_deg=joint_limit_deg,
        link_length=link_length,
        link_diameter=link_diameter,
    )
    assert problems == []
    assert 0.0 < geometry.radius < link_diameter / 2.0
    assert 0.0 < geometry.h_before + geometry.h_after < link_length
    assert geometry_problems(geometry) == []
    assert geometry.joint_limit_deg == joint_limit_deg
    # The cable drives' limits are in proportion to the hole radius (15 mm: 50, 500).
    assert geometry.max_cable_speed == pytest.approx(geometry.radius * 50.0 / 15.0)
    assert geometry.max_cable_acceleration == pytest.approx(geometry.radius * 500.0 / 15.0)
    assert geometry == default_cable_geometry(
        link_length=link_length, link_diameter=link_diameter, joint_limit_deg=joint_limit_deg
    )
    # The radius is 3/8 d unless the joint limit needs it smaller.
    apart = 0.75 * (geometry.h_before + geometry.h_after) / math.tan(math.radians(joint_limit_deg))
    assert geometry.radius == pytest.approx(min(0.375 * link_diameter, apart))


def test_a_thin_robot_without_cables_checks_plans_and_sends(
    thin_scene: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["check", str(thin_scene)]) == 0
    scene = Scene.load(thin_scene)
    # Up to 600 mm: the tail stays on the drum (the drum's stop as the body leaves it is a
    # planner matter, whatever the cables).
    trajectory = plan_for_controller(scene, start=None, stop=600.0)
    assert trajectory.cables.radius == 7.5
    assert check_trajectory(trajectory) == []
    capsys.readouterr()
    assert main(["send", str(thin_scene), "--to", "600"]) == 0, capsys.readouterr().err
    assert "state: finished" in capsys.readouterr().out


def test_a_thin_robot_without_cables_streams(
    thin_scene: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = argparse.Namespace(
        scene=str(thin_scene), controller="sim", port=None, baud=115200, start="100", fast=True
    )
    assert cmd_teleop(args, stdin=io.StringIO("target 160\n")) == 0, capsys.readouterr().err
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert rows[-1]["head_length"] == 160.0 and rows[-1]["state"] == "at_target"
    assert rows[-1]["tracking_error_mm"] is not None and len(rows[-1]["joints"]) == 9
