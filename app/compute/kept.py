"""What the planner computed for recent paths, so undo and redo redraw without recomputing.

An undo or a redo goes back to a path the app has drawn before. Everything
the planner derives from a path (the solver's windows, the safety region
that holds its body, its display chunks and obstacle contacts, the
whole-path analysis) depends on that path alone, so it is kept here, keyed
by the exact control points, for the last :data:`KEPT_PATHS` settled paths
(the paths drawn with their holding region: not every step of a drag).
Going back further than that costs what any edit costs: the windows before
the first changed point and the region blocks that did not change are
reused (:meth:`scdm.SlidingControlPoints.with_path`,
:meth:`scdm.ControlRegion.holding` with ``previous``).
"""

from __future__ import annotations

import collections
from typing import Generic, TypeVar

import numpy as np

KEPT_PATHS = 24
"""Settled paths whose results are kept (an undo or redo within them redraws at once)."""

T = TypeVar("T")


def path_key(path: np.ndarray) -> bytes:
    """The exact control points as bytes (their count is in the length)."""
    return np.ascontiguousarray(path, dtype=np.float64).tobytes()


class KeptPaths(Generic[T]):
    """A least-recently-used map from a path's control points to what was computed for it.

    Args:
        size: paths kept; the least recently used is forgotten first.
    """

    def __init__(self, size: int = KEPT_PATHS) -> None:
        self.size = size
        self._items: collections.OrderedDict[bytes, T] = collections.OrderedDict()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, path: np.ndarray) -> T | None:
        """The record of ``path`` (marked as recently used), or None."""
        key = path_key(path)
        item = self._items.get(key)
        if item is not None:
            self._items.move_to_end(key)
        return item

    def put(self, path: np.ndarray, item: T) -> None:
        """Keep ``item`` for ``path``, forgetting the least recently used beyond :attr:`size`."""
        key = path_key(path)
        self._items[key] = item
        self._items.move_to_end(key)
        while len(self._items) > self.size:
            self._items.popitem(last=False)

    def clear(self) -> None:
        self._items.clear()


__all__ = ["KEPT_PATHS", "KeptPaths", "path_key"]
