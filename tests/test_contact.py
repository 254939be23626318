"""Obstacles before anything moves: a plan's first contact, and the span teleoperation may use.

``first_contact`` must find the first sample :func:`check_body` finds in
contact, however the samples are chunked. ``obstacle_free_span`` must give
head lengths whose body is clear everywhere in between (checked at fresh
random head lengths, far denser than its samples), and must end near an
obstacle, not short of it.
"""

from __future__ import annotations

import argparse
import io
import json
import pathlib
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st

from scdm import Scene, SlidingControlPoints
from scdm.cli.main import main
from scdm.cli.teleop import cmd_teleop
from scdm.errors import InputError
from scdm.safety import check_body, first_contact, obstacle_free_span
from scdm.scene.bundled import bundled_scene_path
from scdm.scene.obstacles import Sphere

SCENE = Scene.load(bundled_scene_path("first_reach"))
SOLVER = SlidingControlPoints.from_scene(SCENE)
DIAMETER = SCENE.robot.link_diameter


def sphere_on_the_path(share: float, radius: float, offset: float) -> Sphere:
    """A ball near the path at ``share`` of its length, ``offset`` mm to the side."""
    head = share * SOLVER.path_length
    joints = SOLVER.follow(head)
    side = np.cross(joints[-1] - joints[-2], [0.0, 0.0, 1.0])
    side = side / max(np.linalg.norm(side), 1e-9)
    return Sphere(joints[-1] + offset * side, radius, name="ball")


@given(
    share=st.floats(0.1, 0.95),
    radius=st.floats(5.0, 60.0),
    offset=st.floats(0.0, 80.0),
    chunk=st.integers(1, 400),
)
def test_the_first_contact_is_the_first_sample_check_body_finds(
    share: float, radius: float, offset: float, chunk: int
) -> None:
    obstacles = (
        Sphere(np.array([0.0, 0.0, -5000.0]), 1.0, "far"),
        sphere_on_the_path(share, radius, offset),
    )
    heads = np.linspace(0.0, SOLVER.path_length, 700)
    joints = SOLVER.follow(heads)
    found = first_contact(joints, obstacles, diameter=DIAMETER, chunk=chunk)
    report = check_body(joints, obstacles, diameter=DIAMETER)
    hit = report.collision.any(axis=1)
    event("in contact" if hit.any() else "clear")
    if not hit.any():
        assert found is None
        return
    assert found is not None
    row = int(np.argmax(hit))
    assert found.row == row and found.rows == int(hit.sum())
    assert found.obstacle_index == 1 and found.obstacle == "ball"
    assert report.collision[row, found.link]
    assert found.depth == pytest.approx(-report.clearance[row].min())
    assert found.deepest == pytest.approx(-report.clearance.min())
    assert "obstacle 1 (ball) at head" in found.describe(f"at head {heads[row]:.1f} mm")


def test_no_obstacles_no_contact_and_rows_without_a_configuration_are_skipped() -> None:
    joints = SOLVER.follow(np.linspace(0.0, 500.0, 20))
    assert first_contact(joints, (), diameter=DIAMETER) is None
    ball = Sphere(joints[5, -1], 30.0, "ball")
    with_gap = joints.copy()
    with_gap[:6] = np.nan  # the first contact rows have no configuration
    found = first_contact(with_gap, (ball,), diameter=DIAMETER)
    assert found is None or found.row >= 6


@given(
    share=st.floats(0.15, 0.9),
    radius=st.floats(5.0, 40.0),
    offset=st.floats(0.0, 60.0),
    start_share=st.floats(0.0, 1.0),
    probes=st.lists(st.floats(0.0, 1.0), min_size=20, max_size=20),
)
def test_the_free_span_is_clear_everywhere_and_ends_at_an_obstacle(
    share: float,
    radius: float,
    offset: float,
    start_share: float,
    probes: list[float],
) -> None:
    ball = sphere_on_the_path(share, radius, offset)
    head = start_share * SOLVER.path_length
    clear_here = check_body(SOLVER.follow(head), (ball,), diameter=DIAMETER).min_clearance
    try:
        low, high = obstacle_free_span(SOLVER, (ball,), diameter=DIAMETER, head_length=head)
    except InputError as exc:
        event("start refused")
        assert "not clear" in str(exc)
        assert clear_here < 20 * SOLVER.link_length / 64  # refused only near a contact
        return
    assert 0.0 <= low <= head <= high <= SOLVER.path_length
    event("whole path" if (low, high) == (0.0, SOLVER.path_length) else "bounded span")
    inside = low + np.array(probes) * (high - low)
    report = check_body(SOLVER.follow(inside), (ball,), diameter=DIAMETER)
    assert report.min_clearance > 0.0, "the body is clear everywhere in the span"
    step = SOLVER.link_length / 64
    for end, beyond in (
        (high, min(high + 3 * step, SOLVER.path_length)),
        (low, max(low - 3 * step, 0.0)),
    ):
        if beyond == end:
            continue  # the span reaches the path's end
        near = np.linspace(min(end, beyond), max(end, beyond), 7)
        closest = check_body(SOLVER.follow(near), (ball,), diameter=DIAMETER).min_clearance
        assert closest < 20 * step, "the span ends because an obstacle is near, not short of it"


def test_a_start_in_contact_is_refused_with_where() -> None:
    head = 0.5 * SOLVER.path_length
    ball = Sphere(SOLVER.follow(head)[-1], 30.0, "ball")
    with pytest.raises(InputError, match=r"the body at 1200\.0 mm is not clear"):
        obstacle_free_span(SOLVER, (ball,), diameter=DIAMETER, head_length=head)
    assert obstacle_free_span(SOLVER, (), diameter=DIAMETER, head_length=head) == (
        0.0,
        SOLVER.path_length,
    )


def with_a_ball(
    centre: Callable[[np.ndarray], np.ndarray], radius: float, name: str
) -> dict[str, Any]:
    """first_reach's scene data with one more obstacle: a ball at ``centre(path)``."""
    data = json.loads(bundled_scene_path("first_reach").read_text())
    ball = {"type": "sphere", "center": centre(np.array(data["path"])).tolist()}
    data["obstacles"].append({**ball, "radius": radius, "name": name})
    return data


def test_scdm_send_refuses_a_plan_that_drives_the_body_into_an_obstacle(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = with_a_ball(lambda path: (path[1] + path[2]) / 2, 50.0, "on_the_path")
    scene = tmp_path / "hit.json"
    scene.write_text(json.dumps(data))
    assert main(["send", str(scene), "--to", "2400"]) == 2
    err = capsys.readouterr().err
    index = len(data["obstacles"]) - 1
    assert f"refused: link 11 meets obstacle {index} (on_the_path) at t=" in err
    assert "samples in contact" in err
    clean = tmp_path / "clean.json"
    data["obstacles"].pop()
    clean.write_text(json.dumps(data))
    assert main(["send", str(clean), "--to", "300"]) == 0
    out = capsys.readouterr().out
    # The report says what the periods cost; on the simulator's virtual clock none overran.
    assert "periods: " in out and out.split("periods: ")[1].splitlines()[0].endswith("; 0 overruns")


def test_teleop_brakes_before_an_obstacle_and_never_touches_it(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Full speed and a target past the ball: the head rests at the span's end, body clear."""
    data = with_a_ball(lambda path: path[2], 40.0, "ahead")
    file = tmp_path / "ahead.json"
    file.write_text(json.dumps(data))
    scene = Scene.load(file)
    args = argparse.Namespace(
        scene=str(file), controller="sim", port=None, baud=115200, start=0.0, fast=True
    )
    script = io.StringIO("speed 1\nwait 1\n" * 40 + "target 2400\n")
    assert cmd_teleop(args, stdin=script) == 0
    out, err = capsys.readouterr()
    solver = SlidingControlPoints.from_scene(scene)
    low, high = obstacle_free_span(
        solver, scene.obstacles, diameter=scene.robot.link_diameter, head_length=0.0
    )
    assert f"within {low:.1f} .. {high:.1f} mm" in err and high < solver.path_length
    rows = [json.loads(line) for line in out.splitlines()]
    heads = np.array([r["head_length"] for r in rows])
    assert heads.max() <= high and heads[-1] == pytest.approx(high)
    joints = np.array([r["joints"] for r in rows])
    report = check_body(joints, scene.obstacles, diameter=scene.robot.link_diameter)
    assert report.min_clearance > 0.0, "the body never met the ball"
