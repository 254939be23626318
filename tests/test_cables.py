"""Cable-length model: known configurations, small-angle relation, inverse, limits, parsing."""

from __future__ import annotations

import dataclasses
import functools
import math
import pathlib

import numpy as np
import pytest
import scipy.spatial
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from scdm.errors import InputError, Problem, ScdmError
from scdm.hardware.cables import (
    CableGeometry,
    cable_lengths_to_joint_angles,
    check_actuator_limits,
    check_joint_limits,
    geometry_problems,
    joint_angles_to_cable_lengths,
    parse_cable_geometry,
)
from scdm.model import cables as cable_model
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
    np.testing.assert_allclose(recovered, angles, rtol=0.0, atol=1e-12)
    again = joint_angles_to_cable_lengths(recovered, geometry=g)
    np.testing.assert_allclose(again, lengths, rtol=0.0, atol=1e-10)
    one = cable_lengths_to_joint_angles(lengths[0], geometry=g)  # the single-pose path
    np.testing.assert_allclose(one, angles[0], rtol=0.0, atol=1e-12)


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


# --- The former inverse, kept as the oracle ---------------------------------------------------
# This is the implementation of cable_lengths_to_joint_angles before the O(N) rewrite (git:
# scdm/model/cables.py at c114e1c), copied verbatim but for one knob: ``rounding_aware=True``
# lets its backtracking accept a cost rise within the rounding of the squared misfit, the one
# deliberate change of the new solver. Without it the former solver stalls up to ~1e-10 rad
# short of the least-squares bend of inconsistent lengths (where its path happened to end), so
# on noisy lengths the new solver is compared with the rounding-aware oracle to 1e-12 and with
# the verbatim one to that resolution.

_REF_MAX_STEP = 0.25
_REF_GRID_HALF_WIDTH = math.radians(60.0)
_REF_GRID_POINTS = 61


def _ref_crossing(
    alpha: np.ndarray, beta: np.ndarray, phi: np.ndarray, geometry: CableGeometry
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r, h1, h2 = geometry.radius, geometry.h_before, geometry.h_after
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    y, z = r * np.cos(phi), r * np.sin(phi)
    bx = cb * h2 + sb * z
    bz = -sb * h2 + cb * z
    vx = ca * bx - sa * y + h1
    vy = sa * bx + ca * y - y
    vz = bz - z
    length = np.sqrt(vx * vx + vy * vy + vz * vz)
    dvx_a, dvy_a = -(sa * bx + ca * y), ca * bx - sa * y
    dbx, dbz = -sb * h2 + cb * z, -cb * h2 - sb * z
    d_alpha = (vx * dvx_a + vy * dvy_a) / length
    d_beta = (vx * ca * dbx + vy * sa * dbx + vz * dbz) / length
    return length, d_alpha, d_beta


def _reference_inverse(
    cable_lengths: np.ndarray,
    *,
    geometry: CableGeometry,
    tolerance: float = 1e-12,
    max_iterations: int = 50,
    max_residual: float = 1.0,
    rounding_aware: bool = False,
) -> np.ndarray:
    """The former tail-first inverse: O(N^2) crossings, a grid start and Gauss-Newton per joint."""
    lengths = np.asarray(cable_lengths, dtype=float)
    n = lengths.shape[-1] // 3
    per_segment = lengths.reshape(lengths.shape[:-1] + (n, 3))
    phi = geometry.hole_angles(n)
    out = np.empty(lengths.shape[:-1] + (n, 2))
    for s in range(n):
        target = per_segment[..., s, :]
        for j in range(s):
            crossing, _, _ = _ref_crossing(out[..., j, 0:1], out[..., j, 1:2], phi[s], geometry)
            target = target - crossing
        out[..., s, :] = _ref_solve_joint(
            target,
            phi[s],
            geometry,
            tolerance=tolerance,
            max_iterations=max_iterations,
            max_residual=max_residual,
            joint=s,
            rounding_aware=rounding_aware,
        )
    return out


def _ref_solve_joint(
    target: np.ndarray,
    phi: np.ndarray,
    geometry: CableGeometry,
    *,
    tolerance: float,
    max_iterations: int,
    max_residual: float,
    joint: int,
    rounding_aware: bool,
) -> np.ndarray:
    q = _ref_start_guess(target, phi, geometry)
    for _ in range(max_iterations):
        length, d_a, d_b = _ref_crossing(q[..., 0:1], q[..., 1:2], phi, geometry)
        resid = target - length
        jac = np.stack([d_a, d_b], axis=-1)
        jtj = np.einsum("...ki,...kj->...ij", jac, jac)
        jtr = np.einsum("...ki,...k->...i", jac, resid)
        try:
            step = np.linalg.solve(jtj, jtr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        step = _ref_backtrack(
            q,
            np.clip(step, -_REF_MAX_STEP, _REF_MAX_STEP),
            target,
            resid,
            phi,
            geometry,
            rounding_aware=rounding_aware,
        )
        q = q + step
        if not np.all(np.isfinite(q)):
            break
        if np.max(np.abs(step), initial=0.0) <= tolerance:
            worst = float(np.max(np.abs(resid), initial=0.0))
            if worst > max_residual:
                raise InputError(
                    Problem(
                        f"joint {joint}",
                        f"cable lengths are inconsistent: no bend matches them "
                        f"(residual {worst:.3g} mm)",
                    )
                )
            return q
    raise InputError(Problem(f"joint {joint}", "cable lengths do not converge to a joint bend"))


@functools.lru_cache(maxsize=64)
def _ref_start_grid(
    phi: tuple[float, float, float], geometry: CableGeometry
) -> tuple[scipy.spatial.KDTree, np.ndarray]:
    axis = np.linspace(-_REF_GRID_HALF_WIDTH, _REF_GRID_HALF_WIDTH, _REF_GRID_POINTS)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
    lengths, _, _ = _ref_crossing(grid[:, 0:1], grid[:, 1:2], np.asarray(phi), geometry)
    return scipy.spatial.KDTree(lengths), grid


def _ref_start_guess(target: np.ndarray, phi: np.ndarray, geometry: CableGeometry) -> np.ndarray:
    tree, grid = _ref_start_grid(tuple(float(v) for v in phi), geometry)
    _, nearest = tree.query(target.reshape(-1, 3))
    return grid[nearest].reshape(target.shape[:-1] + (2,))


def _ref_backtrack(
    q: np.ndarray,
    step: np.ndarray,
    target: np.ndarray,
    resid: np.ndarray,
    phi: np.ndarray,
    geometry: CableGeometry,
    *,
    rounding_aware: bool,
) -> np.ndarray:
    cost = np.sum(resid * resid, axis=-1)
    if rounding_aware:
        cost = cost + 8.0 * np.finfo(float).eps * np.sum(np.abs(resid) * np.abs(target), axis=-1)
    scale = np.ones(cost.shape)
    for _ in range(30):
        trial = q + scale[..., None] * step
        length, _, _ = _ref_crossing(trial[..., 0:1], trial[..., 1:2], phi, geometry)
        worse = np.sum((target - length) ** 2, axis=-1) > cost
        if not np.any(worse):
            break
        scale = np.where(worse, 0.5 * scale, scale)
    return scale[..., None] * step


_geometries = st.builds(
    CableGeometry,
    radius=st.floats(5.0, 19.0),
    h_before=st.floats(3.0, 20.0),
    h_after=st.floats(3.0, 20.0),
    offset_deg=st.floats(-180.0, 180.0),
    stagger_deg=st.one_of(st.just(0.0), st.floats(-40.0, 40.0)),
    joint_limit_deg=st.sampled_from([30.0, 30.0, 20.0, 45.0]),
)


def _draw_case(
    g: CableGeometry, n: int, poses: int, seed: int, *, noise: float
) -> tuple[np.ndarray, np.ndarray]:
    """Angles within the joint limit (poses, n, 2) and their lengths, with noise (mm) added."""
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-g.joint_limit, g.joint_limit, (poses, n, 2))
    lengths = joint_angles_to_cable_lengths(angles, geometry=g)
    return angles, lengths + rng.normal(0.0, noise, lengths.shape) if noise else lengths


def _warm_start(angles: np.ndarray, kind: str, seed: int) -> np.ndarray | None:
    """No warm start, a near one (a tracking robot), or a useless one (random angles)."""
    rng = np.random.default_rng(seed + 1)
    if kind == "none":
        return None
    if kind == "near":
        return angles + rng.normal(0.0, 0.01, angles.shape)
    return rng.uniform(-0.5, 0.5, angles.shape)


def _check_against_reference(
    g: CableGeometry, n: int, poses: int, seed: int, warm: str, single: bool, *, atol: float
) -> None:
    assume(geometry_problems(g) == [])
    angles, lengths = _draw_case(g, n, poses, seed, noise=0.0)
    initial = _warm_start(angles, warm, seed)
    if single:
        lengths, angles = lengths[0], angles[0]
        initial = None if initial is None else initial[0]
    expected = _reference_inverse(lengths, geometry=g)
    got = cable_lengths_to_joint_angles(lengths, geometry=g, initial=initial)
    assert got.shape == expected.shape == angles.shape
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=atol)
    np.testing.assert_allclose(got, angles, rtol=0.0, atol=atol)  # consistent lengths: exact


@given(
    g=_geometries,
    n=st.integers(2, 16),
    poses=st.integers(1, 4),
    seed=st.integers(0, 2**31),
    warm=st.sampled_from(["none", "near", "far"]),
    single=st.booleans(),
)
def test_inverse_equals_the_former_implementation(
    g: CableGeometry, n: int, poses: int, seed: int, warm: str, single: bool
) -> None:
    _check_against_reference(g, n, poses, seed, warm, single, atol=1e-12)


@settings(max_examples=6)
@given(
    g=_geometries,
    n=st.integers(17, 200),
    poses=st.integers(1, 3),
    seed=st.integers(0, 2**31),
    warm=st.sampled_from(["none", "near", "far"]),
    single=st.booleans(),
)
@example(  # CI, seed 3407115447: 1.5e-12 rad between the two solvers
    g=CableGeometry(
        radius=5.0,
        h_before=3.0,
        h_after=17.518299609520543,
        offset_deg=2.0,
        stagger_deg=7.75,
        joint_limit_deg=45.0,
    ),
    n=167,
    poses=3,
    seed=2,
    warm="none",
    single=False,
)
def test_inverse_equals_the_former_implementation_on_long_robots(
    g: CableGeometry, n: int, poses: int, seed: int, warm: str, single: bool
) -> None:
    """3e-12 rad: solved tail first, each joint takes its segment's lengths less the solved
    crossings of all joints behind it, so rounding gathers along the body. CI met 1.5e-12
    between the two at joint 159 of 167 (5 mm holes), each within 1.1e-12 of the exact angles."""
    _check_against_reference(g, n, poses, seed, warm, single, atol=3e-12)


@settings(max_examples=40)
@given(
    g=_geometries,
    n=st.integers(1, 24),
    poses=st.integers(1, 4),
    seed=st.integers(0, 2**31),
    noise=st.sampled_from([1e-4, 1e-3, 0.01]),
    warm=st.sampled_from(["none", "near", "far"]),
    single=st.booleans(),
)
def test_inverse_of_inconsistent_lengths_equals_the_former_least_squares(
    g: CableGeometry, n: int, poses: int, seed: int, noise: float, warm: str, single: bool
) -> None:
    """Noisy lengths: each joint's least-squares bend given the joints before it, as before.

    To 1e-12 rad against the former solver with rounding-aware backtracking; the verbatim
    former solver stops wherever cost rounding stalls it, up to ~1e-10 rad short. Misfits
    up to 0.01 mm (a few drive resolutions), where Gauss-Newton contracts: larger ones are
    :func:`test_large_misfits_near_the_geometry_limit_converge_as_before`.
    """
    assume(geometry_problems(g) == [])
    angles, lengths = _draw_case(g, n, poses, seed, noise=noise)
    initial = _warm_start(angles, warm, seed)
    if single:
        lengths, initial = lengths[0], None if initial is None else initial[0]
    got = cable_lengths_to_joint_angles(lengths, geometry=g, max_residual=math.inf, initial=initial)
    polished = _reference_inverse(lengths, geometry=g, max_residual=math.inf, rounding_aware=True)
    np.testing.assert_allclose(got, polished, rtol=0.0, atol=1e-12)
    # The verbatim one stalls where a step changes the cost by less than its rounding:
    # about sqrt(eps |length| |misfit|) / radius short, 1e-8 rad for 0.2 mm on 5 mm holes.
    former = _reference_inverse(lengths, geometry=g, max_residual=math.inf)
    np.testing.assert_allclose(got, former, rtol=0.0, atol=1e-7)


def test_the_former_solver_stalls_on_noisy_lengths_and_the_new_one_does_not() -> None:
    """Why the oracle has a rounding-aware mode: a case where the verbatim one stops short."""
    g = CableGeometry(offset_deg=33.0)
    angles, lengths = _draw_case(g, 1, 20, 1, noise=1e-3)
    former = _reference_inverse(lengths, geometry=g, max_residual=math.inf)
    polished = _reference_inverse(lengths, geometry=g, max_residual=math.inf, rounding_aware=True)
    got = cable_lengths_to_joint_angles(lengths, geometry=g, max_residual=math.inf)
    assert np.max(np.abs(former - polished)) > 1e-12
    np.testing.assert_allclose(got, polished, rtol=0.0, atol=1e-14)
    # The least-squares bend is where J^T misfit vanishes: the new one is at it.
    phi = g.hole_angles(1)[0]
    for q in (got, former):
        length, d_a, d_b = _ref_crossing(q[:, 0, 0:1], q[:, 0, 1:2], phi, g)
        gradient = np.stack([d_a, d_b], -1) * (lengths - length)[..., None]
        if q is got:
            assert np.max(np.abs(gradient.sum(axis=1))) < 1e-11
        else:
            assert np.max(np.abs(gradient.sum(axis=1))) > 1e-10


@pytest.mark.parametrize("stagger", [0.0, 15.0])
@pytest.mark.parametrize("single", [True, False])
def test_inverse_errors_name_the_joint_as_before(stagger: float, single: bool) -> None:
    g = CableGeometry(stagger_deg=stagger)
    _, lengths = _draw_case(g, 5, 3, 7, noise=0.0)
    lengths[:, 3 * 2 + 1] += 4.0  # segment 2's cable 1: no bend of joint 2 fits
    if single:
        lengths = lengths[0]
    with pytest.raises(InputError) as former:
        _reference_inverse(lengths, geometry=g)
    with pytest.raises(InputError) as new:
        cable_lengths_to_joint_angles(lengths, geometry=g)
    assert [p.location for p in new.value.problems] == ["joint 2"]
    assert [p.location for p in former.value.problems] == ["joint 2"]
    assert str(new.value) == str(former.value)  # the same residual, to the 3 digits shown
    relaxed = cable_lengths_to_joint_angles(lengths, geometry=g, max_residual=math.inf)
    np.testing.assert_allclose(
        relaxed,
        _reference_inverse(lengths, geometry=g, max_residual=math.inf, rounding_aware=True),
        rtol=0.0,
        atol=1e-12,
    )


@pytest.mark.parametrize("single", [True, False])
def test_inverse_rejects_unknown_lengths_naming_the_field(single: bool) -> None:
    """NaN lengths: a clear InputError (the former solver raised scipy's ValueError)."""
    lengths = np.tile(GEOMETRY.straight_lengths(4), (2, 1))
    lengths[:, 7] = np.nan
    with pytest.raises(InputError, match="cable_lengths"):
        cable_lengths_to_joint_angles(lengths[0] if single else lengths, geometry=GEOMETRY)


def test_a_non_finite_warm_start_is_ignored() -> None:
    angles = np.random.default_rng(4).uniform(-0.4, 0.4, (3, 6, 2))
    lengths = joint_angles_to_cable_lengths(angles, geometry=GEOMETRY)
    for warm in (np.full_like(angles, np.nan), np.full_like(angles, np.inf)):
        for k in (slice(None), 0):
            got = cable_lengths_to_joint_angles(lengths[k], geometry=GEOMETRY, initial=warm[k])
            np.testing.assert_allclose(got, angles[k], rtol=0.0, atol=1e-12)


def test_inverse_rejects_a_warm_start_of_the_wrong_shape() -> None:
    lengths = GEOMETRY.straight_lengths(4)
    with pytest.raises(InputError, match="initial"):
        cable_lengths_to_joint_angles(lengths, geometry=GEOMETRY, initial=np.zeros((3, 2)))


@pytest.mark.parametrize("stagger", [0.0, 12.0])
def test_consistent_lengths_need_no_grid_search(
    stagger: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Within the joint limit the closed-form start fits: the KD-tree is never queried."""

    def refuse(*_: object) -> np.ndarray:
        raise AssertionError("grid search used")

    monkeypatch.setattr(cable_model, "_start_guess", refuse)
    g = CableGeometry(radius=19.0, h_before=12.0, h_after=12.0, stagger_deg=stagger)
    angles, lengths = _draw_case(g, 30, 50, 3, noise=0.0)
    angles[:, 0] = g.joint_limit  # the corner of the limits, far from straight
    lengths = joint_angles_to_cable_lengths(angles, geometry=g)
    got = cable_lengths_to_joint_angles(lengths, geometry=g)
    np.testing.assert_allclose(got, angles, rtol=0.0, atol=1e-12)
    one = cable_lengths_to_joint_angles(lengths[0], geometry=g)
    np.testing.assert_allclose(one, angles[0], rtol=0.0, atol=1e-12)


def test_grossly_inconsistent_lengths_fall_back_to_the_grid_as_before() -> None:
    """A stuck drive: no bend fits within the warm/closed-form misfit, so the former grid
    start decides, and the least-squares bend is the former one."""
    g = CableGeometry(radius=18.0)
    angles, lengths = _draw_case(g, 6, 8, 11, noise=0.0)
    lengths[:, 3 * 3] -= 3.0  # segment 3's cable 0 stuck 3 mm short
    for initial in (None, angles):
        got = cable_lengths_to_joint_angles(
            lengths, geometry=g, max_residual=math.inf, initial=initial
        )
        expected = _reference_inverse(
            lengths, geometry=g, max_residual=math.inf, rounding_aware=True
        )
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-12)


def test_squared_crossing_harmonics_match_the_crossing() -> None:
    """The identity the fast tail-first pass and the closed-form start rely on."""
    rng = np.random.default_rng(2)
    g = CableGeometry(radius=13.0, h_before=7.0, h_after=11.0)
    q = rng.uniform(-0.6, 0.6, (40, 2))
    phi = rng.uniform(-np.pi, np.pi, (40, 7))
    coefficients = cable_model._squared_coefficients(q, g)
    squared = np.einsum("kpf,kf->kp", cable_model._harmonics(phi), coefficients)
    length, _, _ = _ref_crossing(q[:, 0:1], q[:, 1:2], phi, g)
    np.testing.assert_allclose(np.sqrt(squared), length, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("single", [True, False])
def test_large_misfits_near_the_geometry_limit_converge_as_before(single: bool) -> None:
    """0.2 mm misfits on 5 mm holes whose discs nearly meet at 45 degrees: Gauss-Newton does
    not contract, the cost is blind to ~1e-9 rad, and the solve ends there as the former one
    did (strict backtracking after half the iterations) instead of failing to converge."""
    g = CableGeometry(radius=5.0, h_before=3.0, h_after=3.0, joint_limit_deg=45.0)
    angles, lengths = _draw_case(g, 3, 6, 0, noise=0.2)
    if single:
        lengths = lengths[1]
    got = cable_lengths_to_joint_angles(lengths, geometry=g, max_residual=math.inf)
    former = _reference_inverse(lengths, geometry=g, max_residual=math.inf)
    np.testing.assert_allclose(got, former, rtol=0.0, atol=1e-7)
