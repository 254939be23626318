"""Hypothesis strategies: random valid robots and paths (drum and feeder bases)."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from scdm import DrumBase, PointsBase, Robot, SlidingControlPoints


def _rotate_towards(d: np.ndarray, other: np.ndarray, angle: float) -> np.ndarray:
    n = other - np.dot(other, d) * d
    if np.linalg.norm(n) < 1e-9:
        n = np.cross(d, [0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.cross(d, [1.0, 0.0, 0.0])
    n /= np.linalg.norm(n)
    return np.cos(angle) * d + np.sin(angle) * n


def grow_path(start, direction, steps, turns, normals) -> np.ndarray:
    """A polyline from ``start``; each line turns by ``turns[i]`` towards ``normals[i]``."""
    pts = [np.asarray(start, float)]
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    for step, turn, normal in zip(steps, turns, normals, strict=True):
        d = _rotate_towards(d, np.asarray(normal, float), turn)
        d /= np.linalg.norm(d)
        pts.append(pts[-1] + step * d)
    return np.array(pts)


@st.composite
def scp_problems(
    draw,
    *,
    base: str | None = None,
    max_turn_deg: float = 25.0,
    full_units: bool = False,
    max_lines: int = 9,
):
    """A random solver (drum or straight/curved feeder) on a random valid path.

    Lines are 0.05 to 3 links long (so rarely whole links, and often several short
    ones next to the base); with ``full_units`` every control line is exactly one
    link long.
    """
    kind = base or draw(st.sampled_from(["drum", "feeder"]))
    n = draw(st.integers(2, 9))
    length = draw(st.floats(50.0, 300.0))
    count = draw(st.integers(1, max_lines))
    short_first = draw(st.integers(0, min(count, 4)))
    steps = draw(st.lists(st.floats(0.05, 0.5), min_size=short_first, max_size=short_first))
    steps += draw(st.lists(st.floats(0.05, 3.0), min_size=count - short_first, max_size=count))
    steps = steps[:count]
    steps = [length if full_units else s * length for s in steps]
    turns = draw(st.lists(st.floats(0.0, np.radians(max_turn_deg)), min_size=count, max_size=count))
    normals = draw(st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=count, max_size=count))
    if kind == "drum":
        radius = draw(st.floats(2.0, 6.0)) * length  # wound joints bend <= 29 deg
        drum = DrumBase(np.zeros(3), radius, np.array([0.0, 1.0, 0.0]))
        start = np.array([radius, 0.0, 0.0])
        base_pts = drum.base_points(start, n, length)
        direction = base_pts[-1] - base_pts[-2]
        robot_base = drum
    else:
        bend = draw(st.floats(0.0, np.radians(15.0)))
        base_pts = grow_path([0, 0, 0], [1, 0, 0], [length] * n, [bend] * n, [(0.0, 1.0, 0.0)] * n)
        base_pts = np.vstack([[0.0, 0.0, 0.0], base_pts[1:]])
        direction = base_pts[-1] - base_pts[-2]
        robot_base = PointsBase(base_pts)
        drum = None
    path = grow_path(base_pts[-1], direction, steps, turns, normals)
    robot = Robot(n_links=n, link_length=length, link_diameter=length / 5, base=robot_base)
    return SlidingControlPoints(base_pts, path, length, drum=drum, robot=robot)
