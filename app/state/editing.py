"""The editing state shared by every browser: the path, the selection and the undo history.

Everything here is a plain value (numpy arrays that are never mutated in
place, ints, floats), so a snapshot can be handed to the compute thread
without copying and without locks. The app guards one :class:`PathEditor`
with its own lock; the editor itself is not thread-safe.

``path[0]`` is where the head starts: it lies on the drum circle (or is the
feeder's last point), so it is never moved, inserted before or deleted.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scdm.rotations import frame_from_direction, rot_y, rot_z
from scdm.scene.bounds import MAX_COORDINATE

HISTORY_LIMIT = 200
"""Undo steps kept; older ones are forgotten."""
MOVE_TOL_MM = 1e-6
"""A point moved by at most this (mm) on every axis has not moved: no edit, no undo step."""


def in_bounds(points: np.ndarray) -> bool:
    """Whether every coordinate is finite and within the scene bound (+-MAX_COORDINATE mm).

    A control point beyond it is one no scene file may hold, and one whose
    arithmetic (distances, squares) overflows.
    """
    p = np.asarray(points, dtype=float)
    return bool(np.isfinite(p).all() and (np.abs(p) <= MAX_COORDINATE).all())


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """What the compute thread needs to draw one frame.

    Attributes:
        path: (K, 3) control points (mm), read-only.
        head: requested head sliding length (mm); may exceed the path.
        selected: index of the selected control point.
        version: increases with every path change (not with head moves), and across
            scenes: the first version of a scene opened later is above every earlier one.
        generation: which scene opened in the app this path belongs to.
        handle: the point the gizmo sits on: the one being dragged during a
            drag (the latest drag's, when two browsers drag), else the selected one.
        handle_id: which point that is, for as long as it exists: an insert or
            a delete that shifts its index leaves it. The gizmo jumps only when it
            changes, so a shift never moves the gizmo from under a dragging hand.
    """

    path: np.ndarray
    head: float
    selected: int
    version: int
    handle: int
    generation: int = 0
    handle_id: int = 0


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """The editor's state before an edit, to put back when the edit is refused."""

    path: np.ndarray
    undo: tuple[np.ndarray, ...]
    redo: tuple[np.ndarray, ...]
    drags: tuple[tuple[object, int | None], ...]
    selected: int
    gesture_recorded: bool
    ids: np.ndarray


def _frozen(points: np.ndarray) -> np.ndarray:
    out = np.array(points, dtype=float, copy=True)
    out.setflags(write=False)
    return out


class PathEditor:
    """The edited path with a selection and an undo/redo history.

    A drag is one gesture: its first move records one undo step and the
    many :meth:`move_dragged` calls that follow do not, so one undo takes
    the whole drag back. A drag holds the index of the point it started on
    and keeps it pointing at that same point when other edits (another
    browser's insert or delete) shift the indices; a selection made meanwhile
    does not change it. A drag whose point is deleted, or taken away by an
    undo, moves nothing more.

    Args:
        path: (K, 3) control points (mm), K >= 2.
        version: the first path version: above every version of the scenes
            opened before, so that an answer computed for an earlier scene's
            path (an R-SCP plan, an analysis) never passes for this one's.
        generation: the scene's number among the scenes opened in the app.
    """

    def __init__(self, path: np.ndarray, *, version: int = 0, generation: int = 0) -> None:
        self._path = _frozen(path)
        # Each point's number for as long as it exists (what Snapshot.handle_id reads).
        self._ids = np.arange(len(self._path))
        self._next_id = len(self._path)
        self._undo: list[np.ndarray] = []
        self._redo: list[np.ndarray] = []
        self._drags: dict[object, int | None] = {}
        self._gesture_recorded = False  # the drags going on have recorded their undo step
        self.version = version
        self.generation = generation
        self.selected = min(1, len(self._path) - 1)
        self.head = 0.0

    # -- reading ---------------------------------------------------------------------------

    @property
    def path(self) -> np.ndarray:
        """The current control points (read-only array)."""
        return self._path

    @property
    def in_gesture(self) -> bool:
        """True while a drag is going on."""
        return bool(self._drags)

    def dragged(self, drag: object) -> int | None:
        """The index of the point drag ``drag`` moves (None: no such drag, or its point is gone)."""
        return self._drags.get(drag)

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    def snapshot(self) -> Snapshot:
        """The state as one immutable value."""
        live = [i for i in self._drags.values() if i is not None]
        handle = live[-1] if live else self.selected
        point = int(self._ids[handle]) if 0 <= handle < len(self._ids) else -1
        return Snapshot(
            self._path, self.head, self.selected, self.version, handle, self.generation, point
        )

    # -- selection and head ----------------------------------------------------------------

    def select(self, index: int) -> int:
        """Select control point ``index`` (clamped to the editable points 1..K-1)."""
        self.selected = int(min(max(index, 1), len(self._path) - 1))
        return self.selected

    def set_head(self, head: float) -> None:
        """Record the requested head sliding length (mm)."""
        self.head = float(head)

    # -- edits -----------------------------------------------------------------------------

    def begin_gesture(self, drag: object = None) -> None:
        """Start drag ``drag`` on the selected point: one undo step for all its moves.

        A drag that is going on already keeps its point (an update may be
        handled before its own start).
        """
        if drag in self._drags:
            return
        if not self._drags:
            # Recorded by its first move: a drag that moves nothing (or whose every move is
            # refused) leaves the history, redo included, as it was.
            self._gesture_recorded = False
        self._drags[drag] = self.selected

    def end_gesture(self, drag: object = None) -> None:
        """End drag ``drag``."""
        self._drags.pop(drag, None)

    def move_dragged(self, drag: object, point: np.ndarray) -> bool:
        """Move the point drag ``drag`` started on (starting the drag when it has not)."""
        if drag not in self._drags:
            self.begin_gesture(drag)
        index = self._drags[drag]
        return index is not None and self.move(index, point)

    def _shift_drags(self, *, inserted: int | None = None, deleted: int | None = None) -> None:
        """Keep every drag on its own point after an insert at or a delete of an index."""
        for drag, index in self._drags.items():
            if index is None:
                continue
            if inserted is not None and inserted <= index:
                self._drags[drag] = index + 1
            elif deleted is not None and deleted == index:
                self._drags[drag] = None
            elif deleted is not None and deleted < index:
                self._drags[drag] = index - 1

    def _drop_drag_points(self) -> None:
        """The whole path changed (undo, redo, replace): no drag knows its point any more."""
        for drag in self._drags:
            self._drags[drag] = None

    def move(self, index: int, point: np.ndarray) -> bool:
        """Move control point ``index`` (1..K-1) to ``point`` (mm).

        Returns:
            False (and changes nothing) for point 0, an index out of range
            or a point that is not finite or outside the scene bound.
        """
        p = np.asarray(point, dtype=float)
        if not 1 <= index < len(self._path) or p.shape != (3,) or not in_bounds(p):
            return False
        if np.all(np.abs(self._path[index] - p) <= MOVE_TOL_MM):
            # No move: a gizmo pressed and let go sends back its pose through metres, a few
            # ulps off; that is no edit and leaves no undo step (issue 18, defect 7).
            return True
        if not self._drags or not self._gesture_recorded:
            self._record()
            self._gesture_recorded = bool(self._drags)
        path = self._path.copy()
        path[index] = p
        self._set(path)
        return True

    def insert_after(self, index: int) -> int:
        """Insert a control point after ``index``: halfway to the next one, or past the end.

        Past the end it continues the last control line by its own length.

        Returns:
            The new point's index (it becomes the selection).
        """
        index = int(min(max(index, 0), len(self._path) - 1))
        path = self._path
        if index < len(path) - 1:
            new = (path[index] + path[index + 1]) / 2.0
        else:
            new = 2.0 * path[-1] - path[-2]
        self._record()
        self._set(np.insert(path, index + 1, new, axis=0), np.insert(self._ids, index + 1, -1))
        self._shift_drags(inserted=index + 1)
        self.selected = index + 1
        return self.selected

    def delete(self, index: int) -> bool:
        """Delete control point ``index`` (1..K-1) unless only two points would be left.

        Returns:
            True when a point was deleted. The selection moves to the previous point.
        """
        if not 1 <= index < len(self._path) or len(self._path) <= 2:
            return False
        self._record()
        self._set(np.delete(self._path, index, axis=0), np.delete(self._ids, index))
        self._shift_drags(deleted=index)
        self.select(index - 1)
        return True

    def step_move(
        self, *, step: float, alpha_deg: float, beta_deg: float, up: np.ndarray
    ) -> np.ndarray:
        """Append a control point by turning the head's direction (teleoperation).

        The new control line leaves the last control point in the direction
        of the last control line turned by ``Rot(Z, alpha) Rot(Y, beta)`` in
        the frame whose X axis is that direction and whose Y axis is nearest
        ``up``, the same convention as a joint of the robot (Eq. 1).

        Args:
            step: length of the new control line (mm, > 0).
            alpha_deg: turn about the frame's Z axis (degrees).
            beta_deg: turn about the frame's Y axis (degrees).
            up: (3,) hint for the frame's Y axis, e.g. the drum axis.

        Returns:
            The appended point.

        Raises:
            ValueError: ``step`` is not a positive finite number, an angle is
                not finite, or the new point would lie outside the scene bound;
                the message names the field (and the point) concerned.
        """
        if not (math.isfinite(step) and step > 0.0):
            raise ValueError(f"Step length (mm): must be a positive number, got {step:.6g}")
        for name, angle in (("Alpha (deg)", alpha_deg), ("Beta (deg)", beta_deg)):
            if not math.isfinite(angle):
                raise ValueError(f"{name}: must be a finite angle, got {angle}")
        path = self._path
        frame = frame_from_direction(path[-1] - path[-2], np.asarray(up, dtype=float))
        turn = rot_z(np.radians(alpha_deg)) @ rot_y(np.radians(beta_deg))
        direction = frame @ turn[:, 0]
        with np.errstate(over="ignore", invalid="ignore"):  # refused below when it overflows
            new = path[-1] + step * direction
        if not in_bounds(new):
            shown = ", ".join(f"{v:.4g}" for v in new)
            raise ValueError(
                f"Step length (mm): {step:.6g} would put path[{len(path)}] at ({shown}) mm, "
                f"outside the scene's bounds of +-{MAX_COORDINATE:g} mm; nothing was appended"
            )
        self._record()
        self._set(np.vstack([path, new]), np.append(self._ids, -1))
        self.selected = len(self._path) - 1
        return new

    def grow(self, keep: int, points: np.ndarray, *, record: bool) -> bool:
        """Set the path to its first ``keep`` points and then ``points`` (a head-target drag).

        A head-target drag regrows the path from the same ``keep`` points on
        every update; ``record`` (its first change) records one undo step, so
        one undo takes the whole drag back. The selection moves to the last
        point; a drag on a point past ``keep`` loses it.

        Returns:
            False (and changes nothing) when the path stays the same, or
            ``points`` is not finite (n, 3) within the scene bound.
        """
        new = np.asarray(points, dtype=float).reshape(-1, 3)
        if not in_bounds(new):
            return False
        keep = int(min(max(keep, 2), len(self._path)))
        path = np.vstack([self._path[:keep], new])
        if path.shape == self._path.shape and np.array_equal(path, self._path):
            return False
        if record:
            self._record()
        self._set(path, np.concatenate([self._ids[:keep], np.full(len(new), -1)]))
        for drag, index in self._drags.items():
            if index is not None and index >= keep:
                self._drags[drag] = None
        self.selected = len(self._path) - 1
        return True

    def replace(self, path: np.ndarray, *, record: bool = True) -> None:
        """Replace the whole path (a loaded scene); ``record=False`` also clears the history."""
        if record:
            self._record()
        else:
            self._undo.clear()
            self._redo.clear()
        self._set(path)
        self._drop_drag_points()
        self.select(self.selected)

    def undo(self) -> bool:
        """Go back one edit; False when there is none."""
        if not self._undo:
            return False
        self._redo.append(self._path)
        self._set(self._undo.pop())
        self._drop_drag_points()
        self.select(self.selected)
        return True

    def redo(self) -> bool:
        """Redo the last undone edit; False when there is none."""
        if not self._redo:
            return False
        self._undo.append(self._path)
        self._set(self._redo.pop())
        self._drop_drag_points()
        self.select(self.selected)
        return True

    def checkpoint(self) -> Checkpoint:
        """The state now, for :meth:`restore` (cheap: the arrays are never mutated)."""
        return Checkpoint(
            self._path,
            tuple(self._undo),
            tuple(self._redo),
            tuple(self._drags.items()),
            self.selected,
            self._gesture_recorded,
            self._ids,
        )

    def restore(self, checkpoint: Checkpoint) -> None:
        """Take an edit back as if it never happened: the path, history, drags and selection.

        The path gets a new version (what was drawn for the refused edit
        must not pass for it); drags that began since keep going.
        """
        self._undo = list(checkpoint.undo)
        self._redo = list(checkpoint.redo)
        self._drags.update(checkpoint.drags)
        self._gesture_recorded = checkpoint.gesture_recorded
        self._set(checkpoint.path, checkpoint.ids)
        self.select(checkpoint.selected)

    def revert(self, path: np.ndarray) -> None:
        """Put ``path`` back (the robot follows it and refused what came after); history stays."""
        if path.shape == self._path.shape and np.array_equal(path, self._path):
            return
        self._set(path)
        self._drop_drag_points()
        self.select(self.selected)

    # -- internals -------------------------------------------------------------------------

    def _record(self) -> None:
        self._undo.append(self._path)
        del self._undo[:-HISTORY_LIMIT]
        self._redo.clear()

    def _set(self, path: np.ndarray, ids: np.ndarray | None = None) -> None:
        """Make ``path`` the path; ``ids`` numbers its points (-1: a new point).

        Without ``ids`` the points keep their numbers when their count stays
        (a move, an undo) and all get new ones when it changes.
        """
        if ids is None:
            ids = self._ids if len(path) == len(self._ids) else np.full(len(path), -1)
        new = ids < 0
        if new.any():
            ids = ids.copy()
            ids[new] = np.arange(self._next_id, self._next_id + int(new.sum()))
            self._next_id += int(new.sum())
        self._ids = ids
        self._path = _frozen(path)
        self.version += 1
