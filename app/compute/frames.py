"""What the view draws for one snapshot: the status codes, the region's pieces, the frame.

Status codes order what is worse: fine < near a limit < over a limit <
colliding; a joint still wound on the drum has its own code.
"""

from __future__ import annotations

import dataclasses

import numpy as np

FINE, NEAR, OVER, COLLIDING, WOUND = 0, 1, 2, 3, 4


STATUS_NAMES = {FINE: "fine", NEAR: "near a limit", OVER: "over a limit", COLLIDING: "colliding"}


NEAR_FRACTION = 0.85
"""An angle beyond this share of its limit is "near a limit"."""


@dataclasses.dataclass(frozen=True)
class RegionChunk:
    """One displayed piece of the safety region.

    Attributes:
        key: identifies the geometry (the control points it is built from).
        vertices: (V, 3) mm.
        faces: (F, 3).
    """

    key: bytes
    vertices: np.ndarray
    faces: np.ndarray


@dataclasses.dataclass(frozen=True)
class Frame:
    """Everything the view draws for one snapshot.

    Attributes:
        version: the snapshot's path version.
        path: (K, 3) the edited control points (mm).
        head: head sliding length answered (mm), clamped to the path.
        path_length: the path's arc length (mm).
        n_windows: sliding windows of the path.
        scp_ms: time spent in the solver for this frame (ms).
        valid: the snapshot has a configuration within the working range.
        problem: why it has not (shown on screen), else None.
        problem_point: path control point the problem concerns, or None.
        joints: (N + 1, 3) the snake drawn: this snapshot's when valid, the
            last valid one otherwise (None before any).
        wound: joints still on the drum.
        drum_rotation: drum rotation since L_H = 0 (rad; 0 for a feeder).
        link_status: (N,) status codes of the links.
        joint_status: (N + 1,) status codes of the joints.
        base_point_status: (K,) status codes of the path control points from
            their control angles and the problem (without the region).
        limit_messages: the limits broken at this head length, in words.
        region: the region's display chunks (empty without a region).
        region_current: the region belongs to this path (it may lag a frame
            behind while dragging: it is drawn right after the snake).
        region_points: path control points next to an obstacle the region meets.
        region_hit: (M,) obstacles meeting the region.
        body_hit: (M,) obstacles meeting the body.
    """

    version: int
    path: np.ndarray
    head: float
    path_length: float
    n_windows: int
    scp_ms: float
    valid: bool
    problem: str | None
    problem_point: int | None
    joints: np.ndarray | None
    wound: int
    drum_rotation: float
    link_status: np.ndarray
    joint_status: np.ndarray
    base_point_status: np.ndarray
    limit_messages: tuple[str, ...]
    region: tuple[RegionChunk, ...]
    region_current: bool
    region_points: frozenset[int]
    region_hit: np.ndarray
    body_hit: np.ndarray

    @property
    def point_status(self) -> np.ndarray:
        """(K,) status codes of the path control points, region contacts included."""
        status = self.base_point_status.copy()
        for p in self.region_points:
            if 0 <= p < len(status):
                status[p] = COLLIDING
        return status

    @property
    def obstacle_hit(self) -> np.ndarray:
        """(M,) obstacles meeting the region or the body."""
        return self.region_hit | self.body_hit

    @property
    def region_clear(self) -> bool:
        """No obstacle meets the region."""
        return not bool(self.region_hit.any())


__all__ = [
    "COLLIDING",
    "FINE",
    "Frame",
    "NEAR",
    "NEAR_FRACTION",
    "OVER",
    "RegionChunk",
    "STATUS_NAMES",
    "WOUND",
]
