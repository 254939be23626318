"""What a drag does to the path: snapping a dragged point, and growing the path to a target.

Pure functions on numpy arrays (mm), so they are tested without a browser;
the app applies them to the positions the gizmos report.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from .editing import PathEditor

SnapMode = Literal["off", "grid", "tangent", "normal"]
SNAP_MODES: tuple[SnapMode, ...] = ("off", "grid", "tangent", "normal")
SNAP_WORDS: dict[SnapMode, str] = {
    "off": "off",
    "grid": "to a grid",
    "tangent": "along the path tangent",
    "normal": "in the normal plane",
}
MAX_TURN_DEG = 60.0
"""Largest alpha and beta of one step toward a target: the step-move sliders' range."""
MAX_GROWTH = 64
"""Control points one head-target drag may append at most."""


def tangent_at(path: np.ndarray, index: int) -> np.ndarray:
    """Unit tangent of the control polygon at point ``index`` (its neighbours' chord)."""
    k = len(path)
    before = path[max(index - 1, 0)]
    after = path[min(index + 1, k - 1)]
    chord = after - before
    norm = float(np.linalg.norm(chord))
    if norm < 1e-9:
        return np.array([1.0, 0.0, 0.0])
    return chord / norm


def snap_point(
    point: np.ndarray,
    *,
    mode: SnapMode,
    step: float,
    start: np.ndarray,
    tangent: np.ndarray,
) -> np.ndarray:
    """Where a point dragged to ``point`` goes under snapping ``mode`` (mm).

    - ``grid``: every coordinate to the nearest multiple of ``step``.
    - ``tangent``: onto the line through ``start`` (where the drag began) along
      ``tangent``, at a multiple of ``step`` from ``start``.
    - ``normal``: into the plane through ``start`` normal to ``tangent``, at a
      multiple of ``step`` from ``start``.
    A ``step`` of 0 (or less) keeps the distances as dragged.
    """
    p = np.asarray(point, dtype=float)
    if mode == "off":
        return p
    quantum = step if math.isfinite(step) and step > 0 else 0.0
    if mode == "grid":
        return np.round(p / quantum) * quantum if quantum else p
    s = np.asarray(start, dtype=float)
    t = np.asarray(tangent, dtype=float)
    t = t / np.linalg.norm(t)
    d = p - s
    along = float(d @ t)
    if mode == "tangent":
        if quantum:
            along = round(along / quantum) * quantum
        return s + along * t
    across = d - along * t
    length = float(np.linalg.norm(across))
    if quantum and length > 0:
        across *= round(length / quantum) * quantum / length
    return s + across


def drag_gain(mm_per_px: float, max_mm_per_px: float) -> float:
    """How much of a drag's mouse motion a point follows: 1, or less where a pixel is too far.

    ``mm_per_px`` is what one screen pixel spans at the dragged point; a
    drag moves the point at most ``max_mm_per_px`` per pixel (0 or less, or
    an unknown scale: it follows the mouse).
    """
    if not (math.isfinite(mm_per_px) and mm_per_px > 0):
        return 1.0
    if not (math.isfinite(max_mm_per_px) and max_mm_per_px > 0):
        return 1.0
    return min(1.0, max_mm_per_px / mm_per_px)


def turn_toward(
    direction: np.ndarray, up: np.ndarray, target: np.ndarray, *, max_turn_deg: float
) -> tuple[float, float]:
    """Step-move angles ``(alpha, beta)`` (deg, each within +-max_turn_deg) toward ``target``.

    ``target`` is relative to the last control point; the angles are those of
    :meth:`PathEditor.step_move`: the new line is ``F Rot(Z, alpha) Rot(Y,
    beta) e_x`` in the frame F of the last line, i.e. ``(cos a cos b, sin a
    cos b, -sin b)`` in F.
    """
    from scdm.rotations import frame_from_direction

    frame = frame_from_direction(np.asarray(direction, dtype=float), np.asarray(up, dtype=float))
    local = frame.T @ np.asarray(target, dtype=float)
    norm = float(np.linalg.norm(local))
    if norm < 1e-12:
        return 0.0, 0.0
    lx, ly, lz = local / norm
    beta = -math.degrees(math.asin(float(np.clip(lz, -1.0, 1.0))))
    alpha = math.degrees(math.atan2(ly, lx))
    limit = abs(max_turn_deg)
    return float(np.clip(alpha, -limit, limit)), float(np.clip(beta, -limit, limit))


def extend_toward(
    path: np.ndarray,
    target: np.ndarray,
    *,
    step: float,
    up: np.ndarray,
    max_turn_deg: float = MAX_TURN_DEG,
    max_points: int = MAX_GROWTH,
) -> np.ndarray:
    """The control points that grow ``path`` toward ``target`` by step moves (mm, (n, 3)).

    Each new point is one :meth:`PathEditor.step_move` of length ``step``
    turned toward the target by at most ``max_turn_deg`` in alpha and beta;
    steps continue while the target is at least a step away. Of the steps
    tried (a target behind the head needs several turns first), the prefix
    that ends closest to the target is kept, so the path never circles a
    target it cannot reach.

    Raises:
        ValueError: ``step`` is not positive, or the path or target is not finite.
    """
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step length must be a positive number, got {step}")
    goal = np.asarray(target, dtype=float)
    if goal.shape != (3,) or not np.isfinite(goal).all():
        raise ValueError(f"the target must be a finite 3-vector, got {target!r}")
    editor = PathEditor(np.asarray(path, dtype=float))
    start = len(editor.path)
    budget = min(max_points, int(math.ceil(np.linalg.norm(goal - editor.path[-1]) / step)) + 6)
    distances = [float(np.linalg.norm(goal - editor.path[-1]))]
    for _ in range(max(budget, 0)):
        last = editor.path[-1]
        if distances[-1] < step:
            break
        alpha, beta = turn_toward(
            last - editor.path[-2], up, goal - last, max_turn_deg=max_turn_deg
        )
        editor.step_move(step=step, alpha_deg=alpha, beta_deg=beta, up=up)
        distances.append(float(np.linalg.norm(goal - editor.path[-1])))
    keep = int(np.argmin(distances))
    return np.array(editor.path[start : start + keep], dtype=float).reshape(-1, 3)


__all__ = [
    "MAX_TURN_DEG",
    "drag_gain",
    "SNAP_MODES",
    "SnapMode",
    "extend_toward",
    "snap_point",
    "tangent_at",
    "turn_toward",
]
