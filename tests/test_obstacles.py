"""Obstacle types, scene parsing with located problems, JSON round trips."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import pytest
import trimesh

from scdm.errors import Problem, SceneError
from scdm.scene import demo_scene_path
from scdm.scene.obstacles import (
    Box,
    Capsule,
    MeshObstacle,
    Sphere,
    load_sphere_list,
    obstacle_to_json,
    parse_obstacles,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEMO_SCENE = demo_scene_path()
DEMO_TEXT = ROOT / "tests" / "data" / "planning_results.txt"


def _messages(problems: list[Problem]) -> dict[str, str]:
    return {p.location: p.message for p in problems}


@pytest.fixture()
def box_stl(tmp_path: pathlib.Path) -> pathlib.Path:
    path = tmp_path / "parts" / "box.stl"
    path.parent.mkdir()
    trimesh.creation.box(extents=[10.0, 20.0, 30.0]).export(path)
    return path


def test_parse_every_type(tmp_path: pathlib.Path, box_stl: pathlib.Path) -> None:
    value = [
        {"type": "sphere", "center": [1, 2, 3], "radius": 4},
        {"type": "box", "center": [0, 0, 0], "size": [1, 2, 3], "rotation_deg": [0, 0, 90]},
        {"type": "capsule", "a": [0, 0, 0], "b": [0, 0, 5], "radius": 0.5, "name": "rod"},
        {"type": "mesh", "file": "parts/box.stl"},
    ]
    obstacles, problems = parse_obstacles(value, base_dir=tmp_path)
    assert problems == []
    sphere, box, capsule, mesh = obstacles
    assert isinstance(sphere, Sphere) and sphere.radius == 4.0
    assert sphere.name == "obstacle[0]"
    np.testing.assert_allclose(box.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(np.ptp(box.vertices(), axis=0), [2, 1, 3], atol=1e-12)
    assert isinstance(capsule, Capsule) and capsule.name == "rod"
    assert isinstance(mesh, MeshObstacle) and mesh.source == "parts/box.stl"
    assert mesh.geometry.solid and mesh.geometry.triangles.shape == (12, 3, 3)


def test_every_problem_is_collected_with_its_location(tmp_path: pathlib.Path) -> None:
    (tmp_path / "junk.stl").write_bytes(b"this is not an stl file")
    value = [
        {"type": "sphere", "center": [0, 0, math.nan], "radius": -2},
        {"type": "box", "center": [0, 0], "size": [1, 0, math.inf]},
        {"type": "capsule", "a": [0, 0, 0], "radius": True, "colour": "red"},
        {"type": "cone"},
        {"center": [0, 0, 0]},
        "sphere",
        {"type": "mesh", "file": "missing.stl"},
        {"type": "mesh", "file": "junk.stl"},
        {"type": "mesh", "file": "model.step"},
        {"type": "sphere", "center": [0, 0, 0], "radius": 1, "name": "obstacle[0]"},
        {"type": ["sphere"]},
        {"type": "sphere", "center": "origin", "radius": 10**400, "name": ""},
    ]
    obstacles, problems = parse_obstacles(value, base_dir=tmp_path)
    got = _messages(problems)
    assert got["obstacles[0].center[2]"] == "must be a finite number, got nan"
    assert got["obstacles[0].radius"] == "must be a positive number, got -2"
    assert got["obstacles[1].center"] == "must be a list of 3 numbers, got [0, 0]"
    assert got["obstacles[1].size[1]"] == "must be a positive number, got 0"
    assert got["obstacles[1].size[2]"] == "must be a positive number, got inf"
    assert got["obstacles[2].b"] == "missing"
    assert got["obstacles[2].radius"] == "must be a positive number, got True"
    assert got["obstacles[2].colour"].startswith("unknown field for a capsule")
    assert got["obstacles[3].type"].startswith("unknown obstacle type 'cone'")
    assert got["obstacles[4].type"].startswith("missing (expected one of sphere, box")
    assert got["obstacles[5]"].startswith("must be an object")
    assert got["obstacles[6].file"].startswith("file not found: ")
    assert got["obstacles[7].file"].startswith("no triangles in mesh file")
    assert got["obstacles[8].file"] == "unsupported mesh format '.step' (use .stl, .obj or .ply)"
    assert got["obstacles[9].name"] == "duplicate name 'obstacle[0]' (also obstacles[0])"
    assert got["obstacles[10].type"].startswith("unknown obstacle type ['sphere']")
    assert got["obstacles[11].center"] == "must be a list of 3 numbers, got 'origin'"
    assert got["obstacles[11].radius"].startswith("must be a positive number, got 1000")
    assert got["obstacles[11].name"] == "must be a non-empty string, got ''"
    assert len(got) == len(problems) == 19
    assert [ob.name for ob in obstacles] == ["obstacle[0]"]  # entry 9, well-formed


def test_not_a_list_is_one_problem() -> None:
    obstacles, problems = parse_obstacles({"type": "sphere"}, location="scene.obstacles")
    assert obstacles == []
    assert problems[0].location == "scene.obstacles"
    assert problems[0].message.startswith("must be a list of obstacles")


def test_duplicate_names_are_problems() -> None:
    value = [
        {"type": "sphere", "center": [0, 0, 0], "radius": 1, "name": "a"},
        {"type": "sphere", "center": [5, 0, 0], "radius": 1, "name": "a"},
    ]
    _, problems = parse_obstacles(value)
    assert problems == [Problem("obstacles[1].name", "duplicate name 'a' (also obstacles[0])")]


def test_open_mesh_is_accepted_as_a_surface(tmp_path: pathlib.Path) -> None:
    sheet = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    sheet.export(tmp_path / "sheet.ply")
    (tmp_path / "empty.obj").write_text("# nothing here\n")
    obstacles, problems = parse_obstacles(
        [{"type": "mesh", "file": "sheet.ply"}, {"type": "mesh", "file": "empty.obj"}],
        base_dir=tmp_path,
    )
    assert len(obstacles) == 1 and not obstacles[0].geometry.solid
    assert [p.location for p in problems] == ["obstacles[1].file"]


def test_json_round_trip(tmp_path: pathlib.Path, box_stl: pathlib.Path) -> None:
    value = [
        {"type": "sphere", "name": "s", "center": [1.5, 2, 3], "radius": 4},
        {"type": "box", "name": "b", "center": [0, 1, 0], "size": [1, 2, 3]},
        {
            "type": "box",
            "name": "tilted",
            "center": [0, 1, 0],
            "size": [1, 2, 3],
            "rotation_deg": [10, -20, 30],
        },
        {"type": "capsule", "name": "c", "a": [0, 0, 0], "b": [0, 0, 5], "radius": 0.5},
        {"type": "mesh", "name": "m", "file": "parts/box.stl"},
    ]
    obstacles, problems = parse_obstacles(value, base_dir=tmp_path)
    assert problems == []
    written = json.loads(json.dumps([obstacle_to_json(ob) for ob in obstacles]))
    assert written[0] == {"type": "sphere", "name": "s", "center": [1.5, 2.0, 3.0], "radius": 4.0}
    assert "rotation_deg" not in written[1]
    np.testing.assert_allclose(written[2]["rotation_deg"], [10, -20, 30], atol=1e-9)
    again, problems = parse_obstacles(written, base_dir=tmp_path)
    assert problems == []
    for first, second in zip(obstacles, again, strict=True):
        if isinstance(first, Box):
            np.testing.assert_allclose(first.rotation, second.rotation, atol=1e-12)
            np.testing.assert_array_equal(first.size, second.size)
        else:
            assert first == second


def test_values_are_frozen_and_validated() -> None:
    sphere = Sphere(np.array([0.0, 0.0, 0.0]), 1.0, "s")
    with pytest.raises(ValueError):
        sphere.center[0] = 1.0
    with pytest.raises(AttributeError):
        sphere.radius = 2.0  # type: ignore[misc]
    assert sphere == Sphere([0, 0, 0], 1, "s") and sphere != Sphere([0, 0, 0], 1, "t")
    with pytest.raises(ValueError):
        Sphere([0, 0, 0], -1.0)
    with pytest.raises(ValueError):
        Capsule([0, 0, 0], [0, 0, np.nan], 1.0)
    with pytest.raises(ValueError):
        Box([0, 0, 0], [1, 1, 1], rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError):
        MeshObstacle(trimesh.Trimesh())


def test_load_sphere_list_matches_the_demo_scene() -> None:
    scene = json.loads(DEMO_SCENE.read_text())
    text = "".join("{},{},{},{};".format(*ob["center"], ob["radius"]) for ob in scene["obstacles"])
    spheres = load_sphere_list(text)
    parsed, problems = parse_obstacles(scene["obstacles"])
    assert problems == [] and spheres == parsed
    assert len(spheres) == 80 and spheres[79].name == "obstacle[79]"


def test_load_sphere_list_reads_the_authors_file() -> None:
    spheres = load_sphere_list(DEMO_TEXT.read_text().splitlines()[0])
    assert len(spheres) == 80
    np.testing.assert_allclose(spheres[0].center, [989.771, 425.96, 828.135])
    assert spheres[0].radius == pytest.approx(102.363)


def test_load_sphere_list_reports_bad_entries() -> None:
    with pytest.raises(SceneError) as info:
        load_sphere_list("1,2,3,4; 1,2,3 ;1,2,3,-1;a,b,c,d;1,2,3,nan;")
    assert [p.location for p in info.value.problems] == [
        "spheres[1]",
        "spheres[2]",
        "spheres[3]",
        "spheres[4]",
    ]
