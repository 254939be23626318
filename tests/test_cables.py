"""Cable-length model: known configurations, small-angle relation, inverse, limits, parsing."""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from scdm.errors import ScdmError
from scdm.hardware.cables import (
    CableGeometry,
    cable_lengths_to_joint_angles,
    check_actuator_limits,
    check_joint_limits,
    geometry_problems,
    joint_angles_to_cable_lengths,
    parse_cable_geometry,
)
from scdm.model.kinematics import rot_y, rot_z
from scdm.scene import parse_robot_cables

GEOMETRY = CableGeometry()


def _direct_length(alpha: float, beta: float, phi: float, g: CableGeometry) -> float:
    """Crossing length computed independently with the kinematics' rotation matrices."""
    y, z = g.radius * math.cos(phi), g.radius * math.sin(phi)
    a = np.array([-g.h_before, y, z])
    b = np.array([g.h_after, y, z])
    rotation = rot_z(np.array(alpha)) @ rot_y(np.array(beta))
    return float(np.linalg.norm(rotation @ b - a))


def test_straight_chain_lengths() -> None:
    lengths = joint_angles_to_cable_lengths(np.zeros((12, 2)), geometry=GEOMETRY)
    assert lengths.shape == (36,)
    expected = np.repeat(np.arange(1, 13), 3) * 20.0
    np.testing.assert_allclose(lengths, expected, atol=1e-12)
    np.testing.assert_allclose(GEOMETRY.straight_lengths(12), expected)


def test_single_joint_matches_direct_computation() -> None:
    g = CableGeometry(radius=12.0, h_before=8.0, h_after=11.0, offset_deg=15.0)
    alpha, beta = math.radians(25.0), math.radians(-17.0)
    lengths = joint_angles_to_cable_lengths(np.array([[alpha, beta]]), geometry=g)
    for k in range(3):
        phi = math.radians(15.0 + 120.0 * k)
        assert lengths[k] == pytest.approx(_direct_length(alpha, beta, phi, g), abs=1e-12)


def test_pure_alpha_bend_known_value() -> None:
    # A 30 deg bend about Z: the hole at phi = 0 (on +Y) is on the inside.
    alpha = math.radians(30.0)
    lengths = joint_angles_to_cable_lengths(np.array([[alpha, 0.0]]), geometry=GEOMETRY)
    r, h = 15.0, 10.0
    inside = math.hypot(
        h + h * math.cos(alpha) - r * math.sin(alpha), h * math.sin(alpha) + r * math.cos(alpha) - r
    )
    assert lengths[0] == pytest.approx(inside, abs=1e-12)
    assert lengths[0] < 20.0 < lengths[1]
    assert lengths[1] == pytest.approx(lengths[2], abs=1e-12)  # symmetric about the bend plane


def test_cables_pass_every_joint_nearer_the_base() -> None:
    angles = np.zeros((4, 2))
    angles[1] = [0.2, -0.1]  # bend joint 1 only
    lengths = joint_angles_to_cable_lengths(angles, geometry=GEOMETRY).reshape(4, 3)
    np.testing.assert_allclose(lengths[0], 20.0)  # segment 0 does not cross joint 1
    bend = lengths[1] - 40.0
    assert np.all(np.abs(bend) > 1e-3)
    np.testing.assert_allclose(lengths[2] - 60.0, bend, atol=1e-12)
    np.testing.assert_allclose(lengths[3] - 80.0, bend, atol=1e-12)


@pytest.mark.parametrize("offset_deg", [0.0, 37.0, 270.0])
def test_small_angle_relation(offset_deg: float) -> None:
    g = CableGeometry(offset_deg=offset_deg)
    rng = np.random.default_rng(3)
    angles = rng.uniform(-1e-4, 1e-4, size=(50, 1, 2))
    lengths = joint_angles_to_cable_lengths(angles, geometry=g)
    phi = g.hole_angles(1)[0]
    alpha, beta = angles[:, 0, :1], angles[:, 0, 1:]
    linear = g.h_before + g.h_after - g.radius * (alpha * np.cos(phi) - beta * np.sin(phi))
    np.testing.assert_allclose(lengths, linear, atol=1e-6)  # second order: ~r * 1e-8 mm


def test_small_angle_signs() -> None:
    eps = 1e-3
    g0 = CableGeometry(offset_deg=0.0)
    up = joint_angles_to_cable_lengths(np.array([[eps, 0.0]]), geometry=g0)
    assert up[0] < 20.0  # alpha > 0 bends towards +Y and shortens the phi = 0 cable
    g270 = CableGeometry(offset_deg=270.0)
    down = joint_angles_to_cable_lengths(np.array([[0.0, eps]]), geometry=g270)
    assert down[0] < 20.0  # beta > 0 turns the link towards -Z: the phi = 270 cable shortens
    assert down[0] == pytest.approx(20.0 - 15.0 * eps, abs=1e-5)


def test_vectorised_over_time() -> None:
    rng = np.random.default_rng(0)
    angles = rng.uniform(-0.5, 0.5, size=(7, 5, 2))
    batch = joint_angles_to_cable_lengths(angles, geometry=GEOMETRY)
    assert batch.shape == (7, 15)
    for t in range(7):
        np.testing.assert_allclose(
            batch[t], joint_angles_to_cable_lengths(angles[t], geometry=GEOMETRY), atol=1e-12
        )


@given(
    n=st.integers(1, 6),
    samples=st.integers(1, 4),
    seed=st.integers(0, 2**31),
    offset=st.floats(-180.0, 180.0),
    stagger=st.sampled_from([0.0, 10.0, 23.5]),
    radius=st.floats(5.0, 19.0),
    h1=st.floats(3.0, 20.0),
    h2=st.floats(3.0, 20.0),
)
def test_round_trip(
    n: int,
    samples: int,
    seed: int,
    offset: float,
    stagger: float,
    radius: float,
    h1: float,
    h2: float,
) -> None:
    g = CableGeometry(
        radius=radius, h_before=h1, h_after=h2, offset_deg=offset, stagger_deg=stagger
    )
    assume(geometry_problems(g) == [])
    angles = np.random.default_rng(seed).uniform(-g.joint_limit, g.joint_limit, (samples, n, 2))
    lengths = joint_angles_to_cable_lengths(angles, geometry=g)
    recovered = cable_lengths_to_joint_angles(lengths, geometry=g)
    np.testing.assert_allclose(recovered, angles, atol=1e-9)
    again = joint_angles_to_cable_lengths(recovered, geometry=g)
    np.testing.assert_allclose(again, lengths, atol=1e-6)


def test_inverse_least_squares_with_noise() -> None:
    rng = np.random.default_rng(5)
    angles = rng.uniform(-0.4, 0.4, size=(20, 12, 2))
    lengths = joint_angles_to_cable_lengths(angles, geometry=GEOMETRY)
    noisy = lengths + rng.normal(0.0, 0.001, lengths.shape)
    recovered = cable_lengths_to_joint_angles(noisy, geometry=GEOMETRY)
    assert np.max(np.abs(recovered - angles)) < 1e-3  # ~1 um noise on a 15 mm lever


def test_inverse_rejects_bad_shapes_and_impossible_lengths() -> None:
    with pytest.raises(ScdmError, match="3N"):
        cable_lengths_to_joint_angles(np.ones(4), geometry=GEOMETRY)
    with pytest.raises(ScdmError, match="joint 0"):
        cable_lengths_to_joint_angles(np.array([500.0, 1.0, 1.0]), geometry=GEOMETRY)
    with pytest.raises(ScdmError, match="joint_angles"):
        joint_angles_to_cable_lengths(np.ones((3, 3)), geometry=GEOMETRY)


def test_speed_and_acceleration_limits_name_the_cable_and_time() -> None:
    period = 0.02
    t = np.arange(50) * period
    lengths = np.tile(GEOMETRY.straight_lengths(2), (50, 1))
    lengths[25:, 4] += 2.0  # cable 4 jumps 2 mm in one period: 100 mm/s at t = 0.50 s
    drum = np.zeros(50)
    drum[10:] = 0.03 * np.arange(40)  # 1.5 rad/s from t = 0.22 s
    violations = check_actuator_limits(lengths, drum, period=period, geometry=GEOMETRY)
    by_key = {(v.index, v.quantity): v for v in violations}
    speed = by_key[(4, "speed")]
    assert speed.name == "cable 4 (segment 1, hole 1)"
    assert speed.worst_time == pytest.approx(t[25])
    assert speed.worst_value == pytest.approx(100.0)
    assert speed.samples == 1
    assert (4, "acceleration") in by_key
    drum_speed = by_key[(6, "speed")]
    assert drum_speed.name == "drum"
    assert drum_speed.first_time == pytest.approx(t[11])
    assert "drum: speed 1.5 rad/s exceeds 0.5 rad/s" in str(drum_speed)
    assert {v.index for v in violations} == {4, 6}


def test_within_limits_gives_no_violations() -> None:
    t = np.arange(100) * 0.02
    lengths = GEOMETRY.straight_lengths(3) + 5.0 * np.sin(t)[:, None]
    assert check_actuator_limits(lengths, 0.1 * t, period=0.02, geometry=GEOMETRY) == []


def test_joint_limits() -> None:
    angles = np.zeros((10, 3, 2))
    angles[6, 2, 1] = math.radians(31.0)
    (violation,) = check_joint_limits(angles, geometry=GEOMETRY, period=0.1)
    assert violation.name == "joint 2 beta"
    assert violation.worst_time == pytest.approx(0.6)
    assert "31 deg exceeds 30 deg" in str(violation)
    angles[6, 2, 1] = math.radians(30.0)
    assert check_joint_limits(angles, geometry=GEOMETRY, period=0.1) == []


def test_parse_defaults_and_values() -> None:
    assert parse_cable_geometry(None) == (CableGeometry(), [])
    geometry, problems = parse_cable_geometry({"radius": 12, "h_before": 8.5, "offset_deg": -30})
    assert problems == []
    assert geometry == CableGeometry(radius=12.0, h_before=8.5, offset_deg=-30.0)


def test_parse_reports_every_problem_with_location() -> None:
    geometry, problems = parse_cable_geometry(
        {"radius": -1, "h_after": "ten", "colour": 3, "max_cable_speed": True},
        location="robot.cables",
    )
    where = {p.location: p.message for p in problems}
    assert "must be positive" in where["robot.cables.radius"]
    assert "finite number" in where["robot.cables.h_after"]
    assert "unknown field" in where["robot.cables.colour"]
    assert "finite number" in where["robot.cables.max_cable_speed"]
    assert geometry == CableGeometry()
    _, problems = parse_cable_geometry([1, 2], location="cables")
    assert [str(p) for p in problems] == ["cables: expected a mapping, got list"]
    _, problems = parse_cable_geometry({"joint_limit_deg": 95})
    assert problems[0].location == "robot.cables.joint_limit_deg"
    _, problems = parse_cable_geometry({"radius": 19.0, "h_before": 5.0, "h_after": 5.0})
    assert "meet across a joint" in problems[0].message


def test_inverse_refuses_degenerate_geometry() -> None:
    g = CableGeometry(radius=13.0, h_before=3.0, h_after=3.0)
    with pytest.raises(ScdmError, match="must exceed radius"):
        cable_lengths_to_joint_angles(np.full(3, 6.0), geometry=g)


def test_robot_cables_take_the_robots_joint_limit_and_size() -> None:
    robot = {"link_length": 200.0, "link_diameter": 40.0}
    geometry, problems = parse_robot_cables({"radius": 12.0}, joint_limit_deg=45.0, **robot)
    # The cable limits follow the given radius: 12 / 15 of 50 mm/s and 500 mm/s^2.
    expected = CableGeometry(
        radius=12.0, max_cable_speed=40.0, max_cable_acceleration=400.0, joint_limit_deg=45.0
    )
    assert problems == [] and geometry == expected
    _, problems = parse_robot_cables(
        {"radius": 25.0, "h_before": 120.0, "h_after": 90.0, "joint_limit_deg": 45.0},
        joint_limit_deg=45.0,
        **robot,
    )
    assert [p.location for p in problems] == ["robot.cables.joint_limit_deg"]
    _, problems = parse_robot_cables(
        {"radius": 25.0, "h_before": 120.0, "h_after": 90.0}, joint_limit_deg=45.0, **robot
    )
    assert [p.location for p in problems] == ["robot.cables.radius", "robot.cables.h_before"]
    # The robot's own limit unusable (reported there): nothing is checked against it.
    geometry, problems = parse_robot_cables({"radius": 19.0}, joint_limit_deg=None, **robot)
    assert problems == [] and geometry.radius == 19.0
    _, problems = parse_robot_cables({"radius": 19.0}, joint_limit_deg=60.0, **robot)
    assert [p.location for p in problems] == ["robot.cables"]
    assert "robot.joint_limit_deg" in problems[0].message


def test_the_readme_documents_every_cables_field_with_its_default() -> None:
    text = (pathlib.Path(__file__).parent.parent / "README.md").read_text()
    section = text.split("`robot.cables` (every field optional", 1)[1].split("\n\n", 2)[1]
    rows = {
        cells[0].strip("` "): cells
        for line in section.splitlines()
        if (cells := [c.strip() for c in line.strip("|").split("|")])[0].startswith("`")
    }
    fields = {f.name: f.default for f in dataclasses.fields(CableGeometry)}
    del fields["joint_limit_deg"]  # the robot's: robot.joint_limit_deg
    assert set(rows) == set(fields)
    for name, default in fields.items():
        assert float(rows[name][2]) == default, name
    # How each default follows the body (scdm.scene.default_cable_geometry).
    follows = {name: cells[3] for name, cells in rows.items()}
    assert follows["radius"].startswith("3/8 d") and "tan(joint limit)" in follows["radius"]
    assert follows["h_before"] == follows["h_after"] == "L / 20"
    assert follows["max_cable_speed"].startswith("50 x radius / 15")
    assert follows["max_cable_acceleration"].startswith("500 x radius / 15")
    for name in ("offset_deg", "stagger_deg", "max_drum_speed", "max_drum_acceleration"):
        assert follows[name].split(" (")[0] == rows[name][2], name  # the same for every body
    assert rows["max_drum_speed"][1] == "**rad/s**"
    assert rows["max_drum_acceleration"][1] == "**rad/s^2**"
