"""Routes to a goal (``scdm.route``): every route passes ``scdm check`` and ``scdm plan``.

Random scenes (a drum or a feeder, spheres placed about the straight way to
a goal in front of the robot) are routed; each route is written and checked
by the command line as a user would, and each refusal must say why.
"""

from __future__ import annotations

import dataclasses
import json

import hypothesis.strategies as st
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from benchmarks.bench_route import ahead_frame, goals_ahead
from scdm.cli.main import main
from scdm.errors import InputError
from scdm.route import NoRouteError, assess, repair, route
from scdm.route.free_space import Clearance
from scdm.route.repair_path import DIFF_MM, repair_problem
from scdm.scene.bundled import bundled_scene_path
from scdm.scene.obstacles import Box, Sphere
from scdm.scene.scene_file import Scene

REFUSALS = (
    "is inside",
    "closer than the body's radius",
    "beyond the body's length",
    "is walled in",
    "no route found",
)


def _scene(name: str) -> Scene:
    return Scene.load(bundled_scene_path(name))


def _ahead(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """path[0], the base's last line's direction there, and a unit vector across it."""
    start, d, across, _ = ahead_frame(scene)
    return start, d, across


@st.composite
def problems(draw) -> tuple[Scene, np.ndarray]:
    """A bundled robot, up to six spheres about the way, and a goal ahead of the base."""
    scene = _scene(draw(st.sampled_from(["first_reach", "feeder_cavity"])))
    start, d, across = _ahead(scene)
    up = np.cross(d, across)
    ahead = draw(st.floats(500.0, 1900.0))
    side = draw(st.floats(-0.5, 0.5)) * ahead
    lift = draw(st.floats(-0.4, 0.4)) * ahead
    goal = start + ahead * d + side * across + lift * up
    spheres = []
    for i in range(draw(st.integers(0, 6))):
        at = start + draw(st.floats(0.2, 0.9)) * (goal - start)
        offset = draw(st.floats(-250.0, 250.0)) * across + draw(st.floats(-250.0, 250.0)) * up
        radius = draw(st.floats(30.0, 180.0))
        spheres.append(Sphere(at + offset, radius, name=f"ball[{i}]"))
    return Scene(scene.robot, scene.path, tuple(spheres), scene.limits, "random"), goal


def _cli(capsys, *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out + captured.err


@settings(
    max_examples=12,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(problems())
def test_every_route_passes_check_and_plan_and_ends_at_the_goal(capsys, tmp_path, problem):
    scene, goal = problem
    try:
        found = route(scene, goal)
    except NoRouteError as exc:
        (refusal,) = exc.problems
        assert refusal.field == ("goal",) and any(r in refusal.message for r in REFUSALS)
        return
    assert np.array_equal(found.path[0], scene.path[0])
    assert np.linalg.norm(found.path[-1] - goal) <= 1.0  # the tolerance
    assert found.length >= found.straight - 1e-9 and found.shortest >= found.straight - 1e-9
    out = tmp_path / "routed.json"
    out.write_text(found.scene.to_json())
    code, text = _cli(capsys, "check", str(out), "--json")
    report = json.loads(text)
    assert code == 0 and report["clear"], report
    assert report["min_clearance"] is None or report["min_clearance"] > 0.0
    code, text = _cli(capsys, "plan", str(out))
    assert code == 0 and "limits: all hold" in text and "actuators: all within" in text, text


def test_the_bundled_ends_are_routed_short_and_with_the_margin():
    for name in ("ccdhrm_demo", "external_maintenance", "feeder_cavity", "first_reach"):
        scene = _scene(name)
        found = route(scene, scene.path[-1], margin=10.0)
        assert found.assessment.min_clearance >= 10.0, name
        assert found.ratio <= 1.3, (name, found.ratio)
        # The demo's own path meets six spheres: the route to its end meets none.
        assert assess(found.scene, margin=10.0).ok


def test_a_route_is_the_same_every_time():
    scene = _scene("ccdhrm_demo")
    goal = scene.path[-1] + [0.0, 150.0, -100.0]
    first, second = route(scene, goal), route(scene, goal)
    assert np.array_equal(first.path, second.path)


def test_a_head_direction_is_the_last_lines():
    scene = _scene("first_reach")
    start, d, across = _ahead(scene)
    goal = start + 1200.0 * d + 300.0 * across
    direction = d + 0.3 * across
    found = route(scene, goal, direction=direction)
    last = found.path[-1] - found.path[-2]
    unit = direction / np.linalg.norm(direction)
    along = last / np.linalg.norm(last)
    assert np.dot(along, unit) > 0.0 and np.linalg.norm(np.cross(along, unit)) < 1e-9


def test_a_goal_inside_an_obstacle_is_refused_naming_it():
    scene = _scene("ccdhrm_demo")
    ball = scene.obstacles[23]
    assert isinstance(ball, Sphere)
    with pytest.raises(NoRouteError, match=r"goal: is inside obstacle\[23\]"):
        route(scene, ball.center)


def test_a_goal_beyond_the_body_is_refused_with_the_length():
    scene = _scene("first_reach")
    start, d, _ = _ahead(scene)
    with pytest.raises(NoRouteError, match=r"beyond the body's length \(12 links x 200 mm"):
        route(scene, start + 2500.0 * d)


def _walled(gap: float) -> tuple[Scene, np.ndarray]:
    """A wall across the way, 3 m square, with a square hole ``gap`` wide in its middle."""
    scene = _scene("first_reach")
    start, d, across = _ahead(scene)
    up = np.cross(d, across)
    centre = start + 700.0 * d
    frame = np.column_stack([d, across, up])
    side = (3000.0 - gap) / 2.0
    boxes = []
    for k, (u, v, su, sv) in enumerate(
        [(1, 0, side, 3000.0), (-1, 0, side, 3000.0), (0, 1, gap, side), (0, -1, gap, side)]
    ):
        shift = (u * (gap + side) / 2.0) * across + (v * (gap + side) / 2.0) * up
        boxes.append(Box(centre + shift, np.array([50.0, su, sv]), frame, name=f"wall[{k}]"))
    walled = Scene(scene.robot, scene.path, tuple(boxes), scene.limits, "walled")
    return walled, start + 1400.0 * d


def test_a_gap_narrower_than_the_body_walls_the_goal_in():
    scene, goal = _walled(gap=30.0)  # the body is 40 mm thick
    with pytest.raises(NoRouteError, match="is walled in: .* no passage at least 60 mm wide"):
        route(scene, goal)


def test_a_gap_wide_enough_lets_the_route_through_it():
    scene, goal = _walled(gap=300.0)
    found = route(scene, goal)
    clearance = Clearance(scene.obstacles, 20.0, 0.0)
    assert clearance.segments(found.path[:-1], found.path[1:]).min() > 0.0
    assert found.ratio <= 1.3


def test_bad_goals_are_refused_as_unusable_input(capsys):
    assert main(["route", "--goal", "1,2"]) == 2
    assert "--goal: must be three finite numbers" in capsys.readouterr().err
    assert main(["route", "--goal", "0,0,nan"]) == 2
    assert main(["route", "--goal", "1,2,3", "--direction", "0,0,0"]) == 2
    assert "direction: must not be zero" in capsys.readouterr().err


def test_the_route_command_writes_a_scene_that_check_passes(capsys, tmp_path):
    out = tmp_path / "routed.json"
    scene = _scene("ccdhrm_demo")
    goal = ",".join(f"{v:.3f}" for v in scene.path[-1])
    code, text = _cli(capsys, "route", "--goal", goal, "--out", str(out), "--json")
    assert code == 0
    routed = json.loads(text)["route"]
    assert Scene.load(out).path.tolist() == routed["path"]
    assert main(["check", str(out)]) == 0
    ball = scene.obstacles[23]
    assert isinstance(ball, Sphere)
    code, text = _cli(capsys, "route", "--goal", ",".join(map(str, ball.center)))
    assert code == 1 and "no route: goal: is inside obstacle[23]" in text


def test_the_demo_is_repaired_and_passes_check_and_plan(capsys, tmp_path):
    out = tmp_path / "repaired.json"
    code, text = _cli(capsys, "repair", "--out", str(out), "--json")
    assert code == 0
    report = json.loads(text)["repair"]
    original = _scene("ccdhrm_demo").path
    repaired = Scene.load(out).path
    assert np.array_equal(repaired[0], original[0])
    moved = {m["control_point"]: m["distance"] for m in report["moved"]}
    distance = np.linalg.norm(repaired - original, axis=1)
    assert set(moved) == set(np.flatnonzero(distance > 0.01).tolist())
    for point, d in moved.items():
        assert d == pytest.approx(distance[point], abs=1e-9)
    assert report["before"] and "planning angle" in report["before"][0]
    assert main(["check", str(out)]) == 0
    code, text = _cli(capsys, "plan", str(out))
    assert code == 0 and "limits: all hold" in text


def test_a_dragged_point_is_repaired_near_where_it_was_dragged():
    scene = _scene("external_maintenance")
    path = scene.path.copy()
    path[6] += [0.0, 0.0, 120.0]  # a turn of 58 deg at path[6]: outside the working range
    dragged = Scene(scene.robot, path, scene.obstacles, scene.limits, "dragged")
    assert not assess(dragged, margin=10.0).ok
    fixed = repair(dragged)
    distance = np.linalg.norm(fixed.scene.path - path, axis=1)
    assert fixed.assessment.ok
    # The others stay, within a millimetre (the path is as long as the body: they give some).
    assert np.delete(distance, 6).max() < 1.0
    assert 0.0 < distance[6] < 120.0


def test_a_path_that_passes_is_not_moved():
    scene = _scene("first_reach")
    fixed = repair(scene)
    assert fixed.moved == () and fixed.scene is scene


def test_a_dragged_point_is_repaired_without_obstacles_near():
    scene = _scene("external_maintenance")
    path = scene.path.copy()
    path[6] += [0.0, 0.0, 120.0]
    bare = Scene(scene.robot, path, (), scene.limits, "bare")
    fixed = repair(bare)
    assert fixed.assessment.ok and fixed.to_json()["min_clearance"] is None
    assert [i for i, d in fixed.moved if d > 1.0] == [6]


@pytest.mark.parametrize("margin", [-80.0, float("nan"), 1e9])
def test_an_unusable_margin_is_refused_before_anything_is_repaired(margin):
    with pytest.raises(InputError, match="margin: must be a length from 0 to 1000 mm"):
        repair(_scene("ccdhrm_demo"), margin=margin)
    with pytest.raises(InputError, match="margin: must be a length"):
        route(_scene("first_reach"), _scene("first_reach").path[-1], margin=margin)


def test_the_repairs_jacobian_is_the_constraints_forward_difference():
    scene = _scene("ccdhrm_demo")
    problem = repair_problem(scene, scene.path, 10.0)
    rng = np.random.default_rng(0)
    x = problem.original.ravel() + rng.normal(scale=20.0, size=problem.original.size)
    problem = dataclasses.replace(problem, extra=rng.uniform(0.0, 5.0, len(problem.extra)))
    jac = problem.jacobian(x)
    base = problem.constraints(x)
    for k in rng.choice(len(x), size=8, replace=False):
        step = np.zeros_like(x)
        step[k] = DIFF_MM
        column = (problem.constraints(x + step) - base) / DIFF_MM
        np.testing.assert_allclose(jac[:, k], column, rtol=1e-9, atol=1e-9)


def test_a_goal_at_path0_is_refused_as_too_near():
    scene = _scene("first_reach")
    with pytest.raises(NoRouteError, match=r"is 0.0 mm from path\[0\], nearer than the shortest"):
        route(scene, scene.path[0])


def test_goals_ahead_of_an_open_scene_are_all_routed():
    """On `first_reach` (three obstacles) every goal of the benchmark's kind has a route."""
    scene = _scene("first_reach")
    for goal in goals_ahead(scene, 8, seed=3):
        found = route(scene, goal)
        assert np.linalg.norm(found.path[-1] - goal) <= 1.0
        assert found.ratio <= 1.3
