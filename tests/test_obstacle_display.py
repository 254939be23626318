"""How the app draws capsule obstacles: where the scene puts them, and inside the camera's frame.

The display mesh of a capsule (also the one its highlight cage is grown
from) must be the capsule itself: every vertex within the radius of the
segment a-b, and the mesh reaching out to both ends. The bounds the camera
frames must hold every drawn obstacle.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from scdm import Scene
from scdm.scene import Capsule, bundled_scene_path
from scdm_app.view.scene import _bounds, _obstacle_mesh

COORD = st.floats(-2000.0, 2000.0, allow_nan=False)
POINT = st.tuples(COORD, COORD, COORD).map(np.array)
RADIUS = st.floats(1.0, 300.0)


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    denom = float(ab @ ab)
    t = np.zeros(len(points)) if denom == 0.0 else np.clip((points - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


@given(POINT, POINT, RADIUS)
def test_a_capsule_is_drawn_around_its_segment(a: np.ndarray, b: np.ndarray, r: float) -> None:
    mesh = _obstacle_mesh(Capsule(a, b, r, name="pipe"))
    assert mesh is not None
    vertices = np.asarray(mesh.vertices)
    tol = 1e-6 * (1.0 + float(np.abs(np.vstack([a, b])).max()))
    distance = _segment_distance(vertices, a, b)
    # Every vertex on the surface (the mesh is a faceted capsule: none is outside it) ...
    assert distance.max() <= r + tol
    assert distance.min() >= 0.9 * r - tol
    # ... and the mesh reaches both caps: its farthest vertex along the axis from each end.
    for end, other in ((a, b), (b, a)):
        reach = np.linalg.norm(vertices - other, axis=1).max()
        assert reach >= np.linalg.norm(end - other) + r - tol


@given(POINT, POINT, RADIUS)
def test_the_camera_bounds_hold_every_drawn_capsule(a: np.ndarray, b: np.ndarray, r: float) -> None:
    base = Scene.load(bundled_scene_path("first_reach"))
    scene = dataclasses.replace(base, obstacles=(Capsule(a, b, r, name="pipe"),))
    lo, hi = _bounds(scene)
    mesh = _obstacle_mesh(scene.obstacles[0])
    assert mesh is not None
    vertices = np.asarray(mesh.vertices)
    tol = 1e-6 * (1.0 + float(np.abs(vertices).max()))
    assert (vertices >= lo - tol).all() and (vertices <= hi + tol).all()
